"""Refined teacher regions of a whole scene (issue 21 item 2: the learned boundary's target).

:func:`scene_regions` runs the distillation dataset's per-block pipeline
(:func:`overseg.dataset.build_dataset`: square blocks -> BEV image -> teacher masks -> lifted
to points -> split by ground-truth label and 3D connectivity -> small regions merged) on one
scene and returns, per point, a scene-wide region id and the block it came from, instead of
writing shards. Every setting is :func:`build_dataset`'s default unless given, so the regions
are the ones a dataset of that scene would hold.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from .build import build_dataset, refined_blocks, scene_specs
from .teachers import MaskGenerator, get_teacher

__all__ = ["SceneRegions", "scene_regions", "region_settings"]

#: build_dataset parameters that are not per-block settings
_NOT_SETTINGS = ("scenes", "out_dir", "teacher", "teacher_options", "workers", "scheduler",
                 "resume", "progress", "val_fraction", "shard_size")  # fmt: skip


@dataclass(frozen=True)
class SceneRegions:
    """Per-point refined teacher regions of a scene.

    ``region``: (N,) int64 scene-wide region id, -1 where no kept block covers the point or
    refinement dropped it (``drop_small``); ``block``: (N,) int64 index of the kept block
    the point's region came from, -1 likewise. Ids of different blocks never coincide, so
    a region change across blocks is a block seam, not a teacher boundary (compare
    ``block`` to tell the two apart).
    """

    region: np.ndarray
    block: np.ndarray
    n_blocks: int

    @property
    def n_regions(self) -> int:
        return int(len(np.unique(self.region[self.region >= 0])))


def region_settings(**overrides: Any) -> dict:
    """The per-block settings of :func:`build_dataset` (its defaults) with ``overrides``."""
    params = inspect.signature(build_dataset).parameters
    settings = {k: p.default for k, p in params.items()
                if k not in _NOT_SETTINGS and p.default is not inspect.Parameter.empty}
    unknown = sorted(set(overrides) - set(settings))
    if unknown:
        raise InputError(f"scene_regions: unknown settings {unknown}")
    settings.update(overrides)
    return settings


def scene_regions(
    cloud: Any,
    *,
    teacher: str | MaskGenerator = "classical",
    name: str = "scene",
    threads: int = 0,
    **settings: Any,
) -> SceneRegions:
    """Refined teacher regions of one scene (see the module docstring).

    ``cloud``: a PointCloud (its ``labels``, or its ``classification`` through ``label_map``,
    are the ground truth the regions are split by); ``settings``: :func:`build_dataset`
    keywords (``block_size``, ``min_region``, ``labels``, ``label_map``, ...).
    """
    cfg = region_settings(threads=int(threads), **settings)
    spec = scene_specs([(str(name), cloud)])[0]
    n = len(cloud.xyz)
    region = np.full(n, -1, np.int64)
    block = np.full(n, -1, np.int64)
    offset, n_blocks = 0, 0
    for b, arrays, _meta in refined_blocks(spec, cloud, cfg, get_teacher(teacher)):
        r = np.asarray(arrays["region"], np.int64)
        ok = r >= 0
        ids = b.point_ids[ok]
        region[ids] = r[ok] + offset
        block[ids] = n_blocks
        offset += int(r.max()) + 1 if ok.any() else 0
        n_blocks += 1
    return SceneRegions(region, block, n_blocks)
