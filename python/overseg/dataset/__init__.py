"""Distillation dataset construction (paper section 3.1).

scene -> square blocks -> BEV image per block -> 2D teacher masks (SAM or the offline
classical teacher) -> lifted to points (Eq. 2) -> split by ground-truth label and 3D
connectivity -> small regions merged -> sharded npz samples + JSON manifest, read back by
:class:`DistillationDataset`.

>>> from overseg.dataset import build_dataset, DistillationDataset, collate_blocks
>>> build_dataset(["tile.laz"], "ds", teacher="classical")          # doctest: +SKIP
>>> ds = DistillationDataset("ds", split="train")                    # doctest: +SKIP
"""

from __future__ import annotations

from .bev import (
    BlockImage,
    auto_fill_radius,
    choose_pixel_size,
    fill_gaps,
    point_density,
    render_block,
)
from .blocks import Block, block_hash, make_blocks
from .build import build_dataset, load_scene_labels, process_scene
from .features import DEFAULT_FEATURES, FEATURE_NAMES, height_above_ground, point_features
from .refine import RefineResult, block_graph, lift, propagate_labels, refine_regions
from .store import DistillationDataset, Manifest, collate_blocks, load_manifest, split_of
from .teachers import (
    ClassicalMaskGenerator,
    MaskGenerator,
    SamMaskGenerator,
    get_teacher,
    masks_to_label_image,
    remove_small_regions,
)

__all__ = [
    "Block",
    "auto_fill_radius",
    "fill_gaps",
    "point_density",
    "BlockImage",
    "ClassicalMaskGenerator",
    "DEFAULT_FEATURES",
    "DistillationDataset",
    "FEATURE_NAMES",
    "Manifest",
    "MaskGenerator",
    "RefineResult",
    "SamMaskGenerator",
    "block_graph",
    "block_hash",
    "build_dataset",
    "choose_pixel_size",
    "collate_blocks",
    "get_teacher",
    "height_above_ground",
    "lift",
    "load_manifest",
    "load_scene_labels",
    "make_blocks",
    "masks_to_label_image",
    "point_features",
    "process_scene",
    "propagate_labels",
    "refine_regions",
    "remove_small_regions",
    "render_block",
    "split_of",
]
