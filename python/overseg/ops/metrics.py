"""Oversegmentation metrics: boundary recall/precision and oracle accuracy
(``cpp/bindings/metrics.cpp``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_edges,
    as_index_array,
    check_count,
    check_threads,
)
from .common import call

__all__ = [
    "BoundaryMetrics",
    "OracleAccuracy",
    "boundary_metrics",
    "oracle_accuracy",
]


def _percent(num: int, den: int) -> float:
    # An empty denominator is vacuously perfect (nothing to find / nothing predicted);
    # the raw counts keep the information for micro-averaging.
    return 100.0 * num / den if den else 100.0


@dataclass(frozen=True)
class BoundaryMetrics:
    """Boundary recall/precision of an oversegmentation (see :func:`boundary_metrics`).

    ``a + b`` micro-averages: counts are summed and the percentages recomputed (both
    must use the same tolerance). ``sum(list_of_metrics)`` works too.
    """

    recall: float
    precision: float
    gt_transitions: int
    gt_recalled: int
    pred_transitions: int
    pred_correct: int
    tolerance: int = 1

    @classmethod
    def from_counts(
        cls,
        gt_transitions: int,
        gt_recalled: int,
        pred_transitions: int,
        pred_correct: int,
        tolerance: int = 1,
    ) -> "BoundaryMetrics":
        return cls(
            _percent(gt_recalled, gt_transitions),
            _percent(pred_correct, pred_transitions),
            int(gt_transitions),
            int(gt_recalled),
            int(pred_transitions),
            int(pred_correct),
            int(tolerance),
        )

    def __add__(self, other: "BoundaryMetrics") -> "BoundaryMetrics":
        if not isinstance(other, BoundaryMetrics):
            return NotImplemented
        if other.tolerance != self.tolerance:
            raise InputError(
                f"other: expected BoundaryMetrics with tolerance {self.tolerance}, "
                f"got {other.tolerance}"
            )
        return BoundaryMetrics.from_counts(
            self.gt_transitions + other.gt_transitions,
            self.gt_recalled + other.gt_recalled,
            self.pred_transitions + other.pred_transitions,
            self.pred_correct + other.pred_correct,
            self.tolerance,
        )

    def __radd__(self, other: Any) -> "BoundaryMetrics":
        if isinstance(other, (int, float)) and other == 0:
            return self
        return NotImplemented


@dataclass(frozen=True)
class OracleAccuracy:
    """Oracle overall accuracy (see :func:`oracle_accuracy`); ``+`` micro-averages.

    ``n_superpoints`` is the number of distinct superpoint ids (summed by ``+``: the
    total over scenes).
    """

    ooa: float
    correct: int
    total: int
    n_superpoints: int = 0

    @classmethod
    def from_counts(cls, correct: int, total: int, n_superpoints: int = 0) -> "OracleAccuracy":
        return cls(_percent(correct, total), int(correct), int(total), int(n_superpoints))

    def __add__(self, other: "OracleAccuracy") -> "OracleAccuracy":
        if not isinstance(other, OracleAccuracy):
            return NotImplemented
        return OracleAccuracy.from_counts(
            self.correct + other.correct,
            self.total + other.total,
            self.n_superpoints + other.n_superpoints,
        )

    def __radd__(self, other: Any) -> "OracleAccuracy":
        if isinstance(other, (int, float)) and other == 0:
            return self
        return NotImplemented


def _labels_and_superpoints(labels: Any, superpoints: Any) -> tuple[np.ndarray, np.ndarray]:
    sp = as_index_array(superpoints, "superpoints", low=0)
    lab = as_index_array(labels, "labels", length=len(sp), low=-1, high=np.iinfo(np.int64).max)
    return lab, sp


def boundary_metrics(
    labels: Any,
    superpoints: Any,
    edges: Any,
    *,
    tolerance: int = 1,
    threads: int = 0,
) -> BoundaryMetrics:
    """Boundary recall (BR) and precision (BP) of superpoints against semantic labels.

    Definitions (SSP, Landrieu & Boussaha 2019; SPCNet, Lu et al. 2025), on the edges of
    the evaluation graph (:mod:`overseg.protocol`: k-NN with k = 20, directed i -> j for each
    neighbour j of i, used exactly as given, so a mutual pair counts twice):

    - Edges touching an unlabeled point (label -1) are dropped from everything: from
      the ground truth, from the prediction and from the dilation graph. The metric is
      the one of the subgraph of labeled points.
    - GT transition: the endpoints' labels differ. Pred transition: the endpoints'
      superpoints differ.
    - ``dilate(T)``: the edges with an endpoint that is an endpoint of an edge of T;
      with ``tolerance`` t > 1 the endpoint set grows t - 1 more times by one hop over
      the (labeled) edges; t = 0 means no dilation.
    - ``BR = |GT ∩ dilate(Pred)| / |GT|``, ``BP = |Pred ∩ dilate(GT)| / |Pred|``, in
      percent; 100 when the denominator is 0 (nothing to find / nothing predicted).

    The numpy edge relaxation in SSP's published code has an indexing bug, so numbers
    computed with it differ slightly; this implements the exact set semantics above,
    natively with node bitmaps and integer counts (same result for any thread count).

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    superpoints : (N,) integer array >= 0
    edges : (E, 2) integer array of point ids
    tolerance : int >= 0
    threads : int

    Returns
    -------
    BoundaryMetrics
        ``recall``, ``precision`` and the raw counts ``gt_transitions``, ``gt_recalled``,
        ``pred_transitions``, ``pred_correct`` (sum them to micro-average: ``a + b``).
    """
    lab, sp = _labels_and_superpoints(labels, superpoints)
    e = as_edges(edges, "edges", n_nodes=len(sp))
    tolerance = check_count(tolerance, "tolerance", minimum=0)
    threads = check_threads(threads)
    counts = call(_core.boundary_counts, lab, sp, e, int(tolerance), threads)
    return BoundaryMetrics.from_counts(*counts, tolerance=int(tolerance))


def oracle_accuracy(labels: Any, superpoints: Any, *, threads: int = 0) -> OracleAccuracy:
    """Oracle overall accuracy (OOA): the accuracy of labelling each superpoint with its
    majority label.

    Each superpoint takes the most frequent label among its labeled points (ties go to
    the smaller label); ``OOA = correct / total`` in percent, where ``total`` counts the
    labeled points (label >= 0; unlabeled points are ignored) and ``correct`` those whose
    label is their superpoint's majority. 100 when no point is labeled.

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    superpoints : (N,) integer array >= 0 (any ids, need not be consecutive)
    threads : int

    Returns
    -------
    OracleAccuracy
        ``ooa``, ``correct``, ``total`` and ``n_superpoints`` (distinct ids).
    """
    lab, sp = _labels_and_superpoints(labels, superpoints)
    threads = check_threads(threads)
    return OracleAccuracy.from_counts(*call(_core.oracle_counts, lab, sp, threads))
