"""Voxel grids: :func:`voxelize`, occupied-cell counts and per-voxel reductions
(``cpp/bindings/voxel.cpp``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_float_matrix,
    as_index_array,
    as_points,
    check_count,
    check_positive,
    check_threads,
    describe,
)
from .common import call

__all__ = [
    "VoxelGrid",
    "voxelize",
    "occupied_cells",
    "voxel_mean",
    "voxel_majority",
]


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


def voxelize(
    xyz: Any, size: float, origin: Optional[Sequence[float]] = None, *, threads: int = 0
) -> VoxelGrid:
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
            raise InputError(
                f"origin: expected 3 finite values, got {describe(as_array(origin, 'origin'))}"
            )
        org = [float(v) for v in o]
    fn = _core.voxelize_f32 if pts.dtype == np.float32 else _core.voxelize_f64
    inv, coords, counts, means, order, offsets, origin_out = call(
        fn, pts, float(size), org, threads
    )
    return VoxelGrid(inv, coords, counts, means, order, offsets, origin_out, float(size))


def _check_grid(grid: Any) -> VoxelGrid:
    if not isinstance(grid, VoxelGrid):
        raise InputError(f"grid: expected a VoxelGrid from ops.voxelize, got {type(grid).__name__}")
    return grid


def occupied_cells(xyz: Any, size: float, factor: int = 1, *, threads: int = 0) -> tuple[int, int]:
    """Count the occupied cubes of edge ``size`` and of edge ``factor * size``.

    Cubes are aligned on multiples of their edge (cell ``floor(x / size)``, as
    :func:`voxelize` with its default origin, and parent ``floor(cell / factor)``), so the
    first count equals ``voxelize(xyz, size).n_voxels`` and, for an integer ``factor``, the
    second ``voxelize(xyz, factor * size).n_voxels`` up to floating-point rounding at cube
    faces. Keys only (one radix sort): about a third of the time of :func:`voxelize`.

    Returns
    -------
    (cells, parent_cells) : tuple of int
    """

    pts = as_points(xyz, "xyz")
    size = check_positive(size, "size")
    factor = check_count(factor, "factor", maximum=2**20)
    threads = check_threads(threads)
    fn = _core.occupied_cells_f32 if pts.dtype == np.float32 else _core.occupied_cells_f64
    cells, parents = call(fn, pts, float(size), int(factor), threads)
    return int(cells), int(parents)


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
    out = call(fn, arr2, grid.order, grid.offsets, threads)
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
    return call(_core.voxel_majority, lab, grid.order, grid.offsets, threads)
