"""Exact k nearest neighbours and the graphs built from them
(``cpp/bindings/neighbors.cpp``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_points,
    check_count,
    check_nonnegative,
    check_threads,
)
from .common import call, check_index_dtype, index_table
from .features import GeometricFeatures

__all__ = [
    "knn",
    "knn_query",
    "knn_edges",
    "knn_graph",
    "symmetric_edges",
]


def _check_k(k: Any) -> int:
    return check_count(k, "k")


def _check_radius(max_radius: Any) -> float:
    """max_radius >= 0; inf = no limit."""
    return check_nonnegative(max_radius, "max_radius", allow_inf=True)


def knn_origin(pts: np.ndarray) -> Optional[list]:
    """Frame the kNN kernels work in: float64 input is recentred (in float64) on the
    whole-metre centre of its bounding box; float32 input is used as is (differences of
    float32 values are exact in float64)."""
    if pts.dtype != np.float64 or len(pts) == 0:
        return None
    # column by column: numpy's axis-0 reduction of an (N, 3) array is ~14x slower
    lo = np.array([pts[:, i].min() for i in range(pts.shape[1])])
    hi = np.array([pts[:, i].max() for i in range(pts.shape[1])])
    centre = np.floor((lo + hi) / 2.0)
    return [float(v) for v in centre]


_KNN_ALGORITHMS = {"auto": 0, "kdtree": 1, "grid": 2}


def knn(
    xyz: Any,
    k: int,
    *,
    max_radius: float = float("inf"),
    threads: int = 0,
    return_distances: bool = True,
    index_dtype: Any = np.int64,
    algorithm: str = "auto",
) -> tuple[np.ndarray, np.ndarray] | np.ndarray:
    """Exact k nearest neighbours of every point among the other points.

    The result is the exact top-k under the order (squared distance, index): ties are
    broken by the smaller index, so the output is deterministic and identical for any
    thread count and any ``algorithm``. A point never lists itself; duplicates of it
    (distance 0) are neighbours.

    Search (``algorithm="auto"``, 64 points or more): the points are bucketed into cubic
    cells sized so that a point's cell holds about max(4, k/2) points (estimated on a
    subsample); the queries of one cell share the candidates of its 3x3x3 block, and a
    query is final once its k-th candidate is strictly nearer than anything outside the
    searched block, else the block grows ring by ring (the rare queries still open after
    16 rings finish on the kd-tree). ``"kdtree"``: a bucket kd-tree with tight node boxes
    searched from each point's own leaf. Both give the same answer.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
        Coordinates. Squared distances are computed in float64 from the input values
        (float64 input is first recentred in float64 on its bounding-box centre, so UTM
        coordinates lose nothing).
    k : int
        Neighbours per point, > 0. Rows are padded when fewer exist.
    max_radius : float, optional
        Only neighbours with ``distance <= max_radius`` are returned (>= 0; inf = no limit).
    threads : int
        Worker threads, 0 = all cores.
    return_distances : bool
        False: return the index table only (saves N x k float32 and their square roots).
    index_dtype : numpy.int64 or numpy.int32
        int32 halves the table (N < 2^31); :func:`symmetric_edges`,
        :func:`geometric_features` and :func:`smooth_rows` take it without a copy.
    algorithm : "auto", "grid" or "kdtree"
        Search structure (same result; for benchmarks and tests).

    Returns
    -------
    indices : (N, k) int64 (or int32)
        Neighbour ids sorted by increasing distance (then id); -1 padding.
    distances : (N, k) float32, only with ``return_distances=True``
        Euclidean distances (float64 computation rounded to float32); +inf padding.
    """
    pts = as_points(xyz, "xyz")
    k = _check_k(k)
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    int32 = check_index_dtype(index_dtype)
    if algorithm not in _KNN_ALGORITHMS:
        raise InputError(f"algorithm: expected one of {sorted(_KNN_ALGORITHMS)}, got {algorithm!r}")
    fn = _core.knn_f32 if pts.dtype == np.float32 else _core.knn_f64
    idx, dist = call(
        fn,
        pts,
        k,
        r,
        knn_origin(pts),
        threads,
        bool(return_distances),
        int32,
        _KNN_ALGORITHMS[algorithm],
        0.0,
    )
    return (idx, dist) if return_distances else idx


def knn_query(
    ref_xyz: Any, query_xyz: Any, k: int, *, max_radius: float = float("inf"), threads: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Exact k nearest reference points of each query point (e.g. for label transfer).

    Same search and tie rule as :func:`knn`, but nothing is excluded: a query point that
    coincides with a reference point gets it at distance 0.

    Parameters
    ----------
    ref_xyz : (M, 3) float32 or float64
        Reference points (the tree is built on them).
    query_xyz : (Q, 3) float32 or float64
        Query points. When either array is float64 both are used in float64, recentred
        on the reference cloud's bounding-box centre.
    k, max_radius, threads
        As in :func:`knn`.

    Returns
    -------
    indices : (Q, k) int64 into ``ref_xyz`` (-1 padding)
    distances : (Q, k) float32 (+inf padding)
    """
    ref = as_points(ref_xyz, "ref_xyz")
    qry = as_points(query_xyz, "query_xyz")
    k = _check_k(k)
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    if ref.dtype != qry.dtype:
        ref = ref.astype(np.float64)
        qry = qry.astype(np.float64)
    fn = _core.knn_query_f32 if ref.dtype == np.float32 else _core.knn_query_f64
    return call(fn, ref, qry, k, r, knn_origin(ref), threads)


def symmetric_edges(indices: Any, *, threads: int = 0) -> np.ndarray:
    """Unique undirected edges of a neighbour table.

    The partners j > i of node i are row i's entries above i (sorted per row) merged with
    the rows j > i that list i while row i does not list j (found from row j, radix-sorted
    pairs): O(N k^2) time for the row searches (k small), scratch only for the one-way
    pairs besides the result.

    Parameters
    ----------
    indices : (N, k) integer array (int32 is used without a copy)
        Row i lists neighbours of node i; -1 entries (padding) and entries equal to i
        are ignored.
    threads : int

    Returns
    -------
    (E, 2) int64
        Pairs ``(i, j)`` with ``i < j``, each once, sorted lexicographically.
    """
    arr = as_array(indices, "indices")
    idx = index_table(arr, "indices", None, len(arr) if arr.ndim == 2 else 0)
    threads = check_threads(threads)
    fn = _core.knn_edges_i32 if idx.dtype == np.int32 else _core.knn_edges
    return call(fn, idx, threads)


def knn_edges(
    xyz: Any, k: int, *, max_radius: float = float("inf"), threads: int = 0
) -> np.ndarray:
    """Symmetric k-NN graph: the union of ``i -> knn(i)`` edges made undirected.

    Parameters
    ----------
    xyz, k, max_radius, threads
        As in :func:`knn`.

    Returns
    -------
    (E, 2) int64
        Unique pairs ``(i, j)``, ``i < j``, sorted lexicographically (``{i, j}`` is an
        edge when j is among the k nearest of i or i among the k nearest of j).
    """
    pts = as_points(xyz, "xyz")
    int32 = len(pts) < 2**31 - 1
    indices = knn(
        pts,
        k,
        max_radius=max_radius,
        threads=threads,
        return_distances=False,
        index_dtype=np.int32 if int32 else np.int64,
    )
    threads = check_threads(threads)
    return call(_core.knn_edges_i32 if int32 else _core.knn_edges, indices, threads)


def knn_graph(
    xyz: Any,
    k: int,
    k_graph: int,
    *,
    max_radius: float = float("inf"),
    threads: int = 0,
    index_dtype: Any = np.int32,
    features: bool = False,
    edge_dtype: Any = np.int64,
) -> tuple:
    """One :func:`knn` pass giving both the neighbour table and a symmetric graph.

    Equivalent to ``nb = knn(xyz, k, return_distances=False, index_dtype=index_dtype)``
    followed by ``symmetric_edges(nb[:, :k_graph])``, without the sliced copy, the
    distances or a second validation pass. With ``features=True`` also
    ``geometric_features(xyz, nb)``, bit-identical, computed in the same pass: each row's
    covariance is formed as soon as its neighbours are final, from the coordinates of the
    candidates just scanned (still in cache) instead of N x k random reads afterwards.

    Parameters
    ----------
    xyz, k, max_radius, threads
        As in :func:`knn`.
    k_graph : int
        Columns of the table (nearest first) that make the graph, 0 <= k_graph <= k.
    index_dtype : numpy.int32 (default) or numpy.int64
        Dtype of the returned table (int32 needs N < 2^31).
    edge_dtype : numpy.int64 (default) or numpy.int32
        Dtype of the returned edges; int32 (N < 2^31) is written directly, at half the
        memory of int64 and without a converted copy.
    features : bool
        Also return the :class:`GeometricFeatures` of the table.

    Returns
    -------
    neighbors : (N, k) int32 (or int64), -1 padding
    edges : (E, 2) int64 (or int32)
        Unique pairs ``(i, j)``, ``i < j``, sorted lexicographically.
    geometric : GeometricFeatures, only with ``features=True``
        Equal to ``geometric_features(xyz, neighbors)``.
    """

    pts = as_points(xyz, "xyz")
    k = _check_k(k)
    k_graph = check_count(k_graph, "k_graph", minimum=0, maximum=k)
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    int32 = check_index_dtype(index_dtype)
    edges32 = check_index_dtype(edge_dtype, "edge_dtype")
    if not isinstance(features, (bool, np.bool_)):
        raise InputError(f"features: expected a bool, got {features!r}")
    fn = _core.knn_graph_f32 if pts.dtype == np.float32 else _core.knn_graph_f64
    out = call(
        fn, pts, k, int(k_graph), r, knn_origin(pts), threads, int32, bool(features), edges32
    )
    if not features:
        return out
    return out[0], out[1], GeometricFeatures(*out[2:])
