"""Deprecated: the segment pipeline moved to :mod:`overseg.pipeline` (stages on one
:class:`~overseg.voxel_graph.VoxelGraph`) and :mod:`overseg.providers` (descriptors).

Every former name still resolves for one release, with a ``DeprecationWarning`` that names
its new home.
"""

from __future__ import annotations

import importlib
import warnings

#: former name -> (new module, new name)
MOVED = {
    "segment": ("overseg.pipeline", "segment"),
    "Segmentation": ("overseg.pipeline", "Segmentation"),
    "choose_voxel_size": ("overseg.pipeline", "choose_voxel_size"),
    "default_n_superpoints": ("overseg.pipeline", "default_n_superpoints"),
    "surface_area": ("overseg.pipeline", "surface_area"),
    "spatial_scale": ("overseg.pipeline", "spatial_scale"),
    "resolve_model": ("overseg.pipeline", "resolve_model"),
    "voxel_descriptors": ("overseg.pipeline", "voxel_descriptors"),
    "DEFAULT_MODEL": ("overseg.pipeline", "DEFAULT_MODEL"),
    "VoxelDescriptors": ("overseg.voxel_graph", "VoxelGraph"),
    "geometric_descriptors": ("overseg.providers", "geometric_descriptors"),
    "_robust_center_spread": ("overseg.providers", "robust_center_spread"),
    "_robust_scale": ("overseg.providers", "robust_scale"),
    "_check_config": ("overseg.providers", "check_config"),
    "_check_model": ("overseg.providers", "check_model"),
    "_descriptor_offsets": ("overseg.providers", "descriptor_offsets"),
    "_sample_occupancy": ("overseg.pipeline.voxel_size", "sample_occupancy"),
    "_auto_voxel_size": ("overseg.pipeline.voxel_size", "auto_voxel_size"),
    "_area_and_default_count": ("overseg.pipeline.stages", "area_and_default_count"),
}

__all__ = sorted(n for n in MOVED if not n.startswith("_"))


def __getattr__(name: str):
    try:
        module, new = MOVED[name]
    except KeyError:
        raise AttributeError(f"module 'overseg._pipeline' has no attribute {name!r}") from None
    warnings.warn(f"overseg._pipeline.{name} is deprecated: use {module}.{new}",
                  DeprecationWarning, stacklevel=2)  # fmt: skip
    return getattr(importlib.import_module(module), new)


def __dir__():
    return sorted(list(globals()) + list(MOVED))
