"""Typed task records: what the driver hands every task of passes 1-3 (small frozen
dataclasses, pickled to the pool / Dask workers with the task)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..executors import run_tasks
from . import stages

__all__ = [
    "SegmentArgs",
    "TileSettings",
    "LevelSettings",
    "SeamInputs",
    "Execution",
    "segment_args",
]

#: the keyword arguments of segment_tiles / segment_files passed on to the pipeline
SEGMENT_KEYS = ("model", "k", "resolution", "regularization", "config")


@dataclass(frozen=True)
class SegmentArgs:
    """The pipeline settings every tile and window is segmented with (checked, segment()'s
    defaults filled in: :func:`segment_args`)."""

    voxel_size: float
    threads: int
    model: Any  # None (geometric), "default", a checkpoint path or a module
    k: int
    resolution: float
    regularization: float | None
    config: Any  # a SegmentConfig

    def without_fallback(self, caller: str = "overseg.segment_tiles") -> SegmentArgs:
        """Resolve model='default' once in the driver, so that a missing model warns once
        (not once per tile) and the tasks run the geometric fallback."""
        if stages.default_model_missing(self.model, caller=caller, stacklevel=5):
            return dataclasses.replace(self, model=None)
        return self


def segment_args(segment_kwargs: dict, voxel_size: float, threads: int, caller: str) -> SegmentArgs:
    """The :class:`SegmentArgs` of a driver's ``**segment_kwargs`` (model, k, resolution,
    regularization, config); TypeError naming an argument the tiled drivers do not take."""
    unknown = sorted(set(segment_kwargs) - set(SEGMENT_KEYS))
    if unknown:
        raise TypeError(f"{caller}() got an unexpected keyword argument {unknown[0]!r}")
    kw = {"model": stages.DEFAULT_MODEL, **segment_kwargs}
    checked = stages.check_segment_args(
        kw["model"], kw.get("k"), kw.get("resolution"), kw.get("regularization"), kw.get("config")
    )
    return SegmentArgs(voxel_size=voxel_size, threads=threads, **checked)


@dataclass(frozen=True)
class TileSettings:
    """What passes 1 and 2 need: the grid, the seam bands and the target density."""

    tile_size: float
    halo: float
    band: float  # half-width of the re-clustered border bands (pass 2)
    touch: float  # a superpoint within this of a shared border goes to a seam window
    density: float | None  # superpoints per point; None: regularization or segment's default
    segment: SegmentArgs

    def target(self, n_loaded: int) -> int | None:
        """The superpoint count of a task that loaded ``n_loaded`` points."""
        if self.density is None:
            return None  # regularization, or the default count of the loaded points
        return max(1, int(round(self.density * n_loaded)))


@dataclass(frozen=True)
class LevelSettings:
    """What pass 3 needs besides the grid: whether to gather the superpoint graph, and the
    frame every tile's coordinate sums are taken in."""

    tiles: TileSettings
    graph: bool
    origin: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class SeamInputs:
    """What one seam window (pass 2) gets from pass 1: the global first-pass ids it owns,
    their sizes, and the nearby tiles' results (each a result dict or the path of its file,
    with the tile's first global id)."""

    owned: np.ndarray
    owned_size: np.ndarray
    tiles: tuple


@dataclass(frozen=True)
class Execution:
    """Where the tasks of a run go (:func:`overseg.executors.run_tasks`)."""

    scheduler: Any = None
    workers: int | None = None
    progress: bool = False

    def run(
        self,
        fn: Callable,
        tasks: Sequence[tuple],
        desc: str,
        unit: str,
        on_done: Callable[[int, Any], None],
    ) -> list:
        return run_tasks(
            fn,
            tasks,
            scheduler=self.scheduler,
            workers=self.workers,
            progress=self.progress,
            desc=desc,
            unit=unit,
            on_done=on_done,
        )
