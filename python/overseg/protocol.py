"""The evaluation protocol: sampling, evaluation graph, OOA / BR / BP.

One definition used by ``overseg evaluate``, the demo's metrics and the training validation,
following the reference code of SSP/SPCNet:

1. **Sampling**: the cloud is reduced to one sample per ``grid``-metre voxel (default
   0.05 m): the voxel's mean position, the majority label of its points
   (:func:`overseg.ops.voxel_majority`, -1 when none is labeled) and, for a partition of the
   full cloud, the majority superpoint of its points.
2. **Graph**: directed edges i -> j for each of the ``k`` = 20 nearest neighbours j of sample
   i (self excluded).
3. **Scores**: BR/BP with tolerance 1 over that graph (edges touching an unlabeled sample are
   ignored) and OOA (each superpoint takes the majority label of its labeled samples), with
   raw counts so that a dataset is micro-averaged by summing them (:func:`combine`).
4. **Counts**: methods are compared at the same superpoint count, each within
   :data:`COUNT_TOLERANCE` (5 %) of the target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Optional

import numpy as np

from . import ops
from .validation import (
    as_index_array,
    as_points,
    check_positive,
    check_records,
    check_threads,
)

__all__ = [
    "RAW_COUNTS",
    "DEFAULT_GRID",
    "DEFAULT_K",
    "COUNT_TOLERANCE",
    "EvalSample",
    "sample",
    "evaluation_edges",
    "score",
    "combine",
    "evaluate_partition",
]

#: sampling voxel (metres) and neighbours of the evaluation graph
DEFAULT_GRID = 0.05
DEFAULT_K = 20
#: accepted relative deviation of a method's superpoint count from the target of a comparison
#: (each method's knob is bisected until its count is within it)
COUNT_TOLERANCE = 0.05
#: the raw counts of a :func:`score` row that micro-averaging (:func:`combine`) sums
RAW_COUNTS = (
    "ooa_correct",
    "ooa_total",
    "gt_transitions",
    "gt_recalled",
    "pred_transitions",
    "pred_correct",
)


@dataclass
class EvalSample:
    """A cloud sampled for evaluation.

    Attributes
    ----------
    xyz : (M, 3) float64 sample positions relative to ``origin``
    labels : (M,) int64 majority label per sample, -1 = unlabeled
    inverse : (N,) int64 sample of every input point
    origin : (3,) float64 frame offset (``floor`` of the minimum sample position)
    edges : (E, 2) int64 directed evaluation graph over the samples
    grid, k : the protocol parameters used
    voxels : the sampling :class:`overseg.ops.VoxelGrid`
    """

    xyz: np.ndarray
    labels: np.ndarray
    inverse: np.ndarray
    origin: np.ndarray
    edges: np.ndarray
    grid: float
    k: int

    voxels: ops.VoxelGrid

    @property
    def n_samples(self) -> int:
        return int(len(self.xyz))

    def partition(self, superpoints: Any, *, threads: int = 0) -> np.ndarray:
        """Majority superpoint of each sample's points, for ids given per input point."""
        sp = as_index_array(superpoints, "superpoints", length=len(self.inverse), low=0)
        return ops.voxel_majority(sp, self.voxels, threads=threads)


def evaluation_edges(xyz: Any, k: int = DEFAULT_K, *, threads: int = 0) -> np.ndarray:
    """Directed edges i -> j for each of the ``k`` nearest neighbours j of i (self excluded)."""
    pts = as_points(xyz, "xyz")
    k = int(check_positive(k, "k", integer=True))
    m = len(pts)
    kk = min(k, m - 1)
    if kk < 1:
        return np.zeros((0, 2), dtype=np.int64)
    nb, _ = ops.knn(np.ascontiguousarray(pts, dtype=np.float32), kk, threads=threads)
    src = np.repeat(np.arange(m, dtype=np.int64), nb.shape[1])
    dst = nb.reshape(-1)
    ok = dst >= 0
    return np.ascontiguousarray(np.stack([src[ok], dst[ok]], axis=1))


def sample(
    xyz: Any, labels: Any, *, grid: float = DEFAULT_GRID, k: int = DEFAULT_K, threads: int = 0
) -> EvalSample:
    """Sample a labeled cloud (one sample per ``grid`` voxel) and build its evaluation graph.

    ``labels``: (N,) int per point, -1 (or any negative value) = unlabeled.
    """
    threads = check_threads(threads)
    grid = check_positive(grid, "grid")
    pts = as_points(xyz, "xyz")
    lab = as_index_array(labels, "labels", length=len(pts))
    g = ops.voxelize(pts, grid, threads=threads)
    if g.n_voxels:
        origin = np.floor(g.means.min(axis=0))
    else:
        origin = np.zeros(3)
    local = np.ascontiguousarray(g.means - origin)
    vlab = ops.voxel_majority(np.where(lab >= 0, lab, -1), g, threads=threads)
    edges = evaluation_edges(local, k, threads=threads)
    return EvalSample(
        local, vlab, np.asarray(g.inverse, dtype=np.int64), origin, edges, grid, int(k), g
    )


def score(labels: Any, superpoints: Any, edges: Any, *, threads: int = 0) -> dict:
    """OOA / BR / BP (percent) and their raw counts for per-sample labels and superpoints."""
    lab = as_index_array(labels, "labels")
    sp = as_index_array(superpoints, "superpoints", length=len(lab), low=0)
    bm = ops.boundary_metrics(lab, sp, edges, tolerance=1, threads=threads)
    oa = ops.oracle_accuracy(lab, sp, threads=threads)
    return {
        "ooa": float(oa.ooa),
        "br": float(bm.recall),
        "bp": float(bm.precision),
        "ooa_correct": int(oa.correct),
        "ooa_total": int(oa.total),
        "gt_transitions": int(bm.gt_transitions),
        "gt_recalled": int(bm.gt_recalled),
        "pred_transitions": int(bm.pred_transitions),
        "pred_correct": int(bm.pred_correct),
        "n_superpoints": int(len(np.unique(sp))) if sp.size else 0,
    }


def _pct(a: int, b: int) -> float:
    return 100.0 * a / b if b else 100.0


def combine(rows: Iterable[dict]) -> dict:
    """Micro-average of :func:`score` results: raw counts summed, percentages recomputed."""
    keys = RAW_COUNTS
    tot = {k: 0 for k in keys}
    n = 0
    sps = 0
    for r in check_records(rows, "rows", keys, "a list of score() results"):
        n += 1
        sps += int(r.get("n_superpoints", 0))
        for k in keys:
            tot[k] += int(r[k])
    out = dict(tot)
    out.update(
        ooa=_pct(tot["ooa_correct"], tot["ooa_total"]) if tot["ooa_total"] else float("nan"),
        br=_pct(tot["gt_recalled"], tot["gt_transitions"]),
        bp=_pct(tot["pred_correct"], tot["pred_transitions"]),
        n_scenes=n,
        mean_superpoints=sps / n if n else 0.0,
    )
    return out


def evaluate_partition(
    xyz: Any,
    labels: Any,
    superpoints: Any,
    *,
    grid: float = DEFAULT_GRID,
    k: int = DEFAULT_K,
    threads: int = 0,
    sampled: Optional[EvalSample] = None,
) -> dict:
    """Scores of a partition of the full cloud: each sample takes its points' majority superpoint.

    Pass a precomputed ``sampled`` (from :func:`sample` on the same cloud) to score several
    partitions of one cloud without resampling.
    """
    s = sampled if sampled is not None else sample(xyz, labels, grid=grid, k=k, threads=threads)
    sp = s.partition(superpoints, threads=threads)
    out = score(s.labels, sp, s.edges, threads=threads)
    out["n_superpoints"] = int(len(np.unique(np.asarray(superpoints)))) if len(s.inverse) else 0
    out["n_points"] = int(len(s.inverse))
    out["n_samples"] = s.n_samples
    return out
