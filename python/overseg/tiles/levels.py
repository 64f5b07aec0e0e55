"""Pass 3: the global levels and the superpoint graph.

Why a third pass and not a by-product of passes 1/2: the region graph is over the *final*
finest superpoints, which exist only after the seam windows have replaced the first-pass
ones near the borders, and its cross-border edges need the final ids of the halo voxels
too. A pass over the tiles after the global ids are known reads each tile + halo once more
by path (as pass 1 does, so it streams, retries and resumes the same way) and hands the
driver only per-superpoint sums and region pairs. It costs one more voxelization, k-NN
and descriptor computation per tile, no clustering.

Ownership: a voxel belongs to the tile whose core holds its first point (by point index:
every tile that loads the voxel loads all of its points and picks the same one). Sums come
from the voxels a tile owns; an edge of the voxel k-NN graph is counted by the tile that
owns both ends, or, across a border, by the one of the two owning tiles that comes first in
row-major order (both see the edge: one end is in the other's halo), so every edge of the
global voxel graph is counted exactly once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import graph as sp_graph
from .. import hierarchy
from . import stages
from .planning import core_mask, levels_name, tile_index, tile_load_rect
from .records import Execution, LevelSettings
from .results import Results, save
from .sources import task_arg

__all__ = ["IdsInMemory", "IdsFile", "Levels", "levels_task", "run_levels", "level_maps"]


@dataclass
class IdsInMemory:
    """Final finest ids of the points a task may load (in-memory runs), by ref."""

    ref: np.ndarray  # sorted
    ids: np.ndarray

    def __call__(self, ref: np.ndarray) -> np.ndarray:
        return self.ids[np.searchsorted(self.ref, ref)]


@dataclass
class IdsFile:
    """Final finest ids of every point (streamed runs): the memory-mapped ids file, by path."""

    path: str

    def __call__(self, ref: np.ndarray) -> np.ndarray:
        return np.asarray(np.load(self.path, mmap_mode="r")[ref], np.int64)


def _before(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-major (iy, ix) order of tile indices (columns x, y): a comes before b."""
    return (a[:, 1] < b[:, 1]) | ((a[:, 1] == b[:, 1]) & (a[:, 0] < b[:, 0]))


def _area_share(centroids: np.ndarray, cell: tuple[int, int], ts: float, cfg) -> float:
    """This tile's share of segment()'s area estimate: the occupied area cells whose lower
    corner lies in its core (their voxels are all loaded: the halo exceeds a cell)."""
    ac = cfg.area_cell

    def mine(cells: np.ndarray) -> np.ndarray:
        corner = tile_index(cells[:, :2] * ac + ac * 1e-6, ts)
        return (corner[:, 0] == cell[1]) & (corner[:, 1] == cell[0])

    return stages.area_share(centroids, mine, cfg)


def levels_task(
    source, cell: tuple[int, int], settings: LevelSettings, lookup, result_path: str | None
) -> dict:
    """One tile's share of the global region graph of the finest superpoints (and, when
    asked, of the superpoint graph statistics)."""
    tiles = settings.tiles
    ts = tiles.tile_size
    batch = source.load(tile_load_rect(cell, ts, tiles.halo))
    idx, core = core_mask(batch.xyz[:, :2], cell, ts)
    if not core.any():
        return save(result_path, {"n": 0})
    gid = lookup(batch.ref)
    cfg = tiles.segment.config
    vd = stages.voxel_graph(batch.xyz, batch.feats, tiles.segment)
    n, m = len(gid), vd.n_voxels
    first = np.empty(m, np.int64)
    first[vd.inverse[::-1]] = np.arange(n)[::-1]
    vsp = gid[first]
    own = core[first]
    vtile = idx[first]
    u, v = vd.edges[:, 0], vd.edges[:, 1]
    counted = (
        (own[u] & own[v])
        | (own[u] & ~own[v] & _before(vtile[u], vtile[v]))
        | (own[v] & ~own[u] & _before(vtile[v], vtile[u]))
    )
    edges = vd.edges[counted]
    origin = np.asarray(settings.origin, np.float64)

    o = np.flatnonzero(own)
    ids, inv = np.unique(vsp[o], return_inverse=True)
    inv = inv.reshape(-1)
    k = len(ids)
    w = vd.counts[o].astype(np.float64)

    def sums(x: np.ndarray) -> np.ndarray:
        cols = [np.bincount(inv, weights=w * x[:, c], minlength=k) for c in range(x.shape[1])]
        return np.stack(cols, axis=1).reshape(k, -1)

    cols = np.arange(vd.descriptors.shape[1])
    lay = vd.layout
    out = {
        "n": k,
        "ids": ids.astype(np.int64),
        "weight": np.bincount(inv, weights=w, minlength=k),
        "desc_sum": sums(vd.descriptors[o].astype(np.float64)),
        "xyz_sum": sums(vd.centroids[o] - origin),
        "xyz_cols": cols[lay.xyz_columns] if lay.xyz_columns is not None else cols[:0],
        "xyz_weight": lay.xyz_weight,
        "feat_cols": cols[lay.feature_columns] if lay.feature_columns is not None else cols[:0],
        "feat_weight": lay.feature_weight,
    }
    if vd.features is not None:
        out["feat_sum"] = sums(vd.features[o])
        if len(o):
            med, spread = stages.robust_center_spread(vd.features[o])
        else:
            med = spread = np.zeros(vd.features.shape[1])
        out.update(feat_median=med, feat_spread=spread, feat_count=len(o))
    pa, pb = vsp[edges[:, 0]], vsp[edges[:, 1]]
    cross = pa != pb
    pa, pb = pa[cross], pb[cross]
    smax = int(vsp.max()) + 1
    key, cnt = np.unique(np.minimum(pa, pb) * smax + np.maximum(pa, pb), return_counts=True)
    out["pairs"] = np.stack([key // smax, key % smax], axis=1).reshape(-1, 2)
    out["boundary"] = cnt.astype(np.float64)
    out["area"] = _area_share(vd.centroids, cell, ts, cfg)
    if settings.graph:
        g = sp_graph.partial_stats(
            batch.xyz[core] - origin,
            gid[core],
            vd.centroids - origin,
            vsp,
            edges,
            attributes=None if batch.feats is None else batch.feats[core],
            labels=None if batch.labels is None else batch.labels[core],
        )
        out.update({f"g_{name}": val for name, val in g.items()})
    return save(result_path, out)


@dataclass
class Levels:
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


def _nest(
    parts: list[dict], counts: list[int], n_sp: int, settings: LevelSettings, threads: int
) -> list:
    """The global agglomeration of the finest superpoints from the tiles' sums."""
    cfg = settings.tiles.segment.config
    ids = np.concatenate([p["ids"] for p in parts])
    w = np.concatenate([p["weight"] for p in parts])
    sums = np.concatenate([p["desc_sum"] for p in parts])
    # the xyz and feature columns are affine in the voxel centroids and feature means, so
    # their sums are rebuilt in one frame for all tiles: one spatial scale (segment()'s,
    # for the whole scan at the finest count) and one standardisation of the features
    head = parts[0]
    xyz_cols = np.asarray(head["xyz_cols"], np.int64)
    if len(xyz_cols):
        scale = stages.spatial_scale(sum(float(p["area"]) for p in parts), counts[0], cfg)
        xyz_sum = np.concatenate([p["xyz_sum"] for p in parts])
        sums[:, xyz_cols] = xyz_sum * (float(head["xyz_weight"]) / scale)
    fcols = np.asarray(head["feat_cols"], np.int64)
    if len(fcols):
        fs = np.concatenate([p["feat_sum"] for p in parts])
        fw = np.array([float(p["feat_count"]) for p in parts])
        med = _weighted_median(np.stack([p["feat_median"] for p in parts]), fw)
        spread = _weighted_median(np.stack([p["feat_spread"] for p in parts]), fw)
        std = (fs - w[:, None] * med) / spread / math.sqrt(fs.shape[1])
        sums[:, fcols] = float(head["feat_weight"]) * std
    xyz_cols = slice(int(xyz_cols[0]), int(xyz_cols[-1]) + 1) if len(xyz_cols) else None
    pairs = np.concatenate([p["pairs"] for p in parts]).reshape(-1, 2)
    bnd = np.concatenate([p["boundary"] for p in parts])
    rg = hierarchy.region_graph_from_sums(ids, w, sums, pairs, bnd, n_regions=n_sp)
    return hierarchy.nest(
        rg,
        counts[1:],
        size_exponent=cfg.size_exponent,
        boundary_weight=cfg.boundary_weight,
        feature_scales=hierarchy.level_scales(rg.features.shape[1], xyz_cols, counts),
        threads=threads,
    )


def run_levels(
    source,
    cells,
    settings: LevelSettings,
    results: Results,
    lookup_for: Callable,
    n_sp: int,
    counts: list[int] | None,
    execution: Execution,
    *,
    threads: int,
    attribute_names=None,
) -> Levels:
    """Pass 3 over ``cells`` and the global agglomeration of the finest superpoints."""
    graph = settings.graph
    todo = [c for c in cells if not results.done(levels_name(c, graph))]
    tasks = []
    for c in todo:
        src = source.subset(tile_load_rect(c, settings.tiles.tile_size, settings.tiles.halo))
        tasks.append(
            (task_arg(src), c, settings, lookup_for(src), results.path(levels_name(c, graph)))
        )
    execution.run(
        levels_task,
        tasks,
        "levels",
        "tile",
        lambda i, v: results.put(levels_name(todo[i], graph), v),
    )
    parts = [r for r in (results.get(levels_name(c, graph)) for c in cells) if int(r["n"]) > 0]
    parents: list = []
    if counts is not None and len(counts) > 1 and n_sp > 0:
        parents = _nest(parts, counts, n_sp, settings, threads)
    graphs = None
    if graph and n_sp > 0:
        gparts = [{k[2:]: v for k, v in p.items() if k.startswith("g_")} for p in parts]
        graphs = sp_graph.graphs_from_partials(
            gparts, n_sp, origin=settings.origin, parents=parents, attribute_names=attribute_names
        )
    return Levels(parents, graphs)


def level_maps(parents: list, n_sp: int) -> list[np.ndarray]:
    """Per level, the id of every finest superpoint (level 0: the identity)."""
    return hierarchy.compose(np.arange(n_sp, dtype=np.int64), parents)
