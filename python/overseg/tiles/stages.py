"""The one place where tiles call the segmentation pipeline (:mod:`overseg.pipeline`), stage
by stage: passes 1 and 2 cluster a tile or window (voxelize, neighbours, describe, cluster,
propagate, with :func:`overseg.segment`'s target and spatial scale for the loaded points);
pass 3 takes the voxel graph with descriptors of a tile (spatial scale 1: the driver
rescales the xyz columns for the whole scan) and its share of the occupied area."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .. import pipeline
from ..pipeline import DEFAULT_MODEL, choose_voxel_size, robust_center_spread, spatial_scale
from ..providers import check_config, check_model
from ..validation import check_positive

__all__ = [
    "DEFAULT_MODEL",
    "choose_voxel_size",
    "check_segment_args",
    "default_model_missing",
    "cluster",
    "voxel_graph",
    "area_share",
    "robust_center_spread",
    "spatial_scale",
]


def check_segment_args(
    model: Any, k: Any, resolution: Any, regularization: Any, config: Any
) -> dict:
    """The pipeline settings of a tiled run, checked once in the driver as
    :func:`overseg.segment` checks them (None: segment()'s defaults)."""
    cfg = check_config(config)
    return {
        "model": check_model(model),
        "k": pipeline.check_k(k, cfg),
        "resolution": cfg.resolution
        if resolution is None
        else check_positive(resolution, "resolution"),
        "regularization": None
        if regularization is None
        else check_positive(regularization, "regularization"),
        "config": cfg,
    }


def default_model_missing(model: Any, *, caller: str, stacklevel: int) -> bool:
    """True when ``model`` is "default" and the bundled model is unavailable (warns once)."""
    return (
        isinstance(model, str)
        and model == "default"
        and pipeline.resolve_model(model, caller=caller, stacklevel=stacklevel) is None
    )


def _provider(args):
    with warnings.catch_warnings():
        # the fallback warning is issued once by the driver
        warnings.simplefilter("ignore", RuntimeWarning)
        return pipeline.resolve(args.model)


def cluster(
    xyz: np.ndarray, feats: np.ndarray | None, n_superpoints: int | None, args
) -> np.ndarray:
    """Superpoint labels of the points of one tile or window (what segment() gives them)."""
    provider = _provider(args)
    cfg, threads = args.config, args.threads
    g = pipeline.voxelize(xyz, feats, voxel_size=args.voxel_size, compact=True, threads=threads)
    if g.n_voxels <= 1:
        return np.zeros(len(xyz), dtype=np.int64)
    g = pipeline.neighbours(g, args.k, provider=provider, config=cfg, threads=threads)
    target, scale = pipeline.target_and_scale(
        g, n_superpoints, args.regularization, args.resolution, cfg, threads
    )
    g = pipeline.describe(g, spatial_scale=scale, provider=provider, config=cfg, threads=threads)
    vlab = pipeline.cluster(
        g, target, regularization=args.regularization, config=cfg, threads=threads
    )
    return pipeline.propagate(g, vlab)


def voxel_graph(xyz: np.ndarray, feats: np.ndarray | None, args):
    """The voxels, k-NN edges (int64) and descriptors of one tile, the xyz columns at
    spatial scale 1."""
    provider = _provider(args)
    cfg, threads = args.config, args.threads
    g = pipeline.voxelize(xyz, feats, voxel_size=args.voxel_size, threads=threads)
    g = pipeline.neighbours(g, args.k, provider=provider, config=cfg, threads=threads)
    g = pipeline.describe(g, spatial_scale=1.0, provider=provider, config=cfg, threads=threads)
    return g.replace(edges=g.edges.astype(np.int64))


def area_share(centroids: np.ndarray, mine: Any, config) -> float:
    """segment()'s scanned-area estimate of the area cells selected by ``mine`` (a function
    of the (M, 3) cell keys of the voxel centroids returning the mask of the cells counted
    here): the count of distinct cells x area_cell^2."""
    cells = pipeline.area_cell_keys(centroids, config)
    ac = config.area_cell
    return float(pipeline.count_distinct_cells(cells[mine(cells)])) * ac * ac
