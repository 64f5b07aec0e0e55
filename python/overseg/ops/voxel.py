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
from .common import call, check_index_dtype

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
    inverse : (N,) int64 (int32 with ``index_dtype=np.int32``)
        Voxel id of each input point, 0..M-1.
    coords : (M, 3) int32, or None when not asked for
        Integer voxel coordinates relative to ``origin``; voxel ``(i, j, k)`` covers
        ``origin + [i, i+1) * size`` and so on. Sorted lexicographically (x, y, z).
    counts : (M,) int64
        Points per voxel.
    means : (M, 3) float64, or None when not asked for
        Mean coordinate of each voxel's points, in the input frame.
    order : (N,) int64, or None when not asked for
        Point ids grouped by voxel: the points of voxel v are
        ``order[offsets[v]:offsets[v + 1]]`` (ascending point id within a voxel).
    offsets : (M + 1,) int64
        CSR offsets into ``order``.
    origin : (3,) float64
        Corner of voxel (0, 0, 0).
    size : float
        Edge length of a voxel.
    local : (M, 3) float32, or None when not asked for
        ``means - origin``: the float64 difference rounded once to float32 (what
        ``np.subtract(means, origin, out=float32_array, casting="same_kind")`` gives).
    """

    inverse: np.ndarray
    coords: Optional[np.ndarray]
    counts: np.ndarray
    means: Optional[np.ndarray]
    order: Optional[np.ndarray]
    offsets: np.ndarray
    origin: np.ndarray
    size: float
    local: Optional[np.ndarray] = None

    @property
    def n_voxels(self) -> int:
        return int(len(self.counts))

    @property
    def n_points(self) -> int:
        return int(len(self.inverse))


def voxelize(
    xyz: Any,
    size: float,
    origin: Optional[Sequence[float]] = None,
    *,
    threads: int = 0,
    index_dtype: Any = np.int64,
    coords: bool = True,
    means: bool = True,
    order: bool = True,
    local: bool = False,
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
    index_dtype : numpy.int64 (default) or numpy.int32
        Dtype of ``inverse``; int32 is written directly (no converted copy) when the voxel
        ids fit (M < 2^31), else int64.
    coords, means, order : bool
        Whether to compute these arrays (None otherwise: one big fresh array less each;
        :func:`voxel_mean` and :func:`voxel_majority` need ``order``).
    local : bool
        Also ``local = means - origin`` as float32, computed with the means (the means
        themselves need not be kept).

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
    int32 = check_index_dtype(index_dtype)
    fn = _core.voxelize_f32 if pts.dtype == np.float32 else _core.voxelize_f64
    flags = [bool(coords), bool(means), bool(local), bool(order)]
    inv, crd, counts, mns, odr, offsets, origin_out, loc = call(
        fn, pts, float(size), org, threads, int32, *flags
    )
    return VoxelGrid(inv, crd, counts, mns, odr, offsets, origin_out, float(size), loc)


def _check_grid(grid: Any) -> VoxelGrid:
    if not isinstance(grid, VoxelGrid):
        raise InputError(f"grid: expected a VoxelGrid from ops.voxelize, got {type(grid).__name__}")
    if grid.order is None:
        raise InputError("grid: made without the point order (ops.voxelize(..., order=False))")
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
