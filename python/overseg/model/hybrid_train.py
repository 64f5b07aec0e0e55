"""Deprecated: the hybrid encoder's training driver moved to :mod:`overseg.train.hybrid`
(every training driver lives in :mod:`overseg.train`; the model package holds the encoders,
the loss and the checkpoint I/O only).

The former names resolve for one release with a ``DeprecationWarning``. They are looked up
by name with :mod:`importlib`, so nothing in ``overseg.model`` imports the training layer
above it.
"""

from __future__ import annotations

import importlib
import warnings

#: the former public names, all in overseg.train.hybrid
MOVED = ("block_inputs", "train_hybrid", "validate_hybrid")
__all__ = list(MOVED)


def __getattr__(name: str):
    if name not in MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"overseg.model.hybrid_train.{name} is deprecated: use overseg.train.{name}",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module("overseg.train.hybrid"), name)
