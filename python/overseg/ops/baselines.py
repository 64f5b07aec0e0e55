"""Peer baselines: VCCS supervoxels, voxel adjacency and the l0 (Potts) partition
(``cpp/bindings/baselines.cpp``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_edges,
    as_float_matrix,
    check_count,
    check_nonnegative,
    check_positive,
    check_threads,
    describe,
)
from .common import call

__all__ = [
    "vccs",
    "voxel_adjacency",
    "l0_partition",
]


def _as_voxel_coords(coords: Any, name: str = "coords") -> np.ndarray:
    arr = as_array(coords, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(
            f"{name}: expected integer voxel coordinates of shape (M, 3), got {describe(arr)}"
        )
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name}: expected an integer array, got {describe(arr)}")
    if arr.size and (arr.min() < -(2**31) or arr.max() >= 2**31):
        raise InputError(f"{name}: voxel coordinates must fit int32")
    return np.ascontiguousarray(arr, dtype=np.int32)


def _optional_rows(x: Any, name: str, m: int, cols: int) -> Optional[np.ndarray]:
    if x is None:
        return None
    arr = as_float_matrix(x, name, cols=cols)
    if len(arr) != m:
        raise InputError(f"{name}: expected one row per voxel ({m}), got {len(arr)}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def voxel_adjacency(coords: Any, *, threads: int = 0) -> np.ndarray:
    """26-neighbourhood adjacency of integer voxel coordinates.

    Parameters
    ----------
    coords : (M, 3) integer array, unique rows (e.g. ``VoxelGrid.coords``)

    Returns
    -------
    (E, 2) int64 undirected edges i < j, sorted lexicographically.
    """
    c = _as_voxel_coords(coords)
    threads = check_threads(threads)
    if len(c) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return call(_core.voxel_adjacency, c, threads)


def vccs(
    centroids: Any,
    coords: Any,
    *,
    voxel_resolution: float,
    seed_resolution: float,
    normals: Any = None,
    colors: Any = None,
    spatial_importance: float = 1.0,
    normal_importance: float = 1.0,
    color_importance: float = 0.2,
    refine_iterations: int = 2,
    threads: int = 0,
) -> np.ndarray:
    """VCCS supervoxels (Papon et al., CVPR 2013) over an already voxelised cloud.

    Seeds on a ``seed_resolution`` grid (occupancy-filtered), flow-constrained breadth-first
    growth over the 26-adjacency with the distance
    ``D = sqrt(wc Dc^2 + ws Ds^2 / (3 R_seed^2) + wn Dn^2)``, ``refine_iterations`` reseeding
    rounds, then unreached voxels attached by adjacency BFS and every supervoxel made
    26-connected (see ``cpp/include/overseg/baselines.hpp``).

    Parameters
    ----------
    centroids : (M, 3) float array
        Voxel centroids (recentred coordinates recommended; float64 internally).
    coords : (M, 3) integer array
        Unique integer voxel coordinates at ``voxel_resolution`` (``VoxelGrid.coords``).
    voxel_resolution, seed_resolution : float > 0
        Voxel pitch and seed-grid pitch (metres). ``seed_resolution`` is the count knob:
        larger gives fewer supervoxels.
    normals : (M, 3) float, optional
        Per-voxel unit normals; computed by PCA of the 5x5x5 voxel block when omitted.
    colors : (M, 3) float in [0, 1], optional
        Per-voxel colour; the colour term is absent without it.
    spatial_importance, normal_importance, color_importance : float >= 0
        ws, wn, wc of the distance.
    refine_iterations : int >= 0

    Returns
    -------
    (M,) int64 supervoxel id 0..S-1 per voxel, numbered by smallest voxel id; each
    supervoxel is connected in the 26-adjacency.
    """
    cen = as_float_matrix(centroids, "centroids", cols=3)
    m = len(cen)
    c = _as_voxel_coords(coords)
    if len(c) != m:
        raise InputError(f"coords: expected one row per centroid ({m}), got {len(c)}")
    nrm = _optional_rows(normals, "normals", m, 3)
    col = _optional_rows(colors, "colors", m, 3)
    vr = check_positive(voxel_resolution, "voxel_resolution")
    sr = check_positive(seed_resolution, "seed_resolution")
    imp = []
    for name, v in (
        ("spatial_importance", spatial_importance),
        ("normal_importance", normal_importance),
        ("color_importance", color_importance),
    ):
        imp.append(check_nonnegative(v, name))
    refine_iterations = check_count(refine_iterations, "refine_iterations", minimum=0)
    threads = check_threads(threads)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    cen = np.ascontiguousarray(cen, dtype=np.float64)
    return call(
        _core.vccs,
        cen,
        c,
        nrm,
        col,
        vr,
        sr,
        imp[0],
        imp[1],
        imp[2],
        int(refine_iterations),
        threads,
    )


def l0_partition(
    features: Any,
    edges: Any,
    *,
    reg_strength: float,
    edge_weights: Any = None,
    node_weights: Any = None,
    min_components: int = 1,
    threads: int = 0,
) -> np.ndarray:
    """Greedy l0 (Potts) partition of a graph signal, SPG's partition energy.

    Approximately minimises ``sum_i w_i ||f_i - mean_{P(i)}||^2 + reg_strength *
    sum_{cut (i,j)} w_ij`` by merging adjacent components in increasing order of
    ``dF / W_AB`` (fidelity increase over shared boundary weight) while that ratio is below
    ``reg_strength`` (see ``cpp/include/overseg/baselines.hpp``). The merge order does not
    depend on ``reg_strength``, so the component count is monotone (non-increasing) in it.

    Parameters
    ----------
    features : (N, D) float array
    edges : (E, 2) integer array, any direction (duplicates are summed)
    reg_strength : float >= 0
    edge_weights : (E,) float >= 0, optional (1)
    node_weights : (N,) float > 0, optional (1)
    min_components : int >= 1
        Stop merging once this many components remain.

    Returns
    -------
    (N,) int64 component ids 0..K-1 numbered by smallest node id; every component is
    connected over ``edges``.
    """
    f = as_float_matrix(features, "features")
    n = len(f)
    e = as_edges(edges, "edges", n_nodes=max(n, 1)) if n else np.zeros((0, 2), dtype=np.int64)
    reg_strength = check_nonnegative(reg_strength, "reg_strength", allow_inf=True)
    ew = None
    if edge_weights is not None:
        ew = np.ascontiguousarray(as_array(edge_weights, "edge_weights"), dtype=np.float64).reshape(
            -1
        )
        if len(ew) != len(e):
            raise InputError(f"edge_weights: expected one value per edge ({len(e)}), got {len(ew)}")
        if ew.size and (not np.isfinite(ew).all() or ew.min() < 0):
            raise InputError("edge_weights: expected finite values >= 0")
    nw = None
    if node_weights is not None:
        nw = np.ascontiguousarray(as_array(node_weights, "node_weights"), dtype=np.float64).reshape(
            -1
        )
        if len(nw) != n:
            raise InputError(f"node_weights: expected one value per node ({n}), got {len(nw)}")
        if nw.size and (not np.isfinite(nw).all() or nw.min() <= 0):
            raise InputError("node_weights: expected finite values > 0")
    min_components = check_count(min_components, "min_components")
    threads = check_threads(threads)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    f32 = np.ascontiguousarray(f, dtype=np.float32)
    return call(
        _core.l0_partition, f32, e, ew, nw, float(reg_strength), int(min_components), threads
    )
