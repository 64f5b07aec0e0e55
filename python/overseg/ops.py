"""Validated wrappers of every native kernel.

This is the only module that imports :mod:`overseg._core`. Each function accepts numpy
arrays or torch tensors (moved to the CPU), checks shapes, dtypes, finiteness and index
ranges, and raises :class:`overseg.errors.InputError` with a message that names the
argument, what was expected and what was given. Results are numpy arrays or small
dataclasses of numpy arrays. Every function takes ``threads`` (0 = all cores) and gives
the same result for any thread count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from . import _core
from ._validate import (
    as_array,
    as_edges,
    as_float_matrix,
    as_index_array,
    as_points,
    check_positive,
    check_threads,
    describe,
)
from .errors import InputError

__all__ = [
    "VoxelGrid",
    "voxelize",
    "voxel_mean",
    "voxel_majority",
    "hardware_threads",
]


def hardware_threads() -> int:
    """Number of threads ``threads=0`` resolves to."""
    return int(_core.hardware_threads())


def _call(fn, *args):
    """Run a kernel, turning its std::invalid_argument (ValueError) into InputError."""
    try:
        return fn(*args)
    except InputError:
        raise
    except (ValueError, IndexError) as exc:
        raise InputError(str(exc)) from None


# ---------------------------------------------------------------- voxel


@dataclass(frozen=True)
class VoxelGrid:
    """Result of :func:`voxelize`.

    Attributes
    ----------
    inverse : (N,) int64
        Voxel id of each input point, 0..M-1.
    coords : (M, 3) int32
        Integer voxel coordinates relative to ``origin``; voxel ``(i, j, k)`` covers
        ``origin + [i, i+1) * size`` and so on. Sorted lexicographically (x, y, z).
    counts : (M,) int64
        Points per voxel.
    means : (M, 3) float64
        Mean coordinate of each voxel's points, in the input frame.
    order : (N,) int64
        Point ids grouped by voxel: the points of voxel v are
        ``order[offsets[v]:offsets[v + 1]]`` (ascending point id within a voxel).
    offsets : (M + 1,) int64
        CSR offsets into ``order``.
    origin : (3,) float64
        Corner of voxel (0, 0, 0).
    size : float
        Edge length of a voxel.
    """

    inverse: np.ndarray
    coords: np.ndarray
    counts: np.ndarray
    means: np.ndarray
    order: np.ndarray
    offsets: np.ndarray
    origin: np.ndarray
    size: float

    @property
    def n_voxels(self) -> int:
        return int(len(self.counts))

    @property
    def n_points(self) -> int:
        return int(len(self.inverse))


def voxelize(xyz: Any, size: float, origin: Optional[Sequence[float]] = None, *, threads: int = 0) -> VoxelGrid:
    """Group points into cubic voxels.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
        Coordinates; any scale (UTM coordinates are handled in float64 internally).
    size : float
        Voxel edge length, > 0.
    origin : 3 floats, optional
        Corner of voxel (0, 0, 0). By default the grid-aligned floor of the minimum
        (a multiple of ``size``), so coordinates start at 0 and grids of different
        tiles line up.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    VoxelGrid
        Voxels in lexicographic order of their integer coordinates (as ``np.unique(...,
        axis=0)``), the point-to-voxel map and per-voxel counts and means.
    """
    pts = as_points(xyz, "xyz")
    size = check_positive(size, "size")
    threads = check_threads(threads)
    org = None
    if origin is not None:
        o = as_array(origin, "origin").astype(np.float64).reshape(-1)
        if o.shape != (3,) or not np.isfinite(o).all():
            raise InputError(f"origin: expected 3 finite values, got {describe(as_array(origin, 'origin'))}")
        org = [float(v) for v in o]
    fn = _core.voxelize_f32 if pts.dtype == np.float32 else _core.voxelize_f64
    inv, coords, counts, means, order, offsets, origin_out = _call(fn, pts, float(size), org, threads)
    return VoxelGrid(inv, coords, counts, means, order, offsets, origin_out, float(size))


def _check_grid(grid: Any) -> VoxelGrid:
    if not isinstance(grid, VoxelGrid):
        raise InputError(f"grid: expected a VoxelGrid from ops.voxelize, got {type(grid).__name__}")
    return grid


def voxel_mean(values: Any, grid: VoxelGrid, *, threads: int = 0) -> np.ndarray:
    """Average any per-point attribute over the voxels of ``grid``.

    Parameters
    ----------
    values : (N,) or (N, C) numeric array
        One row per point of the voxelized cloud.
    grid : VoxelGrid
    threads : int

    Returns
    -------
    (M,) or (M, C) float64
    """
    grid = _check_grid(grid)
    arr = as_array(values, "values")
    one_d = arr.ndim == 1
    arr2 = as_float_matrix(arr.reshape(len(arr), -1) if arr.ndim >= 1 else arr, "values")
    if len(arr2) != grid.n_points:
        raise InputError(f"values: expected one row per point ({grid.n_points}), got {len(arr2)}")
    threads = check_threads(threads)
    fn = _core.voxel_mean_f32 if arr2.dtype == np.float32 else _core.voxel_mean_f64
    out = _call(fn, arr2, grid.order, grid.offsets, threads)
    return out[:, 0] if one_d else out


def voxel_majority(labels: Any, grid: VoxelGrid, *, threads: int = 0) -> np.ndarray:
    """Most frequent non-negative label per voxel (-1 where a voxel has none; ties -> smallest).

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    grid : VoxelGrid

    Returns
    -------
    (M,) int64
    """
    grid = _check_grid(grid)
    lab = as_index_array(labels, "labels", length=grid.n_points)
    threads = check_threads(threads)
    return _call(_core.voxel_majority, lab, grid.order, grid.offsets, threads)


# ---------------------------------------------------------------- neighbors


# ---------------------------------------------------------------- bev


# ---------------------------------------------------------------- regions

__all__ += ["split_components", "merge_small"]


def _region_inputs(edges: Any, region: Any, label: Any):
    reg = as_index_array(region, "region", low=-1)
    n = len(reg)
    lab = as_index_array(label, "label", length=n)
    e = as_edges(edges, "edges", n_nodes=n)
    return e, reg, lab


def split_components(edges: Any, region: Any, label: Any, *, threads: int = 0) -> np.ndarray:
    """Split regions into connected pieces of constant label.

    Two nodes end up in the same output region when a path of edges joins them whose
    every node has their region and their label. Union-find, O(E + N).

    Parameters
    ----------
    edges : (E, 2) integer array
        Undirected graph edges (node ids in [0, N)); direction, duplicates and self-loops
        do not matter.
    region : (N,) integer array
        Input region id per node (any non-negative values), -1 = no region.
    label : (N,) integer array
        Semantic label per node; -1 is treated as a label value of its own.
    threads : int
        Worker threads, 0 = all cores (same result for any value).

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 numbered in order of each region's smallest node id; -1 where
        ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    threads = check_threads(threads)
    return _call(_core.split_components, e, reg, lab, threads)


def merge_small(edges: Any, region: Any, label: Any, min_size: int, *, threads: int = 0) -> np.ndarray:
    """Merge regions of fewer than ``min_size`` nodes into an adjacent region of the same label.

    Rule (deterministic): regions are first numbered by smallest member node; a region's
    label is the most frequent label of its nodes (ties -> smallest; -1 counts as a value).
    Two regions are adjacent when edges join them, and their connection is the number of
    such edges (duplicates count). Small regions are taken in ascending (size, id) order;
    each merges into the same-label adjacent region with the most connecting edges (ties:
    the larger region, then the smaller id), which keeps its id and grows, and is taken
    again later while still small. A small region with no same-label neighbour is kept.
    Runs until no small region can merge. O(E log E).

    Parameters
    ----------
    edges : (E, 2) integer array
        Graph edges, node ids in [0, N).
    region : (N,) integer array
        Region id per node (any non-negative values), -1 = none (never merged, stays -1).
    label : (N,) integer array
        Label per node.
    min_size : int
        Regions with fewer nodes than this are merged (>= 1; 1 changes nothing but the
        numbering).
    threads : int

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 in order of smallest member node id; -1 where ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    min_size = check_positive(min_size, "min_size", integer=True)
    threads = check_threads(threads)
    return _call(_core.merge_small, e, reg, lab, int(min_size), threads)



# ---------------------------------------------------------------- cluster


# ---------------------------------------------------------------- serialize

__all__ += ["SERIALIZE_ORDERS", "serialize"]

SERIALIZE_ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")
_MAX_DEPTH = 21


def _as_grid_coords(x: Any, name: str = "grid_coords") -> np.ndarray:
    """(N, 3) C-contiguous int64 grid coordinates (any integer dtype, numpy or torch)."""
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected an integer array of shape (N, 3), got {describe(arr)}")
    return as_index_array(arr, name, ndim=2)


def _as_batch(batch: Any, n: int) -> Optional[np.ndarray]:
    if batch is None:
        return None
    return as_index_array(batch, "batch", length=n, low=0)


def serialize(
    grid_coords: Any,
    order: str = "z",
    *,
    batch: Any = None,
    depth: Optional[int] = None,
    threads: int = 0,
) -> np.ndarray:
    """Space-filling-curve codes of integer grid cells (PointTransformerV3 serialization).

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
        Non-negative cell coordinates (e.g. ``VoxelGrid.coords``), each ``< 2**depth``.
    order : {"z", "z-trans", "hilbert", "hilbert-trans"}
        ``"z"``: Morton code, bits of (x, y, z) interleaved with x most significant in each
        3-bit group. ``"hilbert"``: 3-D Hilbert index (Skilling's transpose algorithm), so
        consecutive codes are face-adjacent cells. The ``-trans`` variants encode the
        permuted cell (y, x, z), as PTv3 does, giving a second, differently oriented curve.
    batch : (N,) integer array, optional
        Sample index >= 0 of each cell, stored in the bits above the ``3 * depth`` curve
        bits, so sorting the codes groups cells by sample first.
    depth : int, optional
        Bits per axis, 1..21. Default: the smallest depth with ``max(grid_coords) <
        2**depth`` (PTv3 computes it the same way from the batch's largest coordinate). The
        code uses ``3 * depth`` bits plus the bits of the largest batch index, at most 63.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    (N,) int64
        Codes in ``[0, 2**63)``: distinct for distinct cells of the same batch, so
        ``np.argsort(codes)`` is the serialization order and its inverse the
        deserialization.
    """
    if order not in SERIALIZE_ORDERS:
        raise InputError(f"order: expected one of {SERIALIZE_ORDERS}, got {order!r}")
    coords = _as_grid_coords(grid_coords)
    n = len(coords)
    bat = _as_batch(batch, n)
    threads = check_threads(threads)
    if n and coords.min() < 0:
        raise InputError(f"grid_coords: expected values >= 0, found {int(coords.min())}")
    cmax = int(coords.max()) if n else 0
    if depth is None:
        depth = max(1, cmax.bit_length())
        if depth > _MAX_DEPTH:
            raise InputError(
                f"grid_coords: expected values < 2**{_MAX_DEPTH} (63-bit codes), found {cmax}"
            )
    else:
        if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or not 1 <= depth <= _MAX_DEPTH:
            raise InputError(f"depth: expected an integer in 1..{_MAX_DEPTH}, got {depth!r}")
        depth = int(depth)
        if cmax >= (1 << depth):
            raise InputError(f"grid_coords: expected values < 2**depth = {1 << depth}, found {cmax}")
    if bat is not None and n:
        bits = int(bat.max()).bit_length()
        if 3 * depth + bits > 63:
            raise InputError(
                f"batch: largest index {int(bat.max())} needs {bits} bits, but depth {depth} leaves "
                f"{63 - 3 * depth} of the 63 code bits"
            )
    return _call(_core.serialize, coords, bat, SERIALIZE_ORDERS.index(order), depth, threads)


# ---------------------------------------------------------------- features


# ---------------------------------------------------------------- metrics


# ---------------------------------------------------------------- baselines
