"""overseg: LiDAR point cloud oversegmentation into superpoints.

The public API is small: :func:`segment` turns points into per-point superpoint ids
(:func:`choose_voxel_size` tells which voxel it will use, :class:`SegmentConfig` holds every
tuning knob),
:func:`load` / :func:`save` read and write point cloud files (:mod:`overseg.io`),
:mod:`overseg.ops` exposes the validated native kernels, :mod:`overseg.tiles` segments huge
scans tile by tile. Imports stay light: torch is only imported when a learned model is used,
laspy/plyfile only when a file is read or written.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .config import DescriptorWeights, SegmentConfig
from .errors import InputError, OversegError
from .hierarchy import Hierarchy, Level
from .pipeline import Segmentation, choose_voxel_size, segment

__all__ = [
    "InputError",
    "OversegError",
    "Segmentation",
    "Hierarchy",
    "Level",
    "SegmentConfig",
    "DescriptorWeights",
    "segment",
    "choose_voxel_size",
    "load",
    "save",
    "__version__",
]


def __getattr__(name: str):
    # load/save come from overseg.io, imported on first use (it pulls in laspy and plyfile)
    if name == "load":
        from .io import read

        return read
    if name == "save":
        from .io import write

        return write
    raise AttributeError(f"module 'overseg' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + ["load", "save"])
