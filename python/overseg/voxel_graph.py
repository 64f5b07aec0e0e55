"""The voxel graph: the one object every stage of :mod:`overseg.pipeline` takes and returns.

:func:`overseg.pipeline.voxelize` creates it (voxel keys, centroids, counts, feature means,
the point -> voxel inverse), :func:`~overseg.pipeline.neighbours` adds the k-NN table and the
adjacency edges, :func:`~overseg.pipeline.describe` adds the per-voxel descriptors and their
column :class:`DescriptorLayout`; :func:`~overseg.pipeline.cluster`,
:func:`~overseg.pipeline.nest` and :func:`~overseg.pipeline.propagate` read it. A
:class:`overseg.Segmentation` and a :class:`overseg.Hierarchy` hold the graph of their run.

Stages never modify the graph they are given: each returns a new :class:`VoxelGraph`
(``dataclasses.replace``) that shares the arrays it did not change, so a caller may keep
any intermediate graph. Arrays a later stage does not need may be ``None`` (``segment()``
without details drops them early to bound its memory).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from .errors import InputError
from .validation import describe

__all__ = ["DescriptorLayout", "VoxelGraph", "GraphFields", "check_graph", "FIELD_STAGES"]


@dataclass(frozen=True)
class DescriptorLayout:
    """Where the descriptor columns of a :class:`VoxelGraph` come from.

    Attributes
    ----------
    width : int
        Number of descriptor columns D.
    xyz_columns : slice or None
        Columns holding ``(centroid - origin) * xyz_weight / spatial_scale`` (compactness);
        None without them.
    xyz_weight : float
    feature_columns : slice or None
        Columns holding ``feature_weight * (f - median) / spread / sqrt(C)`` of the voxel
        feature means (robust standardisation of the cloud described); None without them.
    feature_weight : float
    spatial_scale : float or None
        Metres per unit of the xyz columns (None until described).

    The xyz and feature columns are affine in the voxel centroids and feature means: a
    caller that combines several clouds (tiles) can rebuild them in one common frame.
    """

    width: int
    xyz_columns: Optional[slice]
    xyz_weight: float
    feature_columns: Optional[slice]
    feature_weight: float
    spatial_scale: Optional[float] = None


def _layout_field(name: str, empty: Optional[float]) -> property:
    """A read-only property: the graph layout's ``name``, ``empty`` without a layout."""
    return property(
        lambda self: empty if self.layout is None else getattr(self.layout, name),
        doc=f"``layout.{name}`` (``{empty}`` without a layout).",
    )


def _graph_field(name: str, doc: str) -> property:
    """A read-only property: the field ``name`` of the object's :class:`VoxelGraph` ``graph``."""
    return property(lambda self: getattr(self.graph, name), doc=doc)


@dataclass
class VoxelGraph:
    """Voxels of one point cloud, their adjacency and their descriptors.

    Attributes
    ----------
    voxel_size : float
        Voxel edge (m).
    origin : (3,) float64
        Float64 origin the coordinates were recentred on (the grid corner).
    inverse : (N,) int64 (int32 in a labels-only run)
        Voxel id of every input point.
    n_voxels : int
        M.
    coords : (M, 3) int32 or None
        Integer voxel keys relative to ``origin`` (sorted x, y, z).
    centroids : (M, 3) float64 or None
        Mean input coordinate of each voxel (input frame).
    local : (M, 3) float32 or None
        ``centroids - origin`` rounded once to float32 (what the kernels work on).
    counts : (M,) int64 or None
        Points per voxel.
    features : (M, C) float64 or None
        Voxel means of the per-point features.
    feature_names : tuple of str or None
        Names of the ``features`` columns when they are a scan's attribute columns
        (``segment(points, attributes=...)``: :func:`overseg.attributes.point_attributes`
        names, then ``feature_0``, ... for ``features=``), so a provider that reads
        attributes by name (the learned boundary models) finds them; None otherwise.
    neighbors : (M, k) int32/int64 or None
        k-NN table of the voxel centroids (-1 padded, self excluded), after
        :func:`~overseg.pipeline.neighbours` when the descriptors use neighbourhoods.
    edges : (E, 2) int32/int64 or None
        Symmetric voxel adjacency (unique pairs ``i < j``) the clustering runs on.
    descriptors : (M, D) float32 or None
        Per-voxel descriptors (after :func:`~overseg.pipeline.describe`).
    layout : DescriptorLayout or None
        Column layout of ``descriptors``.
    """

    voxel_size: float
    origin: np.ndarray
    inverse: np.ndarray
    n_voxels: int
    coords: Optional[np.ndarray] = None
    centroids: Optional[np.ndarray] = None
    local: Optional[np.ndarray] = None
    counts: Optional[np.ndarray] = None
    features: Optional[np.ndarray] = None
    neighbors: Optional[np.ndarray] = None
    edges: Optional[np.ndarray] = None
    descriptors: Optional[np.ndarray] = None
    layout: Optional[DescriptorLayout] = None
    feature_names: Optional[tuple[str, ...]] = None

    def __len__(self) -> int:
        return int(self.n_voxels)

    @property
    def n_points(self) -> int:
        return int(len(self.inverse))

    def replace(self, **changes) -> "VoxelGraph":
        """A new graph with ``changes`` (the other arrays are shared, not copied)."""
        return dataclasses.replace(self, **changes)

    # the names of the former VoxelDescriptors container (overseg._pipeline.voxel_descriptors)

    @property
    def means(self) -> Optional[np.ndarray]:
        """Alias of :attr:`centroids`."""
        return self.centroids

    xyz_columns = _layout_field("xyz_columns", None)
    xyz_weight = _layout_field("xyz_weight", 0.0)
    feature_columns = _layout_field("feature_columns", None)
    feature_weight = _layout_field("feature_weight", 0.0)


class GraphFields:
    """The voxel graph fields of a result holding its :class:`VoxelGraph` as ``graph``
    (:class:`overseg.Segmentation`, :class:`overseg.Hierarchy`), read from the graph."""

    voxel_inverse = _graph_field("inverse", "(N,) int64 voxel id of every input point.")
    voxel_centroids = _graph_field(
        "centroids", "(M, 3) float64 mean coordinate of each voxel (input frame)."
    )
    voxel_counts = _graph_field("counts", "(M,) int64 points per voxel.")
    edges = _graph_field("edges", "(E, 2) int64 voxel adjacency graph the clustering ran on.")
    voxel_size = _graph_field("voxel_size", "Voxel edge length in metres.")
    origin = _graph_field(
        "origin", "(3,) float64 origin the coordinates were recentred on before float32 work."
    )


#: the stage of :mod:`overseg.pipeline` that fills each field a later stage reads
FIELD_STAGES = {
    "local": "voxelize",
    "counts": "voxelize",
    "centroids": "voxelize",
    "neighbors": "neighbours",
    "edges": "neighbours",
    "descriptors": "describe",
}


def check_graph(
    graph: Any, who: str, *, needs: tuple[str, ...] = (), name: str = "graph"
) -> VoxelGraph:
    """``graph`` when it is a :class:`VoxelGraph` holding every field of ``needs`` (checks of
    the type and of ``None`` only: no pass over the arrays); :class:`InputError` naming the
    argument, or the stage of :data:`FIELD_STAGES` to run first, otherwise. ``who`` is the
    stage asking (``"cluster"``). A graph of at most one voxel needs no field: every stage
    has its answer for it without them."""
    if not isinstance(graph, VoxelGraph):
        raise InputError(
            f"{name}: expected an overseg.voxel_graph.VoxelGraph (from pipeline.voxelize), "
            f"got {describe(graph)}"
        )
    for field in needs if graph.n_voxels > 1 else ():
        if getattr(graph, field) is None:
            stage = FIELD_STAGES.get(field)
            first = f" (run pipeline.{stage}() first)" if stage else ""
            raise InputError(f"{who}: {name} has no {field}{first}")
    return graph
