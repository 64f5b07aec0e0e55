"""Pass 2 removes the seams, and the global ids of passes 1 and 2.

Every first-pass superpoint that touches a tile border is given to the *window* (a
tile-sized square centred on a tile corner) holding its centroid. A window re-clusters the
points within ``band + halo`` of the two border lines crossing it, with the same target
density, and its superpoints replace the first-pass superpoints it was given (whole
superpoints only, so nothing is cut anew). The replaced region is a union of whole
first-pass superpoints, so the new superpoints end on first-pass superpoint boundaries, and
they cross the tile borders where the scan asks for it.

Ids are made globally unique by offsetting each tile's (then each window's) compact ids in
row-major order of the grid, then compacted, so the result is deterministic and independent
of the executor, the worker count and the completion order.
"""

from __future__ import annotations

import numpy as np

from ..executors import Scatter
from . import pass1, stages
from .planning import cells_of, tile_name, window_name, window_rect
from .records import Execution, SeamInputs, TileSettings
from .results import Results, save
from .sources import task_arg

__all__ = ["window_task", "first_labels", "touching", "run_passes", "assemble"]


def window_task(
    source,
    corner: tuple[int, int],
    settings: TileSettings,
    first: SeamInputs,
    result_path: str | None,
) -> dict:
    """Re-cluster the border bands of one window and return the replacement of the first-pass
    superpoints it owns: their points' refs and new compact ids."""
    ts, halo, band = settings.tile_size, settings.halo, settings.band
    reach = band + halo
    iy, ix = corner
    x0, y0 = ix * ts, iy * ts
    batch = source.load(window_rect(corner, ts, reach))
    xy = batch.xyz[:, :2]
    near = (np.abs(xy[:, 0] - x0) < reach) | (np.abs(xy[:, 1] - y0) < reach)
    batch = batch.select(near)
    empty = {"ref": np.zeros(0, np.int64), "label": np.zeros(0, np.int32), "n": 0}
    if len(batch.ref) == 0:
        return save(result_path, empty)
    g = first_labels(batch.ref, first.tiles)  # global first-pass ids
    # only superpoints loaded whole are replaced (the rest keep their first-pass ids)
    ids, loaded = np.unique(g[np.isin(g, first.owned)], return_counts=True)
    whole = ids[loaded == first.owned_size[np.searchsorted(first.owned, ids)]]
    keep = np.isin(g, whole)
    if not keep.any():
        return save(result_path, empty)
    target = settings.target(len(batch.xyz))
    labels = stages.cluster(batch.xyz, batch.feats, target, settings.segment)[keep]
    _, compact = np.unique(labels, return_inverse=True)
    compact = compact.reshape(-1)
    n = int(compact.max()) + 1
    return save(result_path, {"ref": batch.ref[keep], "label": compact.astype(np.int32), "n": n})


def first_labels(ref: np.ndarray, tiles) -> np.ndarray:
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


def touching(r: dict, cell, ts: float, touch: float, cellset: set) -> np.ndarray:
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


def run_passes(
    source,
    cells: list[tuple[int, int]],
    settings: TileSettings,
    results: Results,
    execution: Execution,
    stitch: bool,
) -> tuple[list, list, dict]:
    """Pass 1 over ``cells`` and pass 2 over their corners. Returns (cells, corners, offsets)
    where offsets maps each cell/corner name to its first global id (and "_total" to the
    number of ids)."""
    ts = settings.tile_size
    cells = pass1.run_tiles(source, cells, settings, results, execution)
    offsets, sizes, total = {}, [], 0
    owner_ids, owner_window = [], []
    cellset = set(cells)
    corners = []
    if stitch:
        corners = sorted({(iy + dy, ix + dx) for iy, ix in cells for dy in (0, 1) for dx in (0, 1)})
    window_index = {c: i for i, c in enumerate(corners)}
    for c in cells:
        r = results.get(tile_name(c))
        offsets[tile_name(c)] = total
        n = int(r["n"])
        if n and stitch:
            xy = r["xy_sum"] / np.maximum(r["size"], 1)[:, None]
            hit = touching(r, c, ts, settings.touch, cellset)
            if hit.any():
                cen = xy[hit] + np.array([c[1] * ts, c[0] * ts])
                wx = np.floor(cen[:, 0] / ts + 0.5).astype(np.int64)
                wy = np.floor(cen[:, 1] / ts + 0.5).astype(np.int64)
                owner_ids.append(np.flatnonzero(hit) + total)
                win = [window_index.get((int(a), int(b)), -1) for a, b in zip(wy, wx)]
                owner_window.append(np.array(win, np.int64))
        sizes.append(r["size"])
        total += n
    if not stitch or not owner_ids:
        return cells, [], offsets | {"_total": total}
    all_sizes = np.concatenate(sizes)
    owner_ids, owner_window = np.concatenate(owner_ids), np.concatenate(owner_window)
    used = sorted(set(owner_window.tolist()) - {-1})
    corners = [corners[i] for i in used]
    todo = [c for c in corners if not results.done(window_name(c))]
    tasks = []
    for c in todo:
        rect = window_rect(c, ts, settings.band + settings.halo)
        near = [t for t in cells_of(rect, ts) if t in cellset]
        owned = owner_ids[owner_window == window_index[c]]
        # file mode: the task reads the first-pass results of the nearby tiles by path
        tiles = tuple(
            (results.path(tile_name(t)) or results.get(tile_name(t)), offsets[tile_name(t)])
            for t in near
        )
        first = SeamInputs(owned, all_sizes[owned], tiles)
        arg = first if results.folder is not None else Scatter(first)
        tasks.append(
            (task_arg(source.subset(rect)), c, settings, arg, results.path(window_name(c)))
        )
    execution.run(
        window_task, tasks, "seams", "window", lambda i, v: results.put(window_name(todo[i]), v)
    )
    for c in corners:
        offsets[window_name(c)] = total
        total += int(results.get(window_name(c))["n"])
    return cells, corners, offsets | {"_total": total}


def assemble(out: np.ndarray, results: Results, cells, corners, offsets) -> np.ndarray:
    """Write every result's global ids into ``out`` (indexed by ref); the ids in use."""
    used = np.zeros(offsets["_total"], bool)
    for names in ([tile_name(c) for c in cells], [window_name(c) for c in corners]):
        for name in names:
            r = results.get(name)
            g = r["label"].astype(np.int64) + offsets[name]
            out[r["ref"]] = g
    for s in range(0, len(out), 1 << 22):
        ids = np.asarray(out[s : s + (1 << 22)])
        used[ids[ids >= 0]] = True  # -1: the points of an input that failed
    return used
