"""Spatial helpers shared by every pipeline: the local ground estimate and square tilings.

One grid alignment everywhere: cells, tiles and blocks of edge ``s`` are the squares
``[i s, (i + 1) s) x [j s, (j + 1) s)`` of the coordinate frame the points are given in
(the real-world frame, or a local frame together with its float64 ``origin``), so the
tilings of neighbouring scans line up and a tile computes the same ground estimate as the
whole scan wherever its halo covers the estimate's window.

- :func:`height_above_ground`: height of each point above the lowest point in a window of
  ground cells around it (a minimum filter over a BEV raster of per-cell minima).
- :func:`tile_index`, :func:`plan_tiles`, :class:`Tile`, :func:`tile_members`: disjoint
  square tile cores with a halo band of context (``overseg.tiles``, learned inference).
- :func:`grid_blocks`: square blocks on a grid of step ``size - overlap`` (dataset
  construction), the same alignment with overlap allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from . import ops
from .errors import InputError
from .validation import (
    as_array,
    as_float_array,
    as_points,
    check_count,
    check_mapping,
    check_positive,
    describe,
)

__all__ = [
    "height_above_ground",
    "window_min",
    "tile_index",
    "Tile",
    "plan_tiles",
    "tile_members",
    "grid_blocks",
]


def _origin_xy(origin: Optional[Sequence[float]]) -> np.ndarray:
    if origin is None:
        return np.zeros(2)
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.size < 2 or not np.isfinite(o[:2]).all():
        raise InputError(f"origin: expected 2 or 3 finite values, got {origin!r}")
    return o[:2]


def height_above_ground(
    xyz,
    *,
    cell: float = 1.0,
    window: float = 25.0,
    origin: Optional[Sequence[float]] = None,
    threads: int = 0,
) -> np.ndarray:
    """Height of every point above a local ground estimate, float32, >= 0.

    The ground under a point is the lowest z among the points of the ``cell``-metre ground
    cells within a square ``window`` (metres, rounded to an odd number of cells) centred on
    its cell. Cells are aligned on multiples of ``cell`` in the frame ``xyz + origin``
    (``origin``: the float64 offset of a local frame, e.g. the voxel grid origin), so the
    estimate only depends on the points within ``window / 2`` (plus a cell) of a point.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array
        Coordinates, in a local frame or the real-world one.
    cell : ground cell edge, metres
    window : filter window, metres
    origin : (2,) or (3,) float64 offset of the frame of ``xyz``; default 0
    threads : kernel threads, 0 = all cores
    """
    pts = as_points(xyz, "xyz")
    cell = check_positive(cell, "cell")
    window = check_positive(window, "window")
    if len(pts) == 0:
        return np.zeros(0, dtype=np.float32)
    o = _origin_xy(origin)
    lo3, hi3 = ops.point_bounds(pts, threads=threads)  # exact, over the threads
    lo = lo3[:2] + o
    hi = hi3[:2] + o
    # bounds on multiples of `cell` (one cell of margin at the far side: the raster's
    # rectangle is closed, so no point lands on its outer edge)
    blo = np.floor(lo / cell) * cell - o
    bhi = (np.floor(hi / cell) + 1.0) * cell - o
    r = ops.rasterize_bev(pts, cell, bounds=(blo[0], blo[1], bhi[0], bhi[1]), threads=threads)
    ch = list(r.channels)
    min_z = r.image[..., ch.index("min_z")].astype(np.float64)
    count = r.image[..., ch.index("count")]
    min_z = np.where(count > 0, min_z, np.inf)
    w = max(1, int(round(window / cell))) | 1
    ground = window_min(min_z, w)
    # max(z - ground under the point, 0) in float64, then float32, in one parallel pass
    return ops.height_over_ground(pts, r.pixel_index, ground, threads=threads)


def window_min(image: np.ndarray, size: int) -> np.ndarray:
    """The minimum over the ``size`` x ``size`` window (odd ``size``) centred on every pixel
    of a 2-D float image, windows clipped at the border: scipy's ``minimum_filter(image,
    size, mode="nearest")`` exactly (the repeated edge pixels are inside every clipped
    window anyway), as two 1-D passes over sliding views (no scipy import in ``segment``)."""
    out = as_float_array(image, "image", ndims=(2,))
    size = check_count(size, "size")
    if size % 2 == 0:
        raise InputError(f"size: expected an odd window size, got {size}")
    r = size // 2
    for axis in (0, 1):
        pad = [(0, 0), (0, 0)]
        pad[axis] = (r, r)
        padded = np.pad(out, pad, constant_values=np.inf)
        out = np.lib.stride_tricks.sliding_window_view(padded, size, axis=axis).min(axis=-1)
    return out


def _as_xy(xy) -> np.ndarray:
    """``xy`` as a float64 (N, >= 2) array (x, y first); InputError otherwise."""
    a = as_float_array(xy, "xy", ndims=(2,))
    if a.shape[1] < 2:
        raise InputError(f"xy: expected shape (N, 2) or (N, 3), got {a.shape}")
    return a


def tile_index(xy, tile_size: float, origin: Optional[Sequence[float]] = None) -> np.ndarray:
    """(N, 2) int64 grid index ``floor((xy + origin) / tile_size)`` of every point (x, y)."""
    a = _as_xy(xy)
    size = check_positive(tile_size, "tile_size")
    return np.floor((a[:, :2] + _origin_xy(origin)) / size).astype(np.int64)


@dataclass(frozen=True)
class Tile:
    """One tile: grid index, core bounds [xmin, xmax) x [ymin, ymax) and halo width (metres).

    Bounds are in the frame of the points the tile was planned on (``xy + origin`` when an
    origin was given).
    """

    ix: int
    iy: int
    xmin: float
    ymin: float
    xmax: float
    ymax: float
    halo: float
    n_core: int = 0

    @property
    def size(self) -> float:
        return self.xmax - self.xmin

    def contains(self, xy: np.ndarray, with_halo: bool = False) -> np.ndarray:
        """Mask of the points of ``xy`` (same frame as the bounds) in the core (or core + halo)."""
        h = self.halo if with_halo else 0.0
        return (
            (xy[:, 0] >= self.xmin - h)
            & (xy[:, 0] < self.xmax + h)
            & (xy[:, 1] >= self.ymin - h)
            & (xy[:, 1] < self.ymax + h)
        )


def plan_tiles(
    xy, tile_size: float, halo: float = 0.0, *, origin: Optional[Sequence[float]] = None
) -> Tuple[list, np.ndarray, dict]:
    """Non-empty tiles of edge ``tile_size`` covering the points, in row-major (iy, ix) order.

    Returns ``(tiles, order, spans)``: the :class:`Tile` list (bounds in the frame
    ``xy + origin``), the point ids sorted by tile (stable) and ``spans[(iy, ix)] = (start,
    stop)`` into ``order`` -- what :func:`tile_members` needs to collect a tile's core and halo.
    """
    size = check_positive(tile_size, "tile_size")
    if halo != 0:
        check_positive(halo, "halo")
    idx = tile_index(xy, size, origin)
    n = len(idx)
    if n == 0:
        return [], np.zeros(0, dtype=np.int64), {}
    lo = idx.min(axis=0)
    span = idx.max(axis=0) - lo + 1
    key = (idx[:, 1] - lo[1]) * span[0] + (idx[:, 0] - lo[0])
    order = np.argsort(key, kind="stable").astype(np.int64)
    sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    stops = np.r_[starts[1:], n]
    tiles = []
    spans = {}
    for s, e in zip(starts.tolist(), stops.tolist()):
        iy, ix = divmod(int(sk[s]), int(span[0]))
        iy += int(lo[1])
        ix += int(lo[0])
        spans[(iy, ix)] = (s, e)
        tiles.append(
            Tile(ix, iy, ix * size, iy * size, (ix + 1) * size, (iy + 1) * size, float(halo), e - s)
        )
    return tiles, order, spans


def tile_members(tile: Tile, order: np.ndarray, spans: dict, xy) -> Tuple[np.ndarray, np.ndarray]:
    """(core point ids, halo point ids) of ``tile``; ``xy`` in the tiles' frame, halo ids sorted."""
    if not isinstance(tile, Tile):
        raise InputError(f"tile: expected an overseg.spatial.Tile, got {describe(tile)}")
    spans = check_mapping(spans, "spans", what="a dict of (iy, ix) -> (start, end)")
    order, xy = as_array(order, "order"), as_array(xy, "xy")
    if (tile.iy, tile.ix) not in spans:
        raise InputError(f"spans: no entry for tile ({tile.iy}, {tile.ix})")
    s, e = spans[(tile.iy, tile.ix)]
    core = order[s:e]
    if tile.halo <= 0:
        return core, np.zeros(0, dtype=np.int64)
    reach = int(math.ceil(tile.halo / tile.size))
    parts = []
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            if dx == 0 and dy == 0:
                continue
            sp = spans.get((tile.iy + dy, tile.ix + dx))
            if sp is None:
                continue
            cand = order[sp[0] : sp[1]]
            parts.append(cand[tile.contains(xy[cand], with_halo=True)])
    halo = np.sort(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)
    return core, halo


def grid_blocks(xy, size: float, overlap: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """Square blocks ``[c s, c s + size)`` (step ``s = size - overlap``) covering the points.

    A point belongs to every block that covers it. Returns ``(keys, point_ids)``: for each
    (block, point) membership the block's grid index (N_m, 2) int64 (column, row) and the
    point id, sorted by (row, column, point id).
    """
    size = check_positive(size, "size")
    ov = float(overlap)
    if not (0.0 <= ov < size):
        raise InputError(f"overlap: expected 0 <= overlap < block size ({size}), got {overlap!r}")
    a = _as_xy(xy)
    stride = size - ov
    c = np.floor(a[:, :2] / stride).astype(np.int64)
    reach = int(math.ceil(size / stride))
    ids = np.arange(len(a), dtype=np.int64)
    cols, rows, pids = [], [], []
    for dx in range(reach):
        bx = c[:, 0] - dx
        okx = a[:, 0] < bx * stride + size
        if not okx.any():
            continue
        for dy in range(reach):
            by = c[:, 1] - dy
            ok = okx & (a[:, 1] < by * stride + size)
            if ok.any():
                cols.append(bx[ok])
                rows.append(by[ok])
                pids.append(ids[ok])
    if not pids:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    col = np.concatenate(cols)
    row = np.concatenate(rows)
    pid = np.concatenate(pids)
    o = np.lexsort((pid, col, row))
    return np.stack([col[o], row[o]], axis=1), pid[o]
