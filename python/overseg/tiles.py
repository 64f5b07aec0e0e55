"""Tile-wise segmentation of scans larger than memory: :func:`segment_tiles` (arrays) and
:func:`segment_files` (LAS/LAZ/COPC files, folders of adjacent tiles).

The plane is cut into square tiles of ``tile_size`` metres aligned on multiples of
``tile_size`` (so the tilings of neighbouring files line up). Every point belongs to exactly
one tile's *core* (its ``floor(x / tile_size), floor(y / tile_size)`` cell).

Pass 1 segments every tile on its core plus a ``halo`` band of the neighbouring tiles'
points (context for the descriptors) and keeps the ids of the core points. Its superpoints
stop at the tile borders.

Pass 2 removes the seams: every first-pass superpoint that touches a tile border is given to
the *window* (a tile-sized square centred on a tile corner) holding its centroid. A window
re-clusters the points within ``band + halo`` of the two border lines crossing it, with the
same target density, and its superpoints replace the first-pass superpoints it was given
(whole superpoints only, so nothing is cut anew). The replaced region is a union of whole
first-pass superpoints, so the new superpoints end on first-pass superpoint boundaries, and
they cross the tile borders where the scan asks for it.

Ids are made globally unique by offsetting each tile's (then each window's) compact ids in
row-major order of the grid, then compacted, so the result is deterministic and independent
of the executor, the worker count and the completion order.

Files are streamed: one pass per input writes its points (coordinates, point index,
features) into per-tile scratch files under ``OUTDIR/.overseg-state``; workers read their
tile and halo from those files by path (COPC inputs: by a spatial query of the file itself,
no scratch copy); each task writes its result file there (atomically), so a re-run skips
the finished tiles; the outputs are written chunk by chunk in the input's point order with
every attribute, to a temporary name renamed at the end. The driver never holds a whole
cloud: memory is bounded by the tile (plus a 4-byte id per point in a memory-mapped file).
Executors: :mod:`overseg.executors`.
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import shutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._pipeline import DEFAULT_MODEL, choose_voxel_size, resolve_model
from .errors import InputError
from .executors import Scatter, run_tasks
from .spatial import Tile, tile_index
from .spatial import plan_tiles as _plan_grid
from .validation import as_array, as_float_matrix, check_positive, check_threads, describe

__all__ = [
    "Tile",
    "plan_tiles",
    "segment_tiles",
    "segment_files",
    "FilesReport",
    "DEFAULT_TILE_SIZE",
    "DEFAULT_HALO",
    "STATE_DIR",
]

DEFAULT_TILE_SIZE = 100.0
DEFAULT_HALO = 5.0
#: scratch and resume state of segment_files, inside the output folder
STATE_DIR = ".overseg-state"
STATE_VERSION = 1


def _snap(value: float, step: float) -> float:
    snapped = max(1, round(value / step)) * step
    return float(snapped)


def _tile_index(xy: np.ndarray, tile_size: float) -> np.ndarray:
    return tile_index(xy, tile_size)


def _grid(tile_size: float, halo: float, voxel_size: float | None) -> tuple[float, float]:
    tile_size = check_positive(tile_size, "tile_size")
    if halo != 0:
        halo = check_positive(halo, "halo")
    if voxel_size is not None:
        voxel_size = check_positive(voxel_size, "voxel_size")
        tile_size = _snap(tile_size, voxel_size)
        halo = 0.0 if halo == 0 else _snap(halo, voxel_size)
    return float(tile_size), float(halo)


def plan_tiles(
    xyz: Any, tile_size: float = DEFAULT_TILE_SIZE, halo: float = DEFAULT_HALO, *, voxel_size: float | None = None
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
        voxel_size = choose_voxel_size(pts)
    tile_size, halo = _grid(tile_size, halo, voxel_size)
    if len(pts) == 0:
        return []
    return _plan_grid(pts[:, :2], tile_size, halo)[0]


# ------------------------------------------------------------------ point sources
#
# A source hands a task the points of a rectangle as a "batch": xyz (n, 3) float64, ref (n,)
# int64 (the point's global index: position in the input array, or file offset + index in the
# file) and features (n, C) float64 or None. Batches come in increasing ref order.


@dataclass
class _Batch:
    xyz: np.ndarray
    ref: np.ndarray
    feats: np.ndarray | None
    labels: np.ndarray | None = None  # semantic labels for the superpoint graph, when asked

    def select(self, mask: np.ndarray) -> _Batch:
        return _Batch(self.xyz[mask], self.ref[mask], None if self.feats is None else self.feats[mask],
                      None if self.labels is None else self.labels[mask])  # fmt: skip

    @staticmethod
    def concat(parts: list[_Batch], n_feats: int) -> _Batch:
        if not parts:
            return _Batch(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, n_feats)) if n_feats else None)
        has_labels = all(p.labels is not None for p in parts)
        b = _Batch(
            np.concatenate([p.xyz for p in parts]),
            np.concatenate([p.ref for p in parts]),
            None if n_feats == 0 else np.concatenate([p.feats for p in parts]),
            np.concatenate([p.labels for p in parts]) if has_labels else None,
        )
        order = np.argsort(b.ref, kind="stable")
        return b.select(order) if len(order) and (np.diff(b.ref) < 0).any() else b


def _in_rect(xy: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    return (xy[:, 0] >= rect[0]) & (xy[:, 0] < rect[2]) & (xy[:, 1] >= rect[1]) & (xy[:, 1] < rect[3])


def _cells_of(rect: tuple[float, float, float, float], tile_size: float) -> list[tuple[int, int]]:
    """(iy, ix) of the tiles a rectangle overlaps."""
    x0, y0 = math.floor(rect[0] / tile_size), math.floor(rect[1] / tile_size)
    # inclusive upper cells: floor(x / size) of a point just below the edge may round up to it
    x1, y1 = math.floor(rect[2] / tile_size), math.floor(rect[3] / tile_size)
    return [(iy, ix) for iy in range(y0, y1 + 1) for ix in range(x0, x1 + 1)]


class _MemorySource:
    """Points held in memory, sorted by tile; :meth:`subset` cuts what one task needs."""

    def __init__(self, xyz: np.ndarray, feats: np.ndarray | None, tile_size: float, ref: np.ndarray | None = None,
                 labels: np.ndarray | None = None):  # fmt: skip
        self.xyz, self.feats, self.tile_size, self.labels = xyz, feats, tile_size, labels
        self.ref = np.arange(len(xyz), dtype=np.int64) if ref is None else ref
        idx = _tile_index(xyz[:, :2], tile_size)
        key = (idx[:, 1] << 32) + (idx[:, 0] & 0xFFFFFFFF) if len(xyz) else np.zeros(0, np.int64)
        self._order = np.argsort(key, kind="stable")
        sk = key[self._order]
        cuts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1], True]) if len(sk) else np.zeros(1, np.int64)
        self._spans = {}
        for a, b in zip(cuts[:-1], cuts[1:]):
            p = self._order[a]
            self._spans[(int(idx[p, 1]), int(idx[p, 0]))] = (int(a), int(b))

    def counts(self) -> dict[tuple[int, int], int]:
        return {k: b - a for k, (a, b) in self._spans.items()}

    def load(self, rect) -> _Batch:
        ids = [self._order[a:b] for c in _cells_of(rect, self.tile_size) if (s := self._spans.get(c)) for a, b in [s]]
        ids = np.sort(np.concatenate(ids)) if ids else np.zeros(0, np.int64)
        sel = ids[_in_rect(self.xyz[ids], rect)]
        return _Batch(self.xyz[sel], self.ref[sel], None if self.feats is None else self.feats[sel],
                      None if self.labels is None else self.labels[sel])  # fmt: skip

    def subset(self, rect) -> _MemorySource:
        b = self.load(rect)
        return _MemorySource(b.xyz, b.feats, self.tile_size, b.ref, b.labels)

    @property
    def n_feats(self) -> int:
        return 0 if self.feats is None else self.feats.shape[1]


def _record_dtype(n_feats: int, labels: bool = False) -> np.dtype:
    fields = [("xyz", "<f8", (3,)), ("ref", "<i8")]
    if n_feats:
        fields.append(("feats", "<f8", (n_feats,)))
    if labels:
        fields.append(("label", "<i8"))
    return np.dtype(fields)


@dataclass
class _SpillSource:
    """Per-(file, tile) scratch files of records written by the planning pass; read by path."""

    folder: str
    tile_size: float
    n_feats: int
    files: dict = field(default_factory=dict)  # (iy, ix) -> [input numbers with points there]
    labels: bool = False  # records carry a semantic label (for the superpoint graph)

    def path(self, file_no: int, cell: tuple[int, int]) -> str:
        return os.path.join(self.folder, f"f{file_no}_y{cell[0]}_x{cell[1]}.bin")

    def load(self, rect) -> _Batch:
        dt = _record_dtype(self.n_feats, self.labels)
        parts = []
        for cell in _cells_of(rect, self.tile_size):
            for f in self.files.get(cell, ()):
                rec = np.fromfile(self.path(f, cell), dtype=dt)
                b = _Batch(rec["xyz"], rec["ref"], rec["feats"] if self.n_feats else None,
                           rec["label"] if self.labels else None)  # fmt: skip
                parts.append(b.select(_in_rect(b.xyz, rect)))
        return _Batch.concat(parts, self.n_feats)

    def subset(self, rect) -> _SpillSource:
        return self


@dataclass
class _CopcSource:
    """A COPC file read by spatial queries of its octree; refs are indices in file order."""

    path: str
    base: int
    feature_names: tuple = ()
    labels: bool = False  # carry the mapped classification (for the superpoint graph)

    @property
    def n_feats(self) -> int:
        return len(self.feature_names)

    def load(self, rect) -> _Batch:
        import laspy
        from laspy import copc

        with laspy.CopcReader.open(self.path) as reader:
            starts = _copc_node_starts(reader)
            bounds = copc.Bounds(mins=np.array([rect[0], rect[1]]), maxs=np.array([rect[2], rect[3]]))
            bounds = bounds.ensure_3d(reader.header.mins, reader.header.maxs)
            nodes = copc.load_octree_for_query(reader.source, reader.copc_info, reader.root_page, query_bounds=bounds)
            nodes = sorted((n for n in nodes if n.point_count > 0), key=lambda n: n.offset)
            if not nodes:
                empty = _Batch.concat([], self.n_feats)
                empty.labels = np.zeros(0, np.int64) if self.labels else None
                return empty
            # the points come back node after node in offset order (the file's point order)
            pts = reader._fetch_and_decompress_points_of_nodes(nodes)
            ref = np.concatenate([np.arange(starts[n.offset], starts[n.offset] + n.point_count) for n in nodes]) + self.base
            labels = _chunk_labels(pts, reader.header) if self.labels else None
        xyz = np.stack([np.asarray(pts.x, np.float64), np.asarray(pts.y, np.float64), np.asarray(pts.z, np.float64)], axis=1)
        feats = _feature_columns(pts, self.feature_names)
        b = _Batch(xyz, ref.astype(np.int64), feats, labels)
        return b.select(_in_rect(xyz, rect))

    def subset(self, rect) -> _CopcSource:
        return self


def _copc_node_starts(reader) -> dict[int, int]:
    """Offset of every octree node's chunk -> index of its first point in file order."""
    from laspy import copc

    nodes = copc.load_octree_for_query(reader.source, reader.copc_info, reader.root_page)
    nodes = sorted((n for n in nodes if n.point_count > 0), key=lambda n: n.offset)
    counts = np.array([n.point_count for n in nodes], np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(nodes) else np.zeros(0, np.int64)
    return {n.offset: int(s) for n, s in zip(nodes, first)}


def _feature_columns(points, names: Sequence[str]) -> np.ndarray | None:
    if not names:
        return None
    cols = [np.asarray(points[n], np.float64).reshape(len(points), -1) for n in names]
    return np.concatenate(cols, axis=1)


# ------------------------------------------------------------------ the two passes


def _tile_rect(t: tuple[int, int], ts: float, grow: float = 0.0) -> tuple[float, float, float, float]:
    iy, ix = t
    return (ix * ts - grow, iy * ts - grow, (ix + 1) * ts + grow, (iy + 1) * ts + grow)


def _tile_load_rect(cell: tuple[int, int], params: dict) -> tuple[float, float, float, float]:
    """What a tile task reads: core + halo + a rounding margin for its core test."""
    return _tile_rect(cell, params["tile_size"], params["halo"] + 1e-6)


def _window_rect(c: tuple[int, int], ts: float, grow: float = 0.0) -> tuple[float, float, float, float]:
    """The tile-sized square centred on the corner (ix * ts, iy * ts)."""
    iy, ix = c
    return (ix * ts - ts / 2 - grow, iy * ts - ts / 2 - grow, ix * ts + ts / 2 + grow, iy * ts + ts / 2 + grow)


def _target(n_loaded: int, params: dict) -> int | None:
    density = params.get("density")
    if density is None:
        return None  # regularization, or the default count of the loaded points
    return max(1, int(round(density * n_loaded)))


def _cluster(batch: _Batch, params: dict) -> np.ndarray:
    from ._pipeline import segment

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the fallback warning is issued once by the driver
        return segment(batch.xyz, _target(len(batch.xyz), params), features=batch.feats, **params["segment"])


def _save(path: str | None, result: dict) -> dict:
    """Write a task result atomically when the task has a result path; return what the driver keeps."""
    if path is None:
        return result
    tmp = f"{path}.{os.getpid()}.partial.npz"
    np.savez(tmp, **result)
    os.replace(tmp, path)
    return {"n": int(result["n"])}


def _pass1_task(source, cell: tuple[int, int], params: dict, result_path: str | None) -> dict:
    """Segment one tile (core + halo); the core points' refs, compact ids and per-id sizes."""
    ts = params["tile_size"]
    batch = source.load(_tile_load_rect(cell, params))
    idx = _tile_index(batch.xyz[:, :2], ts)  # the planner's own test, not the rectangle's
    core = (idx[:, 0] == cell[1]) & (idx[:, 1] == cell[0])
    if not core.any():
        return _save(result_path, {"ref": np.zeros(0, np.int64), "label": np.zeros(0, np.int32), "n": 0,
                                   "size": np.zeros(0, np.int64), "xy_sum": np.zeros((0, 2)),
                                   "xy_min": np.zeros((0, 2)), "xy_max": np.zeros((0, 2))})
    labels = _cluster(batch, params)[core]
    _, compact = np.unique(labels, return_inverse=True)
    compact = compact.reshape(-1)
    n = int(compact.max()) + 1
    xy = batch.xyz[core, :2] - np.array([cell[1] * ts, cell[0] * ts])
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    for i in (0, 1):
        np.minimum.at(lo[:, i], compact, xy[:, i])
        np.maximum.at(hi[:, i], compact, xy[:, i])
    # per-superpoint stats in tile-local metres (weights, centroid sums, bounding boxes)
    return _save(result_path, {
        "xy_min": lo,
        "xy_max": hi,
        "ref": batch.ref[core],
        "label": compact.astype(np.int32),
        "n": n,
        "size": np.bincount(compact, minlength=n),
        "xy_sum": np.stack([np.bincount(compact, weights=xy[:, i], minlength=n) for i in (0, 1)], axis=1),
    })


def _pass2_task(source, corner: tuple[int, int], params: dict, first: dict, result_path: str | None) -> dict:
    """Re-cluster the border bands of one window and return the replacement of the first-pass
    superpoints it owns: their points' refs and new compact ids."""
    ts, halo, band = params["tile_size"], params["halo"], params["band"]
    reach = band + halo
    iy, ix = corner
    x0, y0 = ix * ts, iy * ts
    batch = source.load(_window_rect(corner, ts, reach))
    xy = batch.xyz[:, :2]
    near = (np.abs(xy[:, 0] - x0) < reach) | (np.abs(xy[:, 1] - y0) < reach)
    batch = batch.select(near)
    empty = {"ref": np.zeros(0, np.int64), "label": np.zeros(0, np.int32), "n": 0}
    if len(batch.ref) == 0:
        return _save(result_path, empty)
    g = _first_labels(batch.ref, first["tiles"])  # global first-pass ids
    # only superpoints loaded whole are replaced (the rest keep their first-pass ids)
    ids, loaded = np.unique(g[np.isin(g, first["owned"])], return_counts=True)
    whole = ids[loaded == first["owned_size"][np.searchsorted(first["owned"], ids)]]
    keep = np.isin(g, whole)
    if not keep.any():
        return _save(result_path, empty)
    labels = _cluster(batch, params)[keep]
    _, compact = np.unique(labels, return_inverse=True)
    compact = compact.reshape(-1)
    return _save(result_path, {"ref": batch.ref[keep], "label": compact.astype(np.int32), "n": int(compact.max()) + 1})


def _first_labels(ref: np.ndarray, tiles: list) -> np.ndarray:
    """Global first-pass ids of points by ref, from the results of the nearby tiles (each a
    result dict or the path of its file, with the tile's first global id)."""
    refs, labels = [], []
    for r, offset in tiles:
        if isinstance(r, str):
            with np.load(r) as z:
                r = {"ref": z["ref"], "label": z["label"]}
        refs.append(r["ref"])
        labels.append(r["label"].astype(np.int64) + offset)
    all_ref = np.concatenate(refs)
    order = np.argsort(all_ref, kind="stable")
    all_ref, all_label = all_ref[order], np.concatenate(labels)[order]
    pos = np.minimum(np.searchsorted(all_ref, ref), max(len(all_ref) - 1, 0))
    if len(ref) and not (all_ref[pos] == ref).all():  # pragma: no cover - guarded by construction
        raise RuntimeError("overseg.tiles: a window loaded a point no tile segmented")
    return all_label[pos]


# ------------------------------------------------------------------ pass 3: global levels and graph
#
# Why a third pass and not a by-product of passes 1/2: the region graph is over the *final*
# finest superpoints, which exist only after the seam windows have replaced the first-pass
# ones near the borders, and its cross-border edges need the final ids of the halo voxels
# too. A pass over the tiles after the global ids are known reads each tile + halo once more
# by path (as pass 1 does, so it streams, retries and resumes the same way) and hands the
# driver only per-superpoint sums and region pairs. It costs one more voxelization, k-NN
# and descriptor computation per tile, no clustering.
#
# Ownership: a voxel belongs to the tile whose core holds its first point (by point index:
# every tile that loads the voxel loads all of its points and picks the same one). Sums come
# from the voxels a tile owns; an edge of the voxel k-NN graph is counted by the tile that
# owns both ends, or, across a border, by the one of the two owning tiles that comes first in
# row-major order (both see the edge: one end is in the other's halo), so every edge of the
# global voxel graph is counted exactly once.


@dataclass
class _IdsInMemory:
    """Final finest ids of the points a task may load (in-memory runs), by ref."""

    ref: np.ndarray  # sorted
    ids: np.ndarray

    def __call__(self, ref: np.ndarray) -> np.ndarray:
        return self.ids[np.searchsorted(self.ref, ref)]


@dataclass
class _IdsFile:
    """Final finest ids of every point (streamed runs): the memory-mapped ids file, by path."""

    path: str

    def __call__(self, ref: np.ndarray) -> np.ndarray:
        return np.asarray(np.load(self.path, mmap_mode="r")[ref], np.int64)


def _before(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-major (iy, ix) order of tile indices (columns x, y): a comes before b."""
    return (a[:, 1] < b[:, 1]) | ((a[:, 1] == b[:, 1]) & (a[:, 0] < b[:, 0]))


def _levels_task(source, cell: tuple[int, int], params: dict, lookup, result_path: str | None) -> dict:
    """One tile's share of the global region graph of the finest superpoints (and, when
    asked, of the superpoint graph statistics)."""
    from ._pipeline import voxel_descriptors
    from .config import DEFAULT_CONFIG
    from .graph import partial_stats

    ts = params["tile_size"]
    batch = source.load(_tile_load_rect(cell, params))
    idx = _tile_index(batch.xyz[:, :2], ts)
    core = (idx[:, 0] == cell[1]) & (idx[:, 1] == cell[0])
    if not core.any():
        return _save(result_path, {"n": 0})
    gid = lookup(batch.ref)
    kw = params["segment"]
    cfg = kw.get("config") or DEFAULT_CONFIG
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the fallback warning is issued once by the driver
        vd = voxel_descriptors(batch.xyz, batch.feats, voxel_size=kw["voxel_size"], model=kw.get("model", DEFAULT_MODEL),
                               k=kw.get("k"), config=cfg, threads=kw["threads"])  # fmt: skip
    n, m = len(gid), len(vd.counts)
    first = np.empty(m, np.int64)
    first[vd.inverse[::-1]] = np.arange(n)[::-1]
    vsp = gid[first]
    own = core[first]
    vtile = idx[first]
    u, v = vd.edges[:, 0], vd.edges[:, 1]
    counted = (own[u] & own[v]) | (own[u] & ~own[v] & _before(vtile[u], vtile[v])) | (
        own[v] & ~own[u] & _before(vtile[v], vtile[u]))  # fmt: skip
    edges = vd.edges[counted]
    origin = np.asarray(params["origin"], np.float64)

    o = np.flatnonzero(own)
    ids, inv = np.unique(vsp[o], return_inverse=True)
    inv = inv.reshape(-1)
    k = len(ids)
    w = vd.counts[o].astype(np.float64)

    def sums(x: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(inv, weights=w * x[:, c], minlength=k) for c in range(x.shape[1])], axis=1).reshape(k, -1)

    cols = np.arange(vd.descriptors.shape[1])
    out = {"n": k, "ids": ids.astype(np.int64), "weight": np.bincount(inv, weights=w, minlength=k),
           "desc_sum": sums(vd.descriptors[o].astype(np.float64)), "xyz_sum": sums(vd.means[o] - origin),
           "xyz_cols": cols[vd.xyz_columns] if vd.xyz_columns is not None else cols[:0], "xyz_weight": vd.xyz_weight,
           "feat_cols": cols[vd.feature_columns] if vd.feature_columns is not None else cols[:0],
           "feat_weight": vd.feature_weight}  # fmt: skip
    if vd.features is not None:
        out["feat_sum"] = sums(vd.features[o])
        from ._pipeline import _robust_center_spread

        med, spread = _robust_center_spread(vd.features[o]) if len(o) else (np.zeros(vd.features.shape[1]),) * 2
        out.update(feat_median=med, feat_spread=spread, feat_count=len(o))
    pa, pb = vsp[edges[:, 0]], vsp[edges[:, 1]]
    cross = pa != pb
    pa, pb = pa[cross], pb[cross]
    smax = int(vsp.max()) + 1
    key, cnt = np.unique(np.minimum(pa, pb) * smax + np.maximum(pa, pb), return_counts=True)
    out["pairs"] = np.stack([key // smax, key % smax], axis=1).reshape(-1, 2)
    out["boundary"] = cnt.astype(np.float64)
    # the area of segment()'s default spatial scale: occupied area cells, each counted by the
    # tile that holds its lower corner (its voxels are all loaded: the halo exceeds a cell)
    ac = cfg.area_cell
    cells = np.floor(vd.means / ac).astype(np.int64)
    corner_tile = _tile_index(cells[:, :2] * ac + ac * 1e-6, ts)
    mine = (corner_tile[:, 0] == cell[1]) & (corner_tile[:, 1] == cell[0])
    cm = cells[mine]
    if len(cm):  # occupied cells counted by a 1-D key (a row-wise unique is ~25x slower)
        cm = cm - cm.min(0)
        dims = cm.max(0) + 1
        n_cells = len(np.unique((cm[:, 0] * dims[1] + cm[:, 1]) * dims[2] + cm[:, 2]))
    else:
        n_cells = 0
    out["area"] = float(n_cells) * ac * ac
    if params.get("graph"):
        g = partial_stats(batch.xyz[core] - origin, gid[core], vd.means - origin, vsp, edges,
                          attributes=None if batch.feats is None else batch.feats[core],
                          labels=None if batch.labels is None else batch.labels[core])  # fmt: skip
        out.update({f"g_{name}": val for name, val in g.items()})
    return _save(result_path, out)


def _lname(c, graph: bool):
    return f"{'graph' if graph else 'levels'}_y{c[0]}_x{c[1]}"


@dataclass
class _Levels:
    """What pass 3 gives the driver: the parents of every coarser level and the graphs."""

    parents: list
    graphs: list | None


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    out = np.empty(values.shape[1])
    for c in range(values.shape[1]):
        order = np.argsort(values[:, c], kind="stable")
        cum = np.cumsum(weights[order])
        out[c] = values[order[np.searchsorted(cum, 0.5 * cum[-1])], c]
    return out


def _run_levels(source, cells, params: dict, results: _Results, lookup_for, n_sp: int, counts: list[int] | None,
                *, scheduler, workers, progress, threads: int, attribute_names=None) -> _Levels:  # fmt: skip
    """Pass 3 over ``cells`` and the global agglomeration of the finest superpoints."""
    from ._pipeline import spatial_scale
    from .config import DEFAULT_CONFIG
    from .graph import graphs_from_partials
    from .hierarchy import level_scales, nest, region_graph_from_sums

    graph = bool(params.get("graph"))
    todo = [c for c in cells if not results.done(_lname(c, graph))]
    tasks = []
    for c in todo:
        rect = _tile_load_rect(c, params)
        src = source.subset(rect)
        mem = isinstance(src, _MemorySource)
        tasks.append((Scatter(src) if mem else src, c, params, lookup_for(src), results.path(_lname(c, graph))))
    run_tasks(_levels_task, tasks, scheduler=scheduler, workers=workers, progress=progress, desc="levels", unit="tile",
              on_done=lambda i, v: results.put(_lname(todo[i], graph), v))
    parts = [r for r in (results.get(_lname(c, graph)) for c in cells) if int(r["n"]) > 0]
    parents: list = []
    if counts is not None and len(counts) > 1 and n_sp > 0:
        kw = params["segment"]
        cfg = kw.get("config") or DEFAULT_CONFIG
        ids = np.concatenate([p["ids"] for p in parts])
        w = np.concatenate([p["weight"] for p in parts])
        sums = np.concatenate([p["desc_sum"] for p in parts])
        # the xyz and feature columns are affine in the voxel centroids and feature means, so
        # their sums are rebuilt in one frame for all tiles: one spatial scale (segment()'s,
        # for the whole scan at the finest count) and one standardisation of the features
        head = parts[0]
        xyz_cols = np.asarray(head["xyz_cols"], np.int64)
        if len(xyz_cols):
            scale = spatial_scale(sum(float(p["area"]) for p in parts), counts[0], cfg)
            sums[:, xyz_cols] = np.concatenate([p["xyz_sum"] for p in parts]) * (float(head["xyz_weight"]) / scale)
        fcols = np.asarray(head["feat_cols"], np.int64)
        if len(fcols):
            fs = np.concatenate([p["feat_sum"] for p in parts])
            fw = np.array([float(p["feat_count"]) for p in parts])
            med = _weighted_median(np.stack([p["feat_median"] for p in parts]), fw)
            spread = _weighted_median(np.stack([p["feat_spread"] for p in parts]), fw)
            sums[:, fcols] = float(head["feat_weight"]) * (fs - w[:, None] * med) / spread / math.sqrt(fs.shape[1])
        xyz_cols = slice(int(xyz_cols[0]), int(xyz_cols[-1]) + 1) if len(xyz_cols) else None
        pairs = np.concatenate([p["pairs"] for p in parts]).reshape(-1, 2)
        bnd = np.concatenate([p["boundary"] for p in parts])
        rg = region_graph_from_sums(ids, w, sums, pairs, bnd, n_regions=n_sp)
        parents = nest(rg, counts[1:], size_exponent=cfg.size_exponent, boundary_weight=cfg.boundary_weight,
                       feature_scales=level_scales(rg.features.shape[1], xyz_cols, counts), threads=threads)  # fmt: skip
    graphs = None
    if graph and n_sp > 0:
        gparts = [{k[2:]: v for k, v in p.items() if k.startswith("g_")} for p in parts]
        graphs = graphs_from_partials(gparts, n_sp, origin=params["origin"], parents=parents,
                                      attribute_names=attribute_names)  # fmt: skip
    return _Levels(parents, graphs)


def _level_maps(parents: list, n_sp: int) -> list[np.ndarray]:
    """Per level, the id of every finest superpoint (level 0: the identity)."""
    from .hierarchy import compose

    return compose(np.arange(n_sp, dtype=np.int64), parents)


# ------------------------------------------------------------------ the driver


class _Results:
    """Task results in memory or as files of the state folder."""

    def __init__(self, folder: str | None):
        self.folder = folder
        self.memory: dict = {}
        if folder is not None:
            os.makedirs(folder, exist_ok=True)

    def path(self, name: str) -> str | None:
        return None if self.folder is None else os.path.join(self.folder, f"{name}.npz")

    def done(self, name: str) -> bool:
        p = self.path(name)
        return name in self.memory if p is None else os.path.exists(p)

    def put(self, name: str, value: dict) -> None:
        if self.folder is None:
            self.memory[name] = value

    def get(self, name: str) -> dict:
        if self.folder is None:
            return self.memory[name]
        with np.load(self.path(name)) as z:
            return {k: z[k] for k in z.files}


def _tname(c):
    return f"tile_y{c[0]}_x{c[1]}"


def _wname(c):
    return f"window_y{c[0]}_x{c[1]}"


def _run_passes(source, cells: list[tuple[int, int]], params: dict, results: _Results, *, scheduler, workers, progress,
                stitch: bool) -> tuple[list, list, dict]:
    """Pass 1 over ``cells`` and pass 2 over their corners. Returns (cells, corners, offsets)
    where offsets maps each cell/corner name to its first global id."""
    ts = params["tile_size"]
    todo = [c for c in cells if not results.done(_tname(c))]
    tasks = []
    for c in todo:
        src = source.subset(_tile_load_rect(c, params))  # by path except in memory (then sent as data)
        tasks.append((Scatter(src) if isinstance(src, _MemorySource) else src, c, params, results.path(_tname(c))))
    run_tasks(_pass1_task, tasks, scheduler=scheduler, workers=workers, progress=progress, desc="tiles", unit="tile",
              on_done=lambda i, v: results.put(_tname(todo[i]), v))
    cells = [c for c in cells if int(results.get(_tname(c))["n"]) > 0]  # a COPC plan may hold empty tiles
    offsets, sizes, total = {}, [], 0
    owner_ids, owner_window = [], []
    cellset = set(cells)
    corners = sorted({(iy + dy, ix + dx) for iy, ix in cells for dy in (0, 1) for dx in (0, 1)}) if stitch else []
    window_index = {c: i for i, c in enumerate(corners)}
    touch = params["touch"]
    for c in cells:
        r = results.get(_tname(c))
        offsets[_tname(c)] = total
        n = int(r["n"])
        if n and stitch:
            xy = r["xy_sum"] / np.maximum(r["size"], 1)[:, None]
            touching = _touching(r, c, ts, touch, cellset)
            if touching.any():
                cen = xy[touching] + np.array([c[1] * ts, c[0] * ts])
                wx = np.floor(cen[:, 0] / ts + 0.5).astype(np.int64)
                wy = np.floor(cen[:, 1] / ts + 0.5).astype(np.int64)
                owner_ids.append(np.flatnonzero(touching) + total)
                owner_window.append(np.array([window_index.get((int(a), int(b)), -1) for a, b in zip(wy, wx)], np.int64))
        sizes.append(r["size"])
        total += n
    if not stitch or not owner_ids:
        return cells, [], offsets | {"_total": total}
    all_sizes = np.concatenate(sizes)
    owner_ids, owner_window = np.concatenate(owner_ids), np.concatenate(owner_window)
    used = sorted(set(owner_window.tolist()) - {-1})
    corners = [corners[i] for i in used]
    todo = [c for c in corners if not results.done(_wname(c))]
    tasks = []
    for c in todo:
        rect = _window_rect(c, ts, params["band"] + params["halo"])
        near = [t for t in _cells_of(rect, ts) if t in cellset]
        owned = owner_ids[owner_window == window_index[c]]
        # file mode: the task reads the first-pass results of the nearby tiles by path
        tiles = [(results.path(_tname(t)) or results.get(_tname(t)), offsets[_tname(t)]) for t in near]
        first = {"owned": owned, "owned_size": all_sizes[owned], "tiles": tiles}
        arg = first if results.folder is not None else Scatter(first)
        src = source.subset(rect)
        tasks.append((Scatter(src) if isinstance(src, _MemorySource) else src, c, params, arg, results.path(_wname(c))))
    run_tasks(_pass2_task, tasks, scheduler=scheduler, workers=workers, progress=progress, desc="seams", unit="window",
              on_done=lambda i, v: results.put(_wname(todo[i]), v))
    for c in corners:
        offsets[_wname(c)] = total
        total += int(results.get(_wname(c))["n"])
    return cells, corners, offsets | {"_total": total}


def _touching(r: dict, cell, ts: float, touch: float, cellset: set) -> np.ndarray:
    """Per first-pass id of a tile: does it come within ``touch`` of a border the tile shares
    with a non-empty tile?"""
    n = int(r["n"])
    lo, hi = r["xy_min"], r["xy_max"]
    iy, ix = cell
    hit = np.zeros(n, bool)
    if (iy, ix - 1) in cellset:
        hit |= lo[:, 0] < touch
    if (iy, ix + 1) in cellset:
        hit |= hi[:, 0] > ts - touch
    if (iy - 1, ix) in cellset:
        hit |= lo[:, 1] < touch
    if (iy + 1, ix) in cellset:
        hit |= hi[:, 1] > ts - touch
    return hit


def _assemble(out: np.ndarray, results: _Results, cells, corners, offsets) -> np.ndarray:
    """Write every result's global ids into ``out`` (indexed by ref); the ids in use."""
    used = np.zeros(offsets["_total"], bool)
    for names in ([_tname(c) for c in cells], [_wname(c) for c in corners]):
        for name in names:
            r = results.get(name)
            g = r["label"].astype(np.int64) + offsets[name]
            out[r["ref"]] = g
    for s in range(0, len(out), 1 << 22):
        ids = np.asarray(out[s : s + (1 << 22)])
        used[ids[ids >= 0]] = True  # -1: the points of an input that failed
    return used


def _params(tile_size, halo, band, voxel_size, n_superpoints, n_total, segment_kwargs, threads) -> dict:
    kwargs = dict(segment_kwargs, voxel_size=voxel_size, threads=threads)
    density = None
    if n_superpoints is not None and kwargs.get("regularization") is None and n_total:
        density = n_superpoints / n_total
    band = 2.0 * halo if band is None else check_positive(band, "band")
    return {"tile_size": tile_size, "halo": halo, "band": float(band), "touch": float(voxel_size), "density": density,
            "segment": kwargs}


def _check_fallback(kwargs: dict) -> None:
    """Resolve model='default' once here so a missing model warns once, not once per tile."""
    model = kwargs.get("model", DEFAULT_MODEL)
    if isinstance(model, str) and model == "default" and resolve_model(model, caller="overseg.segment_tiles", stacklevel=4) is None:
        kwargs["model"] = None


def _check_count(n_superpoints: Any) -> int | None:
    if n_superpoints is not None and (isinstance(n_superpoints, bool) or int(n_superpoints) != n_superpoints or n_superpoints < 1):
        raise InputError(f"n_superpoints: expected a positive integer or None, got {n_superpoints!r}")
    return None if n_superpoints is None else int(n_superpoints)


def _check_levels(n_superpoints: Any, segment_kwargs: dict) -> tuple[int | None, list[int] | None]:
    """(finest count, every level's count or None) of a tiled run."""
    from .hierarchy import check_counts

    reg = segment_kwargs.get("regularization")
    if isinstance(reg, (list, tuple, np.ndarray)):
        raise InputError("regularization: tiled runs take one value; nested levels come from a list of n_superpoints")
    if isinstance(n_superpoints, (list, tuple, np.ndarray)):
        counts = check_counts(n_superpoints, "n_superpoints")
        if reg is not None:
            raise InputError("n_superpoints/regularization: a list of counts and a regularization exclude each other")
        return counts[0], counts
    return _check_count(n_superpoints), None


def _origin(cells: list[tuple[int, int]], ts: float) -> list[float]:
    """The frame of every tile's coordinate sums: the corner of the first tile."""
    iy, ix = min(cells) if cells else (0, 0)
    return [ix * ts, iy * ts, 0.0]


def segment_tiles(
    points: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    scheduler: Any = None,
    workers: int | None = None,
    features: Any = None,
    voxel_size: float | None = None,
    threads: int = 1,
    progress: bool = False,
    stitch: bool = True,
    band: float | None = None,
    return_graphs: bool = False,
    graph_labels: Any = None,
    feature_names: Sequence[str] | None = None,
    **segment_kwargs: Any,
) -> Any:
    """Segment a large scan tile by tile into one global partition without seams.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array/tensor (extra columns are features)
    n_superpoints : int or sequence of ints, optional
        Total target: every tile and border window gets the same count per point. Default:
        the default resolution of :func:`overseg.segment`, counted per tile. A strictly
        decreasing list (finest first) gives nested levels with global ids: the finest is
        the tiled partition, the coarser ones come from one agglomeration of the global
        region graph of the finest superpoints (pass 3, :mod:`overseg.hierarchy`), so a
        coarse superpoint may span tiles.
    tile_size, halo : float
        Tile edge and halo width in metres (snapped to multiples of ``voxel_size``).
    scheduler : see :mod:`overseg.executors` ("serial", "processes", "dask", an address, a Client)
    workers : int, optional
        Pool size (processes / LocalCluster workers); default: CPU count.
    features : (N,) or (N, C) array, optional
    voxel_size : float, optional
        One voxel edge for every tile; None: :func:`overseg.choose_voxel_size` on the scan.
    threads : int
        Kernel threads inside each task (default 1: parallelism comes from the pool).
    progress : bool
        tqdm bars over tiles and windows.
    stitch : bool
        Re-cluster the border bands so that superpoints cross tile borders (pass 2); False:
        superpoints stop at the borders.
    band : float, optional
        Half-width of the re-clustered border bands in metres (default ``2 * halo``).
    return_graphs : bool
        Also return the superpoint graph of every level (:mod:`overseg.graph`), built from
        per-tile statistics over global ids (edges across tile borders included).
    graph_labels : (N,) integer array, optional
        Semantic labels for the graphs' majority label (negative = unlabelled).
    feature_names : names of the feature columns in the graphs (default attr0, attr1, ...)
    **segment_kwargs
        Passed to :func:`overseg.segment` (model, k, resolution, regularization).

    Returns
    -------
    (N,) int64 global ids 0..S-1 (every point gets exactly one id); with a list of counts a
    list of those, finest first; with ``return_graphs`` a pair (ids, list of SuperpointGraph).
    """
    arr = as_array(points, "points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3) or (N, 3 + C), got {describe(arr)}")
    arr = as_float_matrix(arr, "points")
    xyz = np.ascontiguousarray(arr[:, :3], dtype=np.float64)
    n = len(xyz)
    feats = arr[:, 3:].astype(np.float64) if arr.shape[1] > 3 else None
    if features is not None:
        f = as_array(features, "features")
        f = as_float_matrix(f[:, None] if f.ndim == 1 else f, "features")
        if len(f) != n:
            raise InputError(f"features: expected one row per point ({n}), got {describe(f)}")
        f = f.astype(np.float64)
        feats = f if feats is None else np.concatenate([feats, f], axis=1)
    threads = check_threads(threads)
    n_superpoints, counts = _check_levels(n_superpoints, segment_kwargs)
    glab = None
    if graph_labels is not None:
        glab = as_array(graph_labels, "graph_labels")
        if glab.shape != (n,) or not (np.issubdtype(glab.dtype, np.integer) or glab.size == 0):
            raise InputError(f"graph_labels: expected ({n},) integer labels, got {describe(glab)}")
        glab = glab.astype(np.int64)
    from .executors import check_scheduler

    check_scheduler(scheduler)
    if voxel_size is None:
        voxel_size = choose_voxel_size(xyz, model=segment_kwargs.get("model", DEFAULT_MODEL)) if n else 0.1
    ts, halo = _grid(tile_size, halo, voxel_size)
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        out = [empty] * len(counts) if counts else empty
        return (out, []) if return_graphs else out
    params = _params(ts, halo, band, voxel_size, n_superpoints, n, segment_kwargs, threads)
    _check_fallback(params["segment"])
    source = _MemorySource(xyz, feats, ts, labels=glab)
    results = _Results(None)
    cells, corners, offsets = _run_passes(source, sorted(source.counts()), params, results, scheduler=scheduler,
                                          workers=workers, progress=progress, stitch=stitch)
    labels = np.full(n, -1, dtype=np.int64)
    used = _assemble(labels, results, cells, corners, offsets)
    if (labels < 0).any():  # pragma: no cover - guarded by construction
        raise RuntimeError("segment_tiles: some points were not assigned to a tile")
    final = (np.cumsum(used) - 1)[labels]
    if counts is None and not return_graphs:
        return final
    n_sp = int(final.max()) + 1
    params.update(graph=return_graphs, origin=_origin(cells, ts))
    lv = _run_levels(source, cells, params, results, lambda src: _IdsInMemory(src.ref, final[src.ref]), n_sp, counts,
                     scheduler=scheduler, workers=workers, progress=progress, threads=threads,
                     attribute_names=feature_names)  # fmt: skip
    out = [mp[final] for mp in _level_maps(lv.parents, n_sp)] if counts else final
    return (out, lv.graphs) if return_graphs else out


# ------------------------------------------------------------------ files and folders

_LAS_SUFFIXES = (".las", ".laz")


def _expand_inputs(inputs: Any) -> list[Path]:
    """A file, a folder (its .las/.laz files), a glob pattern or a list of those -> sorted paths."""
    items = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    out: list[Path] = []
    for item in items:
        if not isinstance(item, (str, os.PathLike)):
            raise InputError(f"inputs: expected file paths, a folder or a glob pattern, got {type(item).__name__}")
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in _LAS_SUFFIXES)
            if not found:
                raise InputError(f"{p}: folder holds no .las or .laz file")
            out.extend(found)
        elif any(ch in str(item) for ch in "*?["):
            found = sorted(Path(q) for q in glob.glob(str(item)) if Path(q).suffix.lower() in _LAS_SUFFIXES)
            if not found:
                raise InputError(f"{item}: no .las or .laz file matches")
            out.extend(found)
        else:
            out.append(p)  # missing files are reported per file later
    seen, unique = set(), []
    for p in out:
        key = os.path.abspath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    if not unique:
        raise InputError("inputs: no input file given")
    return unique


def _output_name(p: Path) -> str:
    name = p.name
    if name.lower().endswith(".copc.laz"):
        return name[: -len(".copc.laz")] + ".laz"  # the output is plain LAZ
    return name


@dataclass
class _Input:
    path: str
    base: int  # ref of its first point
    count: int
    copc: bool
    mins: tuple
    maxs: tuple


@dataclass
class FilesReport:
    """What :func:`segment_files` did: outputs written, per-file errors, sizes."""

    outputs: dict[str, str]  # input path -> output path
    errors: dict[str, str]  # input path -> message
    n_points: int
    n_superpoints: int
    n_tiles: int
    n_windows: int
    voxel_size: float
    skipped: bool = False  # everything was already done by an earlier run
    level_superpoints: list = field(default_factory=list)  # per nested level (finest first), when asked
    graph: str | None = None  # the superpoint graph file, when asked

    @property
    def ok(self) -> bool:
        return not self.errors


def _open_input(p: Path) -> tuple[Any, bool]:
    """The laspy header of an input and whether it is COPC; InputError naming the file if not."""
    import laspy

    from . import io

    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a LAS/LAZ file")
    if p.suffix.lower() not in _LAS_SUFFIXES:
        raise InputError(f"{p}: segment_files reads .las/.laz files, got {p.suffix or 'no extension'!r}")
    io.las.check_las_file(p)
    try:
        with laspy.open(str(p), laz_backend=io.las.laz_backend()) as r:
            header = r.header
    except Exception as exc:  # noqa: BLE001 - every backend error names the file
        raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
    copc = any(getattr(v, "user_id", "") == "copc" for v in header.vlrs)
    return header, copc


def _settings_hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True, default=str))
    os.replace(tmp, path)


def _chunk_xyz_feats(las_points, header, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray | None]:
    xyz = np.empty((len(las_points), 3), np.float64)
    for i, c in enumerate("XYZ"):
        xyz[:, i] = np.asarray(las_points[c], np.float64) * float(header.scales[i]) + float(header.offsets[i])
    return xyz, _feature_columns(las_points, names)


def _spill(inp: _Input, file_no: int, source: _SpillSource, ts: float, names, chunk_size: int, counts: dict) -> None:
    """Stream one input into its per-tile scratch files (its own: a failure removes only them)."""
    import laspy

    from . import io

    dt = _record_dtype(source.n_feats, source.labels)
    mine: dict = {}
    written: set = set()
    try:
        with laspy.open(inp.path, laz_backend=io.las.laz_backend()) as reader:
            start = 0
            for pts in reader.chunk_iterator(int(chunk_size)):
                xyz, feats = _chunk_xyz_feats(pts, reader.header, names)
                labels = _chunk_labels(pts, reader.header) if source.labels else None
                idx = _tile_index(xyz[:, :2], ts)
                key = (idx[:, 1] << 32) + (idx[:, 0] & 0xFFFFFFFF)
                order = np.argsort(key, kind="stable")
                sk = key[order]
                cuts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1], True])
                for a, b in zip(cuts[:-1], cuts[1:]):
                    sel = order[a:b]
                    cell = (int(idx[sel[0], 1]), int(idx[sel[0], 0]))
                    rec = np.empty(len(sel), dt)
                    rec["xyz"] = xyz[sel]
                    rec["ref"] = inp.base + start + sel
                    if source.n_feats:
                        rec["feats"] = feats[sel]
                    if source.labels:
                        rec["label"] = labels[sel]
                    path = source.path(file_no, cell)
                    with open(path, "ab") as f:
                        rec.tofile(f)
                    written.add(path)
                    mine[cell] = mine.get(cell, 0) + len(sel)
                start += len(pts)
        if start != inp.count:
            raise InputError(f"{inp.path}: truncated file: {start} of {inp.count} points could be read")
    except BaseException as exc:
        for path in written:
            try:
                os.unlink(path)
            except OSError:
                pass
        if isinstance(exc, InputError) or not isinstance(exc, Exception):
            raise
        raise InputError(f"{inp.path}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
    for cell, c in mine.items():
        counts[cell] = counts.get(cell, 0) + c
        source.files.setdefault(cell, []).append(file_no)


def _chunk_labels(las_points, header) -> np.ndarray:
    """Semantic labels of a chunk for the superpoint graph: the LAS classification mapped
    with the ``asprs-default`` map (what ``overseg segment --graph`` uses untiled)."""
    from . import labelmaps

    if "classification" not in header.point_format.dimension_names:
        return np.full(len(las_points), -1, np.int64)
    raw = np.asarray(las_points["classification"])
    return np.asarray(labelmaps.get("asprs-default").apply(raw), np.int64)


def _first_points(inp: _Input, chunk_size: int) -> np.ndarray:
    """Full-density points of one input to choose the voxel size from (COPC: the densest node)."""
    import laspy

    from . import io

    if inp.copc:
        from laspy import copc

        with laspy.CopcReader.open(inp.path) as reader:
            nodes = copc.load_octree_for_query(reader.source, reader.copc_info, reader.root_page)
            deepest = max(n.key.level for n in nodes)
            node = max((n for n in nodes if n.key.level == deepest), key=lambda n: n.point_count)
            pts = reader.query(copc.Bounds(mins=node.bounds.mins[:2], maxs=node.bounds.maxs[:2]))
            return np.stack([np.asarray(pts.x), np.asarray(pts.y), np.asarray(pts.z)], axis=1).astype(np.float64)
    with laspy.open(inp.path, laz_backend=io.las.laz_backend()) as reader:
        for pts in reader.chunk_iterator(int(chunk_size)):
            return _chunk_xyz_feats(pts, reader.header, ())[0]
    return np.zeros((0, 3))


def _copc_cells(inp: _Input, ts: float, counts: dict, files: dict, file_no: int) -> None:
    """The tiles of a COPC file's header bounds (a task finds its own points by query; tiles
    that turn out empty cost one octree lookup and yield nothing)."""
    for cell in _cells_of((inp.mins[0], inp.mins[1], inp.maxs[0], inp.maxs[1]), ts):
        counts[cell] = counts.get(cell, 0) + 1
        files.setdefault(cell, []).append(file_no)


@dataclass
class _CopcFiles:
    """Several COPC inputs as one source: a rectangle queries every file it overlaps."""

    sources: list  # (_CopcSource, header mins, header maxs)
    n_feats: int

    def load(self, rect) -> _Batch:
        parts = [s.load(rect) for s, lo, hi in self.sources
                 if lo[0] < rect[2] and hi[0] >= rect[0] and lo[1] < rect[3] and hi[1] >= rect[1]]
        return _Batch.concat(parts, self.n_feats)

    def subset(self, rect) -> _CopcFiles:
        return self


def segment_files(
    inputs: Any,
    output: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    scheduler: Any = None,
    workers: int | None = None,
    features: Sequence[str] = (),
    voxel_size: float | None = None,
    threads: int = 1,
    progress: bool = False,
    stitch: bool = True,
    band: float | None = None,
    resume: bool = True,
    chunk_size: int = 1_000_000,
    keep_state: bool = False,
    graph: str | os.PathLike | None = None,
    **segment_kwargs: Any,
) -> FilesReport:
    """Segment LAS/LAZ/COPC files (a file, a folder, a glob or a list) as one scan, streamed.

    Adjacent files are one scan: halos and border windows take points from the neighbouring
    files, and ids are unique over all outputs. Every input gets one output (``output`` is a
    folder; with a single input it may be the output file) holding every input point and
    attribute in the input's order plus a ``superpoint`` field. A re-run with the same
    settings reuses the finished tiles from ``OUTDIR/.overseg-state``; a file that is
    missing or corrupt is reported in :attr:`FilesReport.errors` and the others still finish.

    ``features``: per-point dimensions of the files used as features (e.g. ("intensity",)).
    ``n_superpoints``: total target over all files; a strictly decreasing list gives nested
    levels with ids global over all files (written as ``superpoint_0``, ``superpoint_1``, ...;
    ``superpoint`` = the finest), from one agglomeration of the global region graph (pass 3).
    ``graph``: also write the superpoint graph of every level of the whole job to this
    ``.npz`` (:func:`overseg.graph.load_graphs`; majority labels from the LAS
    classification, mapped with ``asprs-default``, except for COPC inputs). Pass 3 results
    are kept in the state folder like those of passes 1 and 2, so a re-run skips them.
    Other parameters as :func:`segment_tiles`.
    The scratch copy (coordinates, point index and features, 32 bytes per point + 8 per
    feature) and the results are removed after a complete run unless ``keep_state``.
    """
    from . import io
    from .executors import check_scheduler

    check_scheduler(scheduler)
    threads = check_threads(threads)
    n_superpoints, level_counts = _check_levels(n_superpoints, segment_kwargs)
    graph_path = None
    if graph is not None:
        if not isinstance(graph, (str, os.PathLike)) or not os.fspath(graph).lower().endswith(".npz"):
            raise InputError(f"graph: expected a .npz path, got {graph!r}")
        graph_path = Path(os.path.abspath(graph))
        if not graph_path.parent.is_dir():
            raise InputError(f"graph: directory {graph_path.parent} does not exist")
    if isinstance(chunk_size, bool) or int(chunk_size) != chunk_size or chunk_size < 1:
        raise InputError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
    names = tuple(features or ())
    paths = _expand_inputs(inputs)
    out = Path(output) if isinstance(output, (str, os.PathLike)) else None
    if out is None:
        raise InputError(f"output: expected a folder or file path, got {type(output).__name__}")
    single_file = len(paths) == 1 and out.suffix.lower() in _LAS_SUFFIXES and not out.is_dir()
    out_dir = out.parent if single_file else out
    if not single_file:
        out_dir.mkdir(parents=True, exist_ok=True)
    elif not out_dir.exists():
        raise InputError(f"{out}: directory {out_dir} does not exist")
    # absolute paths: tasks on remote workers read them (the folder must be shared)
    paths = [Path(os.path.abspath(p)) for p in paths]
    out_dir = Path(os.path.abspath(out_dir))
    state = out_dir / STATE_DIR / (out.name if single_file else "scan")
    targets = {str(p): str(out_dir / out.name if single_file else out_dir / _output_name(p)) for p in paths}
    if len(set(targets.values())) != len(targets):
        raise InputError("inputs: two inputs have the same file name; their outputs would collide")

    errors: dict[str, str] = {}
    inputs_ok: list[_Input] = []
    headers = {}
    base = 0
    for p in paths:
        try:
            header, is_copc = _open_input(p)
            missing = [nm for nm in names if nm not in header.point_format.dimension_names]
            if missing:
                raise InputError(f"{p}: has no dimension {missing[0]!r} for the features")
        except InputError as exc:
            errors[str(p)] = str(exc)
            continue
        count = int(header.point_count)
        inputs_ok.append(_Input(str(p), base, count, is_copc, tuple(header.mins), tuple(header.maxs)))
        headers[str(p)] = header
        base += count
    n_total = base
    copc_mode = bool(inputs_ok) and all(i.copc for i in inputs_ok)
    settings = {
        "version": STATE_VERSION,
        "inputs": [(i.path, os.path.getsize(i.path), os.stat(i.path).st_mtime_ns) for i in inputs_ok],
        "tile_size": tile_size, "halo": halo, "band": band, "voxel_size": voxel_size, "n_superpoints": level_counts or n_superpoints,
        "graph": graph_path is not None, "features": names, "stitch": stitch, "segment": {k: str(v) for k, v in sorted(segment_kwargs.items())},
    }
    shash = _settings_hash(settings)
    manifest_path = state / "manifest.json"
    manifest = {}
    if resume and manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError):
            manifest = {}
    if manifest.get("settings_hash") != shash:
        shutil.rmtree(state, ignore_errors=True)
        manifest = {"settings_hash": shash, "settings": settings, "outputs": {}}
    state.mkdir(parents=True, exist_ok=True)
    done_outputs = manifest.get("outputs", {})
    if inputs_ok and all(done_outputs.get(i.path) == targets[i.path] and Path(targets[i.path]).exists() for i in inputs_ok) \
            and (graph_path is None or manifest.get("graph") == str(graph_path) and graph_path.exists()):
        plan = manifest["plan"]
        return FilesReport({i.path: targets[i.path] for i in inputs_ok}, errors, n_total, int(plan["n_superpoints"]),
                           int(plan["n_tiles"]), int(plan["n_windows"]), float(plan["voxel_size"]), skipped=True,
                           level_superpoints=list(plan.get("levels", [])),
                           graph=None if graph_path is None else str(graph_path))  # fmt: skip
    if not inputs_ok:
        return FilesReport({}, errors, 0, 0, 0, 0, float(voxel_size or 0.0))

    # plan: the voxel size, the grid, and per-tile scratch files (not for COPC)
    plan = manifest.get("plan")
    if plan is None:
        if voxel_size is None:
            sample = _first_points(inputs_ok[0], chunk_size)
            voxel = choose_voxel_size(sample, model=segment_kwargs.get("model", DEFAULT_MODEL)) if len(sample) else 0.1
        else:
            voxel = check_positive(voxel_size, "voxel_size")
        ts, hl = _grid(tile_size, halo, voxel)
        counts: dict = {}
        files: dict = {}
        shutil.rmtree(state / "points", ignore_errors=True)
        (state / "points").mkdir()
        spill = _SpillSource(str(state / "points"), ts, len(names), files, labels=graph_path is not None)
        good = []
        for no, inp in enumerate(inputs_ok):
            try:
                if copc_mode:
                    _copc_cells(inp, ts, counts, files, no)
                else:
                    _spill(inp, no, spill, ts, names, chunk_size, counts)
                good.append(no)
            except InputError as exc:
                errors[inp.path] = str(exc)
        plan = {"voxel_size": voxel, "tile_size": ts, "halo": hl, "good": good,
                "cells": [[k[0], k[1], c] for k, c in sorted(counts.items())],
                "files": [[k[0], k[1], v] for k, v in sorted(files.items())], "errors": errors}
        manifest["plan"] = plan  # the scratch files are complete: a re-run starts from here
        _write_json(manifest_path, manifest)
    else:
        errors.update(plan["errors"])
    voxel, ts, hl = float(plan["voxel_size"]), float(plan["tile_size"]), float(plan["halo"])
    files = {(a, b): v for a, b, v in plan["files"]}
    good = [inputs_ok[i] for i in plan["good"]]
    n_good = sum(i.count for i in good)
    if copc_mode:
        source = _CopcFiles([(_CopcSource(i.path, i.base, names, labels=graph_path is not None), i.mins, i.maxs)
                             for i in good], len(names))
    else:
        source = _SpillSource(str(state / "points"), ts, len(names), files, labels=graph_path is not None)
    cells = [(a, b) for a, b, c in plan["cells"] if c > 0]

    params = _params(ts, hl, band, voxel, n_superpoints, n_good, segment_kwargs, threads)
    _check_fallback(params["segment"])
    results = _Results(str(state / "results"))
    cells, corners, offsets = _run_passes(source, cells, params, results, scheduler=scheduler, workers=workers,
                                          progress=progress, stitch=stitch)
    total = offsets["_total"]
    dtype = np.int32 if total < 2**31 else np.int64
    ids = np.lib.format.open_memmap(str(state / "ids.npy"), mode="w+", dtype=dtype, shape=(max(n_total, 1),))
    ids[:] = -1
    used = _assemble(ids, results, cells, corners, offsets)
    remap = (np.cumsum(used) - 1).astype(dtype)
    n_sp = int(used.sum())
    plan.update(n_superpoints=n_sp, n_tiles=len(cells), n_windows=len(corners))
    maps = None
    lv = None
    if (level_counts is not None or graph_path is not None) and n_sp:
        # pass 3 reads the final finest ids by path: compact them in place first
        for a in range(0, len(ids), 1 << 22):
            blk = np.asarray(ids[a : a + (1 << 22)])
            ids[a : a + (1 << 22)] = np.where(blk >= 0, remap[np.maximum(blk, 0)], -1)
        ids.flush()
        remap = None
        params.update(graph=graph_path is not None, origin=_origin(cells, ts))
        ids_file = _IdsFile(str(state / "ids.npy"))
        lv = _run_levels(source, cells, params, results, lambda src: ids_file, n_sp, level_counts, scheduler=scheduler,
                         workers=workers, progress=progress, threads=threads, attribute_names=names)  # fmt: skip
        if level_counts is not None:
            maps = _level_maps(lv.parents, n_sp)
            plan["levels"] = [int(mp.max()) + 1 if len(mp) else 0 for mp in maps]
    manifest["plan"] = plan
    _write_json(manifest_path, manifest)

    outputs: dict[str, str] = {}
    for inp in good:
        target = targets[inp.path]
        try:
            _write_output(inp, target, ids, remap, chunk_size, io, maps)
        except InputError as exc:
            errors[inp.path] = str(exc)
            continue
        outputs[inp.path] = target
        manifest["outputs"][inp.path] = target
        _write_json(manifest_path, manifest)
    del ids
    if graph_path is not None and lv is not None and lv.graphs is not None:
        from .graph import save_graphs

        tmp = graph_path.with_name(f".{graph_path.stem}.{os.getpid()}.partial.npz")
        save_graphs(tmp, lv.graphs)
        os.replace(tmp, graph_path)
        manifest["graph"] = str(graph_path)
        _write_json(manifest_path, manifest)
    if not errors and not keep_state:
        for sub in ("points", "results", "ids.npy"):
            p = state / sub
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
    return FilesReport(outputs, errors, n_good, n_sp, len(cells), len(corners), voxel,
                       level_superpoints=list(plan.get("levels", [])),
                       graph=str(graph_path) if graph_path is not None and manifest.get("graph") else None)  # fmt: skip


def _write_output(inp: _Input, target: str, ids: np.ndarray, remap: np.ndarray | None, chunk_size: int, io,
                  maps: list | None = None) -> None:  # fmt: skip
    """Stream the input again and write it with its ids, chunk by chunk, in its point order
    (``remap``: compaction of the ids, None when already compact; ``maps``: per level, the
    id of every finest superpoint, written as ``superpoint_0``, ``superpoint_1``, ...)."""
    writer = None
    start = inp.base
    try:
        for chunk in io.iter_chunks(inp.path, chunk_size):
            sp = ids[start : start + len(chunk)]
            if (sp < 0).any():  # pragma: no cover - guarded by construction
                raise RuntimeError(f"overseg.tiles: {inp.path}: points without a superpoint")
            sp = np.asarray(sp, np.int64) if remap is None else remap[sp]
            for lvl, mp in enumerate(maps or ()):
                chunk.attributes[f"superpoint_{lvl}"] = mp[sp].astype(np.uint32)
            if writer is None:
                writer = io.LasWriter(target, chunk)
            writer.write(chunk, sp.astype(np.uint32))
            start += len(chunk)
        if writer is None:
            raise InputError(f"{inp.path}: no points")
        writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
