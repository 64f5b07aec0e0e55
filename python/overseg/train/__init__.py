"""Every training driver of overseg (layer above the pipeline, the model and the dataset).

- :mod:`overseg.train.distill` -- the distillation encoders (PTv3 / sparse conv / KPConv,
  paper §3.2, §4.3): :class:`TrainConfig`, :func:`train`, :func:`validate`, :class:`Augment`.
- :mod:`overseg.train.hybrid` -- the hybrid encoder (:mod:`overseg.model.hybrid`):
  :func:`train_hybrid`, :func:`block_inputs`, :func:`validate_hybrid`.

The command line is ``overseg train`` (:mod:`overseg.cli.train`). Importing this package
does not import torch; the drivers import it when they run.
"""

from __future__ import annotations

import importlib
import warnings

from .distill import Augment, TrainConfig, train, validate
from .hybrid import block_inputs, train_hybrid, validate_hybrid

__all__ = [
    "TrainConfig",
    "train",
    "validate",
    "Augment",
    "train_hybrid",
    "block_inputs",
    "validate_hybrid",
]


def __getattr__(name: str):
    # deprecated alias (one release): the command line moved to overseg.cli.train. Resolved
    # by name with importlib: the CLI sits above this package, so no import statement here
    # points up the layers.
    if name == "main":
        warnings.warn(
            "overseg.train.main is deprecated: run `overseg train ...` or "
            "overseg.cli.main(['train', ...])",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module("overseg.cli.train").main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
