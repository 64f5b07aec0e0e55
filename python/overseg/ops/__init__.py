"""Validated wrappers of every native kernel.

This package is the only one that imports ``overseg._core``. Each function accepts numpy
arrays or torch tensors (moved to the CPU), checks shapes, dtypes, finiteness and index
ranges, and raises :class:`overseg.errors.InputError` with a message that names the
argument, what was expected and what was given. Results are numpy arrays or small
dataclasses of numpy arrays. Every function takes ``threads`` (0 = all cores) and gives
the same result for any thread count.
"""

from __future__ import annotations

from .baselines import l0_partition, vccs, voxel_adjacency
from .bev import BEV_MODES, BevRaster, bev_to_uint8, lift_masks, rasterize_bev
from .cluster import cluster_grid, cluster_superpoints
from .common import hardware_threads
from .features import (
    FEATURE_NAMES,
    GeometricFeatures,
    geometric_block,
    geometric_features,
    smooth_rows,
)
from .hybrid_rounds import hybrid_rounds
from .laz import encode_byte_layers
from .metrics import BoundaryMetrics, OracleAccuracy, boundary_metrics, oracle_accuracy
from .neighbors import knn, knn_edges, knn_graph, knn_query, symmetric_edges
from .regions import merge_small, split_components
from .serialization import SERIALIZE_ORDERS, serialize
from .sparse import downsample_map, kernel_map, kernel_offsets, submconv
from .voxel import VoxelGrid, occupied_cells, voxel_majority, voxel_mean, voxelize

__all__ = [
    "encode_byte_layers",
    "VoxelGrid",
    "voxelize",
    "occupied_cells",
    "voxel_mean",
    "voxel_majority",
    "hardware_threads",
    "knn",
    "knn_query",
    "knn_edges",
    "knn_graph",
    "symmetric_edges",
    "BevRaster",
    "rasterize_bev",
    "bev_to_uint8",
    "lift_masks",
    "BEV_MODES",
    "split_components",
    "merge_small",
    "cluster_superpoints",
    "cluster_grid",
    "SERIALIZE_ORDERS",
    "serialize",
    "kernel_map",
    "kernel_offsets",
    "downsample_map",
    "submconv",
    "GeometricFeatures",
    "geometric_features",
    "geometric_block",
    "smooth_rows",
    "hybrid_rounds",
    "FEATURE_NAMES",
    "BoundaryMetrics",
    "OracleAccuracy",
    "boundary_metrics",
    "oracle_accuracy",
    "vccs",
    "voxel_adjacency",
    "l0_partition",
]
