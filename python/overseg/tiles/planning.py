"""The tile grid: square tiles of ``tile_size`` metres aligned on multiples of ``tile_size``
(so the tilings of neighbouring files line up), the rectangles a task reads, and the names
of the task results."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import InputError
from ..spatial import Tile, tile_index
from ..spatial import plan_tiles as plan_grid
from ..validation import as_array, as_float_matrix, check_positive, describe
from . import stages

__all__ = [
    "DEFAULT_TILE_SIZE",
    "DEFAULT_HALO",
    "Rect",
    "Tile",
    "plan_tiles",
    "grid",
    "tile_index",
    "in_rect",
    "cells_of",
    "tile_rect",
    "tile_load_rect",
    "window_rect",
    "core_mask",
    "origin",
    "tile_name",
    "window_name",
    "levels_name",
]

DEFAULT_TILE_SIZE = 100.0
DEFAULT_HALO = 5.0

#: (x0, y0, x1, y1), half-open
Rect = tuple[float, float, float, float]


def snap(value: float, step: float) -> float:
    """``value`` rounded to a positive multiple of ``step``."""
    snapped = max(1, round(value / step)) * step
    return float(snapped)


def grid(tile_size: float, halo: float, voxel_size: float | None) -> tuple[float, float]:
    """Checked (tile_size, halo), snapped to multiples of ``voxel_size`` when given."""
    tile_size = check_positive(tile_size, "tile_size")
    if halo != 0:
        halo = check_positive(halo, "halo")
    if voxel_size is not None:
        voxel_size = check_positive(voxel_size, "voxel_size")
        tile_size = snap(tile_size, voxel_size)
        halo = 0.0 if halo == 0 else snap(halo, voxel_size)
    return float(tile_size), float(halo)


def plan_tiles(
    xyz: Any,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    *,
    voxel_size: float | None = None,
) -> list[Tile]:
    """Non-empty tiles covering ``xyz``, in row-major order of (iy, ix).

    ``tile_size`` and ``halo`` are snapped to multiples of ``voxel_size`` (None:
    :func:`overseg.choose_voxel_size` of the geometric mode on ``xyz``).
    """
    pts = as_float_matrix(as_array(xyz, "xyz"), "xyz")
    if pts.shape[1] < 2:
        raise InputError(f"xyz: expected shape (N, 3), got {describe(pts)}")
    if voxel_size is None:
        if pts.shape[1] < 3:
            raise InputError(f"xyz: voxel_size=None needs (N, 3) coordinates, got {describe(pts)}")
        voxel_size = stages.choose_voxel_size(pts)
    tile_size, halo = grid(tile_size, halo, voxel_size)
    if len(pts) == 0:
        return []
    return plan_grid(pts[:, :2], tile_size, halo)[0]


def in_rect(xy: np.ndarray, rect: Rect) -> np.ndarray:
    """Mask of the points of ``xy`` inside the half-open rectangle."""
    return (
        (xy[:, 0] >= rect[0]) & (xy[:, 0] < rect[2]) & (xy[:, 1] >= rect[1]) & (xy[:, 1] < rect[3])
    )


def cells_of(rect: Rect, tile_size: float) -> list[tuple[int, int]]:
    """(iy, ix) of the tiles a rectangle overlaps."""
    x0, y0 = math.floor(rect[0] / tile_size), math.floor(rect[1] / tile_size)
    # inclusive upper cells: floor(x / size) of a point just below the edge may round up to it
    x1, y1 = math.floor(rect[2] / tile_size), math.floor(rect[3] / tile_size)
    return [(iy, ix) for iy in range(y0, y1 + 1) for ix in range(x0, x1 + 1)]


def tile_rect(t: tuple[int, int], ts: float, grow: float = 0.0) -> Rect:
    """The core square of tile ``(iy, ix)``, grown by ``grow`` on every side."""
    iy, ix = t
    return (ix * ts - grow, iy * ts - grow, (ix + 1) * ts + grow, (iy + 1) * ts + grow)


def tile_load_rect(cell: tuple[int, int], tile_size: float, halo: float) -> Rect:
    """What a tile task reads: core + halo + a rounding margin for its core test."""
    return tile_rect(cell, tile_size, halo + 1e-6)


def window_rect(c: tuple[int, int], ts: float, grow: float = 0.0) -> Rect:
    """The tile-sized square centred on the corner (ix * ts, iy * ts)."""
    iy, ix = c
    h = ts / 2
    return (ix * ts - h - grow, iy * ts - h - grow, ix * ts + h + grow, iy * ts + h + grow)


def core_mask(
    xy: np.ndarray, cell: tuple[int, int], tile_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """(tile index of every point, mask of the points in the core of ``cell``): the
    planner's own test, not the rectangle's."""
    idx = tile_index(xy, tile_size)
    return idx, (idx[:, 0] == cell[1]) & (idx[:, 1] == cell[0])


def origin(cells: list[tuple[int, int]], ts: float) -> tuple[float, float, float]:
    """The frame of every tile's coordinate sums: the corner of the first tile."""
    iy, ix = min(cells) if cells else (0, 0)
    return (ix * ts, iy * ts, 0.0)


def tile_name(c: tuple[int, int]) -> str:
    return f"tile_y{c[0]}_x{c[1]}"


def window_name(c: tuple[int, int]) -> str:
    return f"window_y{c[0]}_x{c[1]}"


def levels_name(c: tuple[int, int], graph: bool) -> str:
    return f"{'graph' if graph else 'levels'}_y{c[0]}_x{c[1]}"
