"""The stages of :func:`overseg.segment`, each on one :class:`~overseg.voxel_graph.VoxelGraph`.

``voxelize -> neighbours -> describe -> cluster -> nest -> propagate``:

- :func:`voxelize` (points -> graph): voxel keys, centroids (and their float32 copy relative
  to a float64 origin, so UTM coordinates keep millimetre precision), counts, feature means,
  point -> voxel inverse.
- :func:`neighbours` (graph -> graph): one exact k-NN query over the voxel centroids gives
  the descriptor neighbourhoods and the symmetric adjacency edges.
- :func:`describe` (graph -> graph): the per-voxel descriptors of a
  :class:`~overseg.providers.DescriptorProvider` and their column layout.
- :func:`cluster` (graph -> voxel labels): ``ops.cluster_superpoints`` weighted by the voxel
  point counts; :func:`nest` continues the greedy to coarser levels
  (:mod:`overseg.hierarchy`); :func:`propagate` maps voxel labels onto the points.

Every stage returns a new graph (arrays it did not change are shared) and validates only
what its own arguments add; :func:`overseg.segment` validates the user's input once.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Optional, Sequence

import numpy as np

from .. import hierarchy, ops
from ..config import DEFAULT_CONFIG, SegmentConfig
from ..errors import InputError
from ..providers import (
    DescribeRequest,
    DescriptorProvider,
    GeometricProvider,
    check_config,
    feature_count,
)
from ..validation import (
    as_float_matrix,
    as_index_array,
    as_points,
    check_count,
    check_nonnegative,
    check_positive,
    check_threads,
)
from ..validation import describe as describe_array
from ..voxel_graph import VoxelGraph, check_graph

#: what the clustering stages read from the graph (filled by neighbours and describe)
CLUSTER_FIELDS = ("edges", "descriptors", "counts")

__all__ = [
    "voxelize",
    "neighbours",
    "describe",
    "cluster",
    "nest",
    "propagate",
    "check_k",
    "spatial_scale",
    "surface_area",
    "default_n_superpoints",
    "area_and_default_count",
    "target_and_scale",
    "area_cell_keys",
    "count_distinct_cells",
]


# ------------------------------------------------------------------ voxelize


def voxelize_checked(
    xyz: np.ndarray,
    feats: np.ndarray | None,
    voxel_size: float,
    compact: bool,
    threads: int,
    centroids: bool = True,
) -> VoxelGraph:
    """:func:`voxelize` on already validated arrays (what :func:`overseg.segment` calls).

    ``centroids=False``: no float64 ``centroids`` (a labels-only run that reads only the
    float32 ``local``): the kernel computes the means and writes only their float32 copy.
    """
    with_feats = feats is not None and len(xyz) > 0
    # only what the graph keeps: the kernel writes the float32 local means itself (float64
    # difference rounded once, as np.subtract into float32), the int32 inverse directly, and
    # no keys or point order unless they are used (order: the feature means)
    grid = ops.voxelize(
        xyz,
        voxel_size,
        threads=threads,
        index_dtype=np.int32 if compact else np.int64,
        coords=not compact,
        means=bool(centroids),
        order=with_feats,
        local=True,
    )
    m = grid.n_voxels
    origin = np.asarray(grid.origin, dtype=np.float64).copy()
    vfeat = ops.voxel_mean(feats, grid, threads=threads) if with_feats else None
    if vfeat is not None and vfeat.ndim == 1:
        vfeat = vfeat[:, None]
    return VoxelGraph(
        voxel_size=float(voxel_size),
        origin=origin,
        inverse=grid.inverse,  # int32 when compact and the voxel ids fit (only indexes labels)
        n_voxels=m,
        coords=grid.coords,
        centroids=grid.means,
        local=grid.local,
        counts=grid.counts,
        features=vfeat,
    )


def voxelize(
    points: Any, features: Any = None, *, voxel_size: float, compact: bool = False, threads: int = 0
) -> VoxelGraph:
    """Voxels of ``points`` ((N, 3) float array) with the means of ``features`` ((N, C) or None).

    ``compact=True``: no voxel keys and an int32 inverse (a labels-only run).
    """
    xyz = as_points(points, "points")
    feats = None
    if features is not None:
        feats = as_float_matrix(
            features[:, None] if np.ndim(features) == 1 else features, "features"
        )
        if len(feats) != len(xyz):
            raise InputError(
                f"features: expected one row per point ({len(xyz)}), got {describe_array(feats)}"
            )
    voxel_size = check_positive(voxel_size, "voxel_size")
    return voxelize_checked(xyz, feats, voxel_size, bool(compact), check_threads(threads))


# ------------------------------------------------------------------ neighbours


def check_k(k: Any, config: SegmentConfig) -> int:
    """``k`` (None: ``config.k``) as a positive integer."""
    return check_count(check_config(config).k if k is None else k, "k")


def neighbours(
    graph: VoxelGraph,
    k: int | None = None,
    *,
    provider: Optional[DescriptorProvider] = None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
) -> VoxelGraph:
    """The graph with its k-NN table (``neighbors``) and adjacency ``edges``.

    One query of ``max(k, config.feature_k)`` neighbours when the provider's descriptors
    use neighbourhoods (geometric, hybrid), else ``k`` (and no table is kept); the edges
    are the symmetric k-nearest pairs, int32 when the ids fit (read in place by the
    clustering). Distances are not kept.
    """
    check_graph(graph, "neighbours", needs=("local",))
    cfg = check_config(config)
    k = check_k(k, cfg)
    threads = check_threads(threads)
    prov = provider if provider is not None else GeometricProvider()
    m = graph.n_voxels
    if m <= 1:
        return graph.replace(neighbors=None, edges=np.zeros((0, 2), dtype=np.int64))
    uses = bool(prov.uses_neighbourhoods)
    kq = min(max(k, cfg.feature_k) if uses else k, m - 1)
    edge_dtype = np.int32 if m < 2**31 else np.int64  # written as int32 directly, no copy
    nb, edges = ops.knn_graph(graph.local, kq, min(k, kq), threads=threads, edge_dtype=edge_dtype)
    return graph.replace(neighbors=nb if uses else None, edges=edges)


# ------------------------------------------------------------------ describe


def describe(
    graph: VoxelGraph,
    *,
    spatial_scale: float,
    provider: Optional[DescriptorProvider] = None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
    progress: bool = False,
    done=None,
) -> VoxelGraph:
    """The graph with the provider's ``descriptors`` and their ``layout``.

    ``spatial_scale``: metres per unit of the xyz columns (:func:`spatial_scale`; a tiled
    run gives one common value). ``done(name)`` is called as each of the provider's
    ``stage_names`` finishes (timings). Needs :func:`neighbours` first for providers that
    use neighbourhoods. A graph of at most one voxel gets zero descriptors.
    """
    prov = provider if provider is not None else GeometricProvider()
    check_graph(graph, "describe", needs=("neighbors",) if prov.uses_neighbourhoods else ())
    cfg = check_config(config)
    spatial_scale = check_positive(spatial_scale, "spatial_scale")
    layout = prov.layout(cfg, feature_count(graph))
    layout = dataclasses.replace(layout, spatial_scale=float(spatial_scale))
    m = graph.n_voxels
    if m <= 1:
        return graph.replace(descriptors=np.zeros((m, layout.width), np.float32), layout=layout)
    request = DescribeRequest(spatial_scale, cfg, check_threads(threads), bool(progress))
    if done is not None:
        request = dataclasses.replace(request, done=done)
    desc = prov.describe(graph, request)
    return graph.replace(descriptors=desc, layout=layout)


# ------------------------------------------------------------------ counts and scales


def surface_area(
    local_xyz: np.ndarray, *, config: Optional[SegmentConfig] = None, threads: int = 0
) -> float:
    """Scanned surface area estimate (m^2): occupied ``config.area_cell`` cubes x area_cell^2."""
    cell = check_config(config).area_cell
    local_xyz = as_points(local_xyz, "local_xyz", finite=False)  # the kernel checks the values
    if len(local_xyz) == 0:
        return 0.0
    return ops.occupied_cells(local_xyz, cell, threads=threads)[0] * cell**2


def default_n_superpoints(
    voxel_xyz: np.ndarray, resolution: float = DEFAULT_CONFIG.resolution, *, threads: int = 0
) -> int:
    """Target count used when ``n_superpoints`` is not given: occupied ``resolution``-m cubes."""
    voxel_xyz = as_points(voxel_xyz, "voxel_xyz", finite=False)  # the kernel checks the values
    check_positive(resolution, "resolution")
    if len(voxel_xyz) == 0:
        return 0
    return max(1, ops.occupied_cells(voxel_xyz, resolution, threads=threads)[0])


def area_and_default_count(
    local_xyz: np.ndarray,
    resolution: float,
    n_superpoints: int | None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
) -> tuple[float, int]:
    """surface_area() and (n_superpoints or default_n_superpoints()) from one pass.

    When ``resolution`` is a whole multiple of the area cell the area cubes nest in the
    resolution cubes (both grids are aligned on multiples of their size), so one
    ``occupied_cells`` sort counts both.
    """
    cell = check_config(config).area_cell
    check_positive(resolution, "resolution")
    check_count(n_superpoints, "n_superpoints", allow_none=True)
    local_xyz = as_points(local_xyz, "local_xyz", finite=False)  # the kernel checks the values
    ratio = resolution / cell
    nested = abs(ratio - round(ratio)) <= 1e-9 and round(ratio) >= 1
    factor = int(round(ratio)) if nested else 1
    cells, parents = ops.occupied_cells(local_xyz, cell, factor, threads=threads)
    area = cells * cell**2
    if n_superpoints is not None:
        return area, n_superpoints
    if not nested:
        return area, default_n_superpoints(local_xyz, resolution, threads=threads)
    return area, max(1, parents)


def spatial_scale(area: float, target: int, config: SegmentConfig | None = None) -> float:
    """Metres per unit of the xyz descriptor columns: ``spatial_alpha`` x the expected
    superpoint side ``sqrt(area / target)`` (area: :func:`surface_area`)."""
    check_nonnegative(area, "area")
    check_count(target, "target")
    return check_config(config).spatial_alpha * math.sqrt(max(area, 1e-6) / target)


def target_and_scale(
    graph: VoxelGraph,
    n_superpoints: int | None,
    regularization: float | None,
    resolution: float,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
) -> tuple[int | None, float]:
    """Cluster target (None with a regularization) and the spatial scale of the xyz columns:
    :func:`segment`'s defaults for one cloud (the area and the count of ``graph.local``)."""
    cfg = check_config(config)
    check_positive(resolution, "resolution")
    check_graph(graph, "target_and_scale", needs=("local",) if regularization is None else ())
    if regularization is None:
        area, target = area_and_default_count(graph.local, resolution, n_superpoints, cfg, threads)
        return target, spatial_scale(area, target, cfg)
    check_nonnegative(regularization, "regularization")
    return None, cfg.spatial_alpha * resolution


def area_cell_keys(centroids: np.ndarray, config: Optional[SegmentConfig] = None) -> np.ndarray:
    """(M, 3) int64 index of the ``config.area_cell`` cube holding each voxel centroid, in the
    frame of the coordinates given (absolute coordinates: cells agree between tiles)."""
    ac = check_config(config).area_cell
    return np.floor(np.asarray(as_points(centroids, "centroids"), np.float64) / ac).astype(np.int64)


def count_distinct_cells(cells: np.ndarray) -> int:
    """Number of distinct rows of (K, 3) integer cell indices (:func:`area_cell_keys`); the
    area of :func:`surface_area` is that count x area_cell^2."""
    cm = as_index_array(cells, "cells", ndim=2, cols=3)
    if not len(cm):
        return 0
    cm = cm - cm.min(0)  # one 1-D key per cell (a row-wise unique is ~25x slower)
    dims = cm.max(0) + 1
    return int(len(np.unique((cm[:, 0] * dims[1] + cm[:, 1]) * dims[2] + cm[:, 2])))


# ------------------------------------------------------------------ cluster, nest, propagate


def cluster(
    graph: VoxelGraph,
    n_superpoints: int | None = None,
    *,
    regularization: float | None = None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
    edge_weights: Optional[tuple[np.ndarray, float]] = None,
) -> np.ndarray:
    """(M,) int64 superpoint id of every voxel: ``ops.cluster_superpoints`` on the graph's
    edges and descriptors, weighted by the voxel point counts (target capped at M).

    ``edge_weights``: (per-edge weights, boundary_exponent) from a provider's
    ``edge_weights(graph)`` (:func:`overseg.providers.provider_edge_weights`; the learned
    contour prior), None for geometric mode (the call is then exactly the one without it).
    """
    check_graph(graph, "cluster", needs=CLUSTER_FIELDS)
    cfg = check_config(config)
    check_count(n_superpoints, "n_superpoints", allow_none=True)
    extra = {}
    if edge_weights is not None:
        if not (isinstance(edge_weights, tuple) and len(edge_weights) == 2):
            raise InputError(
                "edge_weights: expected a (per-edge weights, boundary_exponent) tuple or None, "
                f"got {describe_array(edge_weights)}"
            )
        extra = {"edge_weights": edge_weights[0], "boundary_exponent": float(edge_weights[1])}
    m = graph.n_voxels
    if m <= 1:
        return np.zeros(m, dtype=np.int64)
    target = n_superpoints
    if target is not None and target > m:
        target = m  # one superpoint per voxel at most (segment() reports the count it returns)
    vlab = ops.cluster_superpoints(
        graph.edges,
        graph.descriptors,
        weights=graph.counts.astype(np.float64),
        n_superpoints=target,
        regularization=regularization,
        size_exponent=cfg.size_exponent,
        boundary_weight=cfg.boundary_weight,
        coarsen=cfg.coarsen,
        threads=threads,
        **extra,
    )
    return np.asarray(vlab, dtype=np.int64)


def nest(
    graph: VoxelGraph,
    finest: np.ndarray,
    n_superpoints: Sequence[int] | None = None,
    regularization: Sequence[float] | None = None,
    *,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Every level's voxel labels (finest first) and the parents of all but the last.

    ``finest``: :func:`cluster` at the first count (or regularization); the coarser levels
    continue the greedy on the contracted graph (:func:`overseg.hierarchy.nest_voxels`),
    the xyz columns of ``graph.layout`` scaled as a separate run at each count would.
    """
    check_graph(graph, "nest", needs=CLUSTER_FIELDS)
    cfg = check_config(config)
    finest = as_index_array(finest, "finest", length=graph.n_voxels)
    if n_superpoints is not None:
        hierarchy.check_counts(n_superpoints)
    elif regularization is not None:
        hierarchy.check_regularizations(regularization)
    m = graph.n_voxels
    n_lv = len(n_superpoints if n_superpoints is not None else regularization or [0])
    if m <= 1:
        vlab = np.asarray(finest, dtype=np.int64)
        return [vlab] * n_lv, [np.zeros(m, dtype=np.int64)] * (n_lv - 1)
    xyz_cols = graph.layout.xyz_columns if graph.layout is not None else None
    return hierarchy.nest_voxels(
        graph.edges,
        graph.descriptors,
        graph.counts.astype(np.float64),
        finest,
        n_superpoints,
        regularization,
        xyz_columns=xyz_cols,
        size_exponent=cfg.size_exponent,
        boundary_weight=cfg.boundary_weight,
        threads=threads,
    )


def propagate(graph: VoxelGraph, voxel_labels: np.ndarray) -> np.ndarray:
    """(N,) int64 id of every input point: its voxel's label (no point is lost)."""
    check_graph(graph, "propagate")
    labels = as_index_array(voxel_labels, "voxel_labels", length=graph.n_voxels)
    if graph.n_points == 0:
        return np.zeros(0, dtype=np.int64)
    return labels[graph.inverse]
