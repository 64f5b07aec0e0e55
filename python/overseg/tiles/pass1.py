"""Pass 1: every tile is segmented on its core plus a ``halo`` band of the neighbouring
tiles' points (context for the descriptors); the ids of its core points are kept. Its
superpoints stop at the tile borders."""

from __future__ import annotations

import numpy as np

from . import stages
from .planning import core_mask, tile_load_rect, tile_name
from .records import Execution, TileSettings
from .results import Results, save
from .sources import task_arg

__all__ = ["tile_task", "run_tiles"]


def _empty() -> dict:
    return {
        "ref": np.zeros(0, np.int64),
        "label": np.zeros(0, np.int32),
        "n": 0,
        "size": np.zeros(0, np.int64),
        "xy_sum": np.zeros((0, 2)),
        "xy_min": np.zeros((0, 2)),
        "xy_max": np.zeros((0, 2)),
    }


def tile_task(
    source, cell: tuple[int, int], settings: TileSettings, result_path: str | None
) -> dict:
    """Segment one tile (core + halo); the core points' refs, compact ids and per-id sizes,
    centroid sums and bounding boxes (in tile-local metres)."""
    ts = settings.tile_size
    batch = source.load(tile_load_rect(cell, ts, settings.halo))
    _, core = core_mask(batch.xyz[:, :2], cell, ts)
    if not core.any():
        return save(result_path, _empty())
    target = settings.target(len(batch.xyz))
    labels = stages.cluster(batch.xyz, batch.feats, target, settings.segment)[core]
    _, compact = np.unique(labels, return_inverse=True)
    compact = compact.reshape(-1)
    n = int(compact.max()) + 1
    xy = batch.xyz[core, :2] - np.array([cell[1] * ts, cell[0] * ts])
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    for i in (0, 1):
        np.minimum.at(lo[:, i], compact, xy[:, i])
        np.maximum.at(hi[:, i], compact, xy[:, i])
    sums = [np.bincount(compact, weights=xy[:, i], minlength=n) for i in (0, 1)]
    return save(
        result_path,
        {
            "xy_min": lo,
            "xy_max": hi,
            "ref": batch.ref[core],
            "label": compact.astype(np.int32),
            "n": n,
            "size": np.bincount(compact, minlength=n),
            "xy_sum": np.stack(sums, axis=1),
        },
    )


def run_tiles(
    source,
    cells: list[tuple[int, int]],
    settings: TileSettings,
    results: Results,
    execution: Execution,
) -> list[tuple[int, int]]:
    """Pass 1 over the unfinished ``cells``; the cells that hold points."""
    todo = [c for c in cells if not results.done(tile_name(c))]
    tasks = []
    for c in todo:
        # by path except in memory (then sent as data)
        src = source.subset(tile_load_rect(c, settings.tile_size, settings.halo))
        tasks.append((task_arg(src), c, settings, results.path(tile_name(c))))
    execution.run(
        tile_task, tasks, "tiles", "tile", lambda i, v: results.put(tile_name(todo[i]), v)
    )
    # a COPC plan may hold empty tiles
    return [c for c in cells if int(results.get(tile_name(c))["n"]) > 0]
