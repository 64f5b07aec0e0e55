"""The model object: a backbone plus the input recipe that goes with it.

:class:`OversegModel` wraps one of the three backbones (``ptv3``, ``sparseconv``,
``kpconv``) together with everything needed to feed it raw points — voxel size, feature
recipe, number of extra point features — so that a checkpoint alone rebuilds a model that
can embed a point cloud (see :mod:`overseg.model.inference`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Dict, Optional

import numpy as np
import torch
from torch import Tensor, nn

from ..validation import check_positive
from .encoder import PTv3Encoder
from .point_conv import KPConvUNet
from .sparse_conv import SparseConvUNet
from .structure import BlockBatch, prepare_blocks, recipe_channels

__all__ = ["OversegModel", "build_model", "PRESETS", "BACKBONES"]

BACKBONES = ("ptv3", "sparseconv", "kpconv")

#: Architecture presets. ``tiny`` fits CPU training and tests (a few hundred thousand
#: parameters, 32-d output); ``base`` follows PTv3's default configuration with the paper's
#: 384-d output.
PRESETS: Dict[str, Dict[str, Dict[str, Any]]] = {
    "ptv3": {
        "tiny": dict(
            out_dim=32,
            enc_channels=(16, 32, 64, 64),
            enc_depths=(1, 1, 1, 1),
            enc_heads=(1, 2, 4, 4),
            dec_channels=(16, 32, 64),
            dec_depths=(1, 1, 1),
            dec_heads=(1, 2, 4),
            patch_size=128,
            mlp_ratio=2.0,
        ),
        "base": dict(
            out_dim=384,
            enc_channels=(32, 64, 128, 256, 512),
            enc_depths=(2, 2, 2, 6, 2),
            enc_heads=(2, 4, 8, 16, 32),
            dec_channels=(64, 64, 128, 256),
            dec_depths=(2, 2, 2, 2),
            dec_heads=(4, 4, 8, 16),
            patch_size=1024,
            mlp_ratio=4.0,
        ),
    },
    "sparseconv": {
        "tiny": dict(
            out_dim=32,
            enc_channels=(16, 32, 64, 64),
            enc_depths=(1, 1, 1, 1),
            dec_channels=(16, 32, 64),
            dec_depths=(1, 1, 1),
        ),
        "base": dict(
            out_dim=384,
            enc_channels=(32, 64, 128, 256, 256),
            enc_depths=(2, 2, 2, 2, 2),
            dec_channels=(64, 64, 128, 256),
            dec_depths=(2, 2, 2, 2),
        ),
    },
    "kpconv": {
        "tiny": dict(
            out_dim=32, enc_channels=(16, 32, 64), enc_depths=(1, 1, 1), dec_channels=(16, 32), k=12
        ),
        "base": dict(
            out_dim=384,
            enc_channels=(64, 128, 256, 512),
            enc_depths=(1, 2, 2, 2),
            dec_channels=(128, 128, 256),
            k=16,
        ),
    },
}


class OversegModel(nn.Module):
    """Backbone + input recipe. ``forward(batch)`` gives (V, out_dim) voxel embeddings."""

    def __init__(self, config: Dict[str, Any]):
        super().__init__()
        self.config = copy.deepcopy(config)
        cfg = self.config
        arch = dict(cfg["arch"])
        backbone = cfg["backbone"]
        in_ch = int(cfg["in_channels"])
        if backbone == "ptv3":
            self.backbone = PTv3Encoder(in_ch, **arch)
        elif backbone == "sparseconv":
            self.backbone = SparseConvUNet(in_ch, **arch)
        elif backbone == "kpconv":
            self.backbone = KPConvUNet(in_ch, voxel_size=float(cfg["voxel_size"]), **arch)
        else:
            raise ValueError(f"backbone: expected one of {BACKBONES}, got {backbone!r}")

    # -- configuration shortcuts
    @property
    def voxel_size(self) -> float:
        return float(self.config["voxel_size"])

    @property
    def recipe(self) -> Sequence[str]:
        return tuple(self.config["recipe"])

    @property
    def n_feat(self) -> int:
        return int(self.config["n_feat"])

    @property
    def out_dim(self) -> int:
        return int(self.config["arch"]["out_dim"])

    def prepare(
        self,
        coords: Sequence[np.ndarray],
        feats: Optional[Sequence[Optional[np.ndarray]]] = None,
        *,
        origins: Optional[Sequence[Optional[np.ndarray]]] = None,
        device: Optional[torch.device] = None,
        threads: int = 0,
    ) -> BlockBatch:
        """Voxelize blocks with this model's voxel size and feature recipe."""
        if device is None:
            device = next(self.parameters()).device
        return prepare_blocks(
            coords,
            feats,
            voxel_size=self.voxel_size,
            recipe=self.recipe,
            coord_scale=float(self.config["coord_scale"]),
            origins=origins,
            device=device,
            threads=threads,
        )

    def forward(self, batch: BlockBatch) -> Tensor:
        return self.backbone(batch)

    def point_embeddings(self, batch: BlockBatch) -> Tensor:
        """(N, out_dim): every point gets its voxel's embedding."""
        return self.forward(batch)[batch.point_voxel]


def build_model(
    backbone: str = "ptv3",
    preset: str = "tiny",
    in_channels: Optional[int] = None,
    out_dim: Optional[int] = None,
    *,
    voxel_size: float = 0.1,
    recipe: Sequence[str] = ("offset",),
    n_feat: int = 0,
    coord_scale: float = 25.0,
    **overrides: Any,
) -> OversegModel:
    """Build a model.

    Parameters
    ----------
    backbone : "ptv3" | "sparseconv" | "kpconv"
    preset : "tiny" | "base"
    in_channels : int, optional
        Input channels of the backbone; must equal what ``recipe`` produces with ``n_feat``
        extra point features (the default).
    out_dim : int, optional
        Embedding dimension (preset default: 32 for tiny, 384 for base as in the paper).
    voxel_size : float
        Grid size of the finest level, metres.
    recipe : sequence of "offset", "height", "feat"
        Input features (see :mod:`overseg.model.structure`).
    n_feat : int
        Number of extra point features used by "feat".
    **overrides
        Architecture keys of the preset to replace (e.g. ``patch_size=256``).
    """
    if backbone not in PRESETS:
        raise ValueError(f"backbone: expected one of {BACKBONES}, got {backbone!r}")
    if preset not in PRESETS[backbone]:
        raise ValueError(f"preset: expected one of {tuple(PRESETS[backbone])}, got {preset!r}")
    voxel_size = check_positive(voxel_size, "voxel_size")
    recipe = tuple(recipe)
    if "feat" in recipe and n_feat <= 0:
        raise ValueError("recipe includes 'feat' but n_feat is 0")
    if "feat" not in recipe:
        n_feat = 0
    expected = recipe_channels(recipe, n_feat)
    if in_channels is not None and int(in_channels) != expected:
        raise ValueError(
            f"in_channels: the recipe {recipe} with n_feat={n_feat} gives {expected} channels, "
            f"got {in_channels}"
        )
    arch = dict(PRESETS[backbone][preset])
    if out_dim is not None:
        arch["out_dim"] = int(out_dim)
    for key, val in overrides.items():
        if key not in arch and key not in (
            "normalize",
            "shuffle_orders",
            "orders",
            "radius_factor",
        ):
            raise ValueError(f"unknown architecture option {key!r} for backbone {backbone!r}")
        arch[key] = val
    config = dict(
        backbone=backbone,
        preset=preset,
        in_channels=expected,
        voxel_size=float(voxel_size),
        recipe=list(recipe),
        n_feat=int(n_feat),
        coord_scale=float(coord_scale),
        arch={k: (list(v) if isinstance(v, tuple) else v) for k, v in arch.items()},
    )
    return OversegModel(config)
