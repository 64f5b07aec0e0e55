"""Structure-aware point cloud encoders (paper §3.2), the distillation loss and inference.

- :func:`build_model` — ``backbone="ptv3"|"sparseconv"|"kpconv"``, ``preset="tiny"|"base"``.
- :class:`DistillationLoss` — Eq. 4-7 (intra-region compactness + inter-region margin).
- :func:`load_model` / :func:`embed` — checkpoints (``"default"`` = bundled weights) and
  memory-bounded, tiled per-point embeddings for the segmentation pipeline.

Everything here needs PyTorch (the ``overseg[learned]`` extra); without it, importing this
package raises :class:`overseg.errors.MissingDependencyError` (an ImportError) that says so.
"""

from ..errors import missing_dependency

try:
    import torch  # noqa: F401
except ImportError as _exc:
    raise missing_dependency(
        "the learned model (overseg.model)", "PyTorch", "learned", _exc
    ) from _exc

from .core import BACKBONES, PRESETS, OversegModel, build_model
from .inference import (
    DEFAULT_WEIGHTS,
    embed,
    load_checkpoint,
    load_model,
    save_checkpoint,
    weights_path,
)
from .loss import DistillationLoss, distillation_loss

__all__ = [
    "BACKBONES",
    "PRESETS",
    "OversegModel",
    "build_model",
    "DistillationLoss",
    "distillation_loss",
    "DEFAULT_WEIGHTS",
    "embed",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "weights_path",
]
