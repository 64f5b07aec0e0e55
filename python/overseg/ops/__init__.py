"""Validated wrappers of every native kernel.

This package is the only one that imports ``overseg._core``. Each function accepts numpy
arrays or torch tensors (moved to the CPU), checks shapes, dtypes, finiteness and index
ranges, and raises :class:`overseg.errors.InputError` with a message that names the
argument, what was expected and what was given. Results are numpy arrays or small
dataclasses of numpy arrays. Every function takes ``threads`` (0 = all cores) and gives
the same result for any thread count.
"""

from __future__ import annotations

# ruff: noqa: F403 - the package re-exports each family module's __all__ (as asyncio does)
from . import (
    baselines,
    bev,
    cluster,
    features,
    laz,
    metrics,
    neighbors,
    regions,
    serialization,
    sparse,
    voxel,
)
from .baselines import *
from .bev import *
from .cluster import *
from .common import hardware_threads
from .features import *
from .hybrid_rounds import HybridRounds, hybrid_rounds
from .laz import *
from .metrics import *
from .neighbors import *
from .regions import *
from .serialization import *
from .sparse import *
from .voxel import *

__all__ = [
    *voxel.__all__,
    "hardware_threads",
    *neighbors.__all__,
    *bev.__all__,
    *regions.__all__,
    *cluster.__all__,
    *serialization.__all__,
    *sparse.__all__,
    *features.__all__,
    "hybrid_rounds",
    "HybridRounds",
    *metrics.__all__,
    *baselines.__all__,
    *laz.__all__,
]
