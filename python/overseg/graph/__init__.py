"""The superpoint graph: adjacency of superpoints with per-superpoint and per-edge features.

Two superpoints are adjacent when an edge of the node graph the clustering ran on (the
voxel k-NN graph of :func:`overseg.segment`) joins them. Features are computed once at the
finest level from the points and the node graph as additive statistics (counts, sums,
centred second moments, bounding boxes, label histograms; per node pair across a boundary:
count, sum and sum of squares of the offsets), and every coarser level of a hierarchy
aggregates them through its parent map (Chan's pairwise update for the moments): one pass
over the points whatever the number of levels.

Per superpoint: centroid, point count, axis-aligned extent, the covariance eigen-features
(linearity, planarity, scattering, verticality, as :func:`overseg.ops.geometric_features`
defines them), normal, mean of the per-point attributes, majority label and its share.
Per directed edge ``src -> dst`` (both directions are stored): shared boundary size (node
pairs joined across the boundary), centroid offset ``centroid[dst] - centroid[src]``,
mean and standard deviation of the boundary offsets (coordinate of the ``dst``-side node
minus the ``src``-side node, per axis), size ratio ``size[dst] / size[src]`` and the angle
between the two normals (radians, in [0, pi/2]).

Export: :meth:`SuperpointGraph.save` / :func:`save_graphs` (one ``.npz``),
:func:`load_graphs`, and :meth:`SuperpointGraph.to_pyg` (``torch_geometric.data.Data``,
only when torch_geometric is installed: the optional extra ``overseg[pyg]``).
"""

from __future__ import annotations

from .build import (
    graphs_from_details,
    graphs_from_partials,
    partial_stats,
    superpoint_graph,
    superpoint_graphs,
)
from .superpoint import EDGE_FEATURES, NODE_FEATURES, SuperpointGraph, load_graphs, save_graphs

__all__ = [
    "SuperpointGraph",
    "superpoint_graph",
    "superpoint_graphs",
    "graphs_from_details",
    "save_graphs",
    "load_graphs",
    "partial_stats",
    "graphs_from_partials",
    "NODE_FEATURES",
    "EDGE_FEATURES",
]
