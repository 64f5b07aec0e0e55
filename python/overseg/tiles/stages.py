"""The one place where tiles call the segmentation pipeline: pass 1 and 2 segment a tile or
window, pass 3 takes the voxel graph with descriptors of a tile and the pipeline's spatial
scale. Everything else in the package goes through these functions."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .._pipeline import (
    DEFAULT_MODEL,
    choose_voxel_size,
    resolve_model,
    segment,
    spatial_scale,
    surface_area,
    voxel_descriptors,
)
from .._pipeline import _robust_center_spread as robust_center_spread  # noqa: PLC2701
from ..config import DEFAULT_CONFIG

__all__ = [
    "DEFAULT_MODEL",
    "choose_voxel_size",
    "default_model_missing",
    "config_of",
    "cluster",
    "voxel_graph",
    "occupied_area",
    "robust_center_spread",
    "spatial_scale",
]


def default_model_missing(model: Any, *, caller: str, stacklevel: int) -> bool:
    """True when ``model`` is "default" and the bundled model is unavailable (warns once)."""
    return (
        isinstance(model, str)
        and model == "default"
        and resolve_model(model, caller=caller, stacklevel=stacklevel) is None
    )


def config_of(args) -> Any:
    """The SegmentConfig of a task's :class:`~overseg.tiles.records.SegmentArgs`."""
    return args.config or DEFAULT_CONFIG


def cluster(
    xyz: np.ndarray, feats: np.ndarray | None, n_superpoints: int | None, args
) -> np.ndarray:
    """Superpoint labels of the points of one tile or window."""
    with warnings.catch_warnings():
        # the fallback warning is issued once by the driver
        warnings.simplefilter("ignore", RuntimeWarning)
        return segment(
            xyz,
            n_superpoints,
            features=feats,
            voxel_size=args.voxel_size,
            model=args.model,
            threads=args.threads,
            k=args.k,
            resolution=args.resolution,
            regularization=args.regularization,
            config=args.config,
        )


def voxel_graph(xyz: np.ndarray, feats: np.ndarray | None, args):
    """The voxels, k-NN edges and descriptors of one tile (what the clustering would see)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return voxel_descriptors(
            xyz,
            feats,
            voxel_size=args.voxel_size,
            model=args.model,
            k=args.k,
            config=config_of(args),
            threads=args.threads,
        )


def occupied_area(voxel_xyz: np.ndarray, config) -> float:
    """Scanned surface area of these voxel centroids (segment()'s area estimate)."""
    return surface_area(voxel_xyz, config=config, threads=1)
