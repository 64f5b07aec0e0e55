"""Greedy superpoint clustering of graphs and pixel grids
(``cpp/bindings/cluster.cpp``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_edges,
    as_float_matrix,
    check_count,
    check_nonnegative,
    check_number,
    check_threads,
    describe,
)
from .common import call

__all__ = [
    "cluster_superpoints",
    "cluster_grid",
]


_EMPTY_F64 = np.zeros(0, dtype=np.float64)


def _cluster_stop(n_superpoints: Any, regularization: Any, count_name: str) -> tuple[int, float]:
    if n_superpoints is None and regularization is None:
        raise InputError(f"{count_name}/regularization: expected at least one of them, got neither")
    target = 0
    if n_superpoints is not None:
        target = check_count(n_superpoints, count_name)
    reg = np.inf
    if regularization is not None:
        reg = check_nonnegative(regularization, "regularization")
    return target, reg


def _cluster_knobs(
    size_exponent: Any, boundary_weight: Any, boundary_exponent: Any
) -> tuple[float, float, float]:
    return (
        check_number(size_exponent, "size_exponent"),
        check_nonnegative(boundary_weight, "boundary_weight"),
        check_nonnegative(boundary_exponent, "boundary_exponent"),
    )


def _cluster_coarsen(coarsen: Any) -> float:
    if coarsen is None:
        return 0.0
    if isinstance(coarsen, bool) or not isinstance(coarsen, (int, float, np.integer, np.floating)):
        raise InputError(f"coarsen: expected None, 0 or a number >= 1, got {coarsen!r}")
    v = float(coarsen)
    if not (v == 0.0 or (np.isfinite(v) and v >= 1.0)):
        raise InputError(f"coarsen: expected None, 0 or a finite number >= 1, got {coarsen!r}")
    return v


def _cluster_edges(edges: Any, n: int) -> np.ndarray:
    """(E, 2) int32 edges as given (C-contiguous, ids checked in the kernel) when every id
    fits, else the int64 array of ``as_edges``."""
    if (
        isinstance(edges, np.ndarray)
        and edges.dtype == np.int32
        and edges.ndim == 2
        and edges.shape[1] == 2
        and edges.flags.c_contiguous
        and n < 2**31
    ):
        return edges
    return as_edges(edges, "edges", n_nodes=n)


def cluster_superpoints(
    edges: Any,
    features: Any,
    *,
    weights: Any = None,
    n_superpoints: int | None = None,
    regularization: float | None = None,
    edge_weights: Any = None,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    boundary_exponent: float = 0.0,
    coarsen: float | None = None,
    threads: int = 0,
) -> np.ndarray:
    """Partition a graph into connected superpoints of homogeneous features.

    Greedy agglomeration of a piecewise-constant (Ward / Mumford-Shah-like) energy: every
    node starts as its own region; the adjacent pair (a, b) with the smallest key ::

        key = w_a w_b / (w_a + w_b) * ||mu_a - mu_b||^2
              * ((w_a + w_b) / w_ref)^size_exponent / s_ab^boundary_exponent
              - boundary_weight * s_ab

    is merged, over and over (w: summed node weights, mu: weighted mean feature, s_ab:
    summed weight of the edges joining a and b, w_ref: total weight / n_superpoints, or
    / N without a target). The first factor is the rise of the within-region squared error
    (Ward's criterion, the dH of EZ-SP). Ties go to the pair with the smaller (min id, max
    id); the merged region keeps the smaller id. Only graph neighbours merge, so every
    superpoint is connected. Exact global greedy order through a best-partner heap:
    O(E log E + sum of merged-region degrees), sequential merging (identical output for
    any ``threads``).

    Knobs (measured in ``benchmarks/RESULTS.md``): plain Ward (all knobs 0) gives the
    highest boundary recall;
    ``boundary_exponent=1`` is the SPG-like "cost per unit of removed boundary" order
    (higher BP, much lower BR, many tiny leftovers); ``size_exponent > 0`` evens sizes
    (BR up, BP down); the additive ``boundary_weight`` lowered BR without raising BP.

    Point-cloud recipe (what ``segment(model=None)`` uses, all knobs 0): per node
    ``xyz / s`` (compactness; a larger spatial weight trades BR for regularity),
    linearity, planarity, scattering, verticality of the k-NN neighbourhood averaged
    over the neighbours, and a compressed height above the local ground. Learned
    embeddings can be used directly (append ``xyz / s`` for compactness).

    Parameters
    ----------
    edges : (E, 2) integer array
        Graph edges (node ids in [0, N)); direction, duplicates and self-loops are allowed
        (duplicates add up in ``s_ab``). A C-contiguous int32 array is used in place (no
        int64 copy: half the memory, same result); other integer types become int64.
    features : (N, C) float32/float64 array or tensor
        Per-node feature vectors (finite). float32 keeps region means in float32.
    weights : (N,) positive floats, optional
        Node masses (e.g. points per voxel); default 1.
    n_superpoints : int, optional
        Stop when this many regions remain (exact unless the graph has more connected
        components, which are never merged: then every component is returned).
    regularization : float, optional
        Stop when the cheapest key exceeds this value. With ``n_superpoints`` as well, the
        first of the two stops.
    edge_weights : (E,) non-negative floats, optional
        Per-edge weights for the boundary term (default 1).
    size_exponent : float
        Exponent of the size factor (0 = plain Ward; > 0 favours even sizes).
    boundary_weight : float
        Reward per unit of removed boundary (>= 0; 0 = none).
    boundary_exponent : float
        Divide the key by ``s_ab`` to this power (>= 0; 0 = none, 1 = SPG-like ratio order
        that favours compact regions with short boundaries).
    coarsen : float, optional
        None or 0 (default): the exact global greedy from the first merge. ``>= 1``: a fast
        parallel pre-phase first: synchronous rounds in which every region finds its best
        partner (same key and tie-break) and mutual-best pairs merge (only pairs with
        key <= ``regularization``), contracting the graph, until at most
        ``coarsen * n_superpoints`` regions remain or a round merges < 1 % of them; then the
        exact greedy finishes. Only pairs below the ``(m - n_superpoints) / m`` quantile of
        the regions' best keys merge in a round (the global order matters), and while
        ``>= 16 * n_superpoints`` regions remain, unmatched regions also join the pair
        their best partner belongs to. Same stopping guarantees (count, connectivity);
        identical output for any ``threads``; the partition differs slightly from the exact
        greedy's (a slightly higher Ward energy; the speed and quality trade-off is measured
        in ``benchmarks/RESULTS.md``).
    threads : int

    Returns
    -------
    (N,) int64
        Superpoint id per node, 0..S-1 numbered by smallest member node.
    """
    feats = as_float_matrix(features, "features")
    n = len(feats)
    e = _cluster_edges(edges, n)
    target, reg = _cluster_stop(n_superpoints, regularization, "n_superpoints")
    se, bw, be = _cluster_knobs(size_exponent, boundary_weight, boundary_exponent)
    co = _cluster_coarsen(coarsen)
    threads = check_threads(threads)
    w = _EMPTY_F64
    if weights is not None:
        w = np.ascontiguousarray(as_array(weights, "weights"), dtype=np.float64)
        if w.shape != (n,):
            raise InputError(
                f"weights: expected shape ({n},) (one per node), "
                f"got {describe(as_array(weights, 'weights'))}"
            )
        if n and not (np.isfinite(w).all() and (w > 0).all()):
            raise InputError("weights: expected finite values > 0")
    ew = _EMPTY_F64
    if edge_weights is not None:
        ew = np.ascontiguousarray(as_array(edge_weights, "edge_weights"), dtype=np.float64)
        if ew.shape != (len(e),):
            raise InputError(
                f"edge_weights: expected shape ({len(e)},) (one per edge), "
                f"got {describe(as_array(edge_weights, 'edge_weights'))}"
            )
        if len(ew) and not (np.isfinite(ew).all() and (ew >= 0).all()):
            raise InputError("edge_weights: expected finite values >= 0")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    fn = (
        _core.cluster_superpoints_f32
        if feats.dtype == np.float32
        else _core.cluster_superpoints_f64
    )
    return call(fn, e, feats, w, ew, target, reg, se, bw, be, co, threads)


def cluster_grid(
    image: Any,
    *,
    n_segments: int | None = None,
    regularization: float | None = None,
    mask: Any = None,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    boundary_exponent: float = 0.0,
    threads: int = 0,
) -> np.ndarray:
    """2-D superpixels: :func:`cluster_superpoints` on the 4-connected pixel grid.

    Parameters
    ----------
    image : (H, W, C) or (H, W) float array
        Per-pixel features (e.g. colour scaled to [0, 1] plus ``row / s, col / s`` for
        compactness); finite inside the mask.
    n_segments, regularization : stopping rules as in :func:`cluster_superpoints`.
    mask : (H, W) bool, optional
        Pixels to segment (default all); only masked pixels are joined.
    size_exponent, boundary_weight, boundary_exponent : as in :func:`cluster_superpoints`
        (each pixel weighs 1, each grid edge 1).
    threads : int

    Returns
    -------
    (H, W) int64
        Segment id per pixel, 0..S-1 numbered in raster order of first pixel; -1 outside
        the mask.
    """
    img = as_array(image, "image")
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise InputError(
            f"image: expected shape (H, W, C) or (H, W), got {describe(as_array(image, 'image'))}"
        )
    h, w, c = img.shape
    flat = as_float_matrix(img.reshape(h * w, c), "image", finite=False)
    m = None
    if mask is not None:
        m = as_array(mask, "mask")
        if m.shape != (h, w):
            raise InputError(f"mask: expected shape ({h}, {w}), got {describe(m)}")
        m = np.ascontiguousarray(m.astype(bool))
    inside = flat if m is None else flat[m.reshape(-1)]
    if inside.size and not np.isfinite(inside).all():
        raise InputError("image: expected finite values inside the mask, found NaN or inf")
    target, reg = _cluster_stop(n_segments, regularization, "n_segments")
    se, bw, be = _cluster_knobs(size_exponent, boundary_weight, boundary_exponent)
    threads = check_threads(threads)
    if h * w == 0:
        return np.zeros((h, w), dtype=np.int64)
    img3 = np.ascontiguousarray(flat.reshape(h, w, c))
    mk = np.zeros((0, 0), np.uint8) if m is None else m.view(np.uint8)
    fn = _core.cluster_grid_f32 if img3.dtype == np.float32 else _core.cluster_grid_f64
    return call(fn, img3, mk, target, reg, se, bw, be, threads)
