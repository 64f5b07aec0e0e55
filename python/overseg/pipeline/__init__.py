"""Raw points to superpoints, stage by stage: :func:`segment` and the stages it composes.

Every stage takes (and, up to clustering, returns) one
:class:`~overseg.voxel_graph.VoxelGraph`:

1. :func:`voxelize` the points; coordinates and features are averaged per voxel. The voxel
   edge defaults to :func:`choose_voxel_size`: 0.1 to 0.3 m from the point density in
   geometric mode, the encoder's own grid with a learned model. Coordinates are recentred
   on a float64 origin first, so UTM/Lambert coordinates keep millimetre precision.
2. :func:`neighbours`: one exact k-NN query over voxel centroids gives both the
   neighbourhoods of the per-voxel descriptors and the voxel adjacency graph.
3. :func:`describe`: per-voxel descriptors of a descriptor provider
   (:mod:`overseg.providers`). ``model=None`` (geometric mode): surface normal, linearity,
   planarity, scattering, verticality, height above a local ground estimate, plus the
   per-point ``features``, each scaled to a comparable range (``geometric_descriptors``).
   ``model="default"``: the bundled hybrid encoder (:mod:`overseg.model.provider`) appends
   a learned embedding of those same per-voxel inputs to the geometric columns; a
   PTv3-family checkpoint embeds every voxel of its own grid instead. When the encoder or
   its weights are not available, a warning names the fallback and the geometric
   descriptors are used.
4. :func:`cluster` (``ops.cluster_superpoints``) on the voxel graph with the voxel point
   counts as weights: every superpoint is connected and the count is within +-10 % of the
   target. :func:`nest` continues the greedy on the contracted graph of the finest level
   for coarser levels (:mod:`overseg.hierarchy`): nested, connected levels.
5. :func:`propagate` voxel ids back to every input point (the voxel inverse).

Every knob comes from a frozen :class:`overseg.config.SegmentConfig`; the measurements
behind the defaults are in ``benchmarks/RESULTS.md``. Without ``n_superpoints`` the target
count is the number of occupied ``resolution``-metre cubes (:func:`default_n_superpoints`)
and the xyz columns use :func:`spatial_scale` of the occupied area (:func:`surface_area`).
"""

from __future__ import annotations

from ..providers import (
    DescriptorProvider,
    geometric_descriptors,
    register_provider,
    resolve,
    robust_center_spread,
)
from ..voxel_graph import DescriptorLayout, VoxelGraph
from . import stages
from .driver import (
    DEFAULT_ATTRIBUTES,
    DEFAULT_MODEL,
    Segmentation,
    resolve_model,
    segment,
    voxel_descriptors,
)
from .inputs import attribute_columns
from .stages import *  # noqa: F403 - every stage (stages.__all__)
from .voxel_size import choose_voxel_size

__all__ = [
    "segment",
    "Segmentation",
    "VoxelGraph",
    "DescriptorLayout",
    "DescriptorProvider",
    "DEFAULT_MODEL",
    "DEFAULT_ATTRIBUTES",
    "attribute_columns",
    "choose_voxel_size",
    *stages.__all__,
    "robust_center_spread",
    "geometric_descriptors",
    "resolve",
    "resolve_model",
    "register_provider",
    "voxel_descriptors",
]
