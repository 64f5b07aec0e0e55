"""The voxel edge of :func:`overseg.segment`: :func:`choose_voxel_size`."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from ..config import DEFAULT_CONFIG, SegmentConfig
from ..providers import DescriptorProvider, check_config, resolve
from .inputs import split_points

__all__ = ["choose_voxel_size", "auto_voxel_size", "sample_occupancy", "provider_voxel_size"]


def sample_occupancy(sample: np.ndarray, p: float, size: float) -> float:
    """Point-weighted voxel occupancy sum(c^2)/N of the full cloud, from a Bernoulli(p) sample.

    E[sum c_s^2] = p^2 sum c^2 + p (1 - p) N, so (sum c_s^2 - (1 - p) m) / (p m) is unbiased
    (m = p N sampled points).
    """
    cells = np.floor(sample / size).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, c = np.unique(key, return_counts=True)
    m = len(sample)
    return max(1.0, (float((c.astype(np.float64) ** 2).sum()) - (1.0 - p) * m) / (p * m))


def auto_voxel_size(xyz: np.ndarray, config: SegmentConfig = DEFAULT_CONFIG) -> float:
    """choose_voxel_size of geometric mode on validated (N, 3) coordinates."""
    sizes = config.auto_voxel_sizes
    n = len(xyz)
    if n == 0:
        return sizes[-1]
    if n > config.auto_sample:
        # sorted, duplicate-free indices: a Bernoulli-like sample read in memory order
        # (np.sort + run starts: np.unique without counts is much slower)
        idx = np.sort(np.random.default_rng(0).integers(0, n, config.auto_sample))
        idx = idx[np.r_[True, idx[1:] != idx[:-1]]]
        sample = xyz[idx].astype(np.float64)
    else:
        sample = xyz.astype(np.float64)
    sample -= sample.min(axis=0)
    p = len(sample) / n
    for size in sorted(sizes, reverse=True)[:-1]:  # sparse scans stop at the first
        if sample_occupancy(sample, p, size) <= config.auto_occupancy:
            return size
    return sizes[0]


def provider_voxel_size(
    provider: DescriptorProvider, xyz: np.ndarray, config: SegmentConfig
) -> float:
    """The provider's own grid, or geometric mode's automatic edge on ``xyz``."""
    v = provider.voxel_size(config)
    return float(v) if v is not None else auto_voxel_size(xyz, config)


def choose_voxel_size(
    points: Any, *, model: Any = None, config: Optional[SegmentConfig] = None
) -> float:
    """Voxel edge (m) that ``segment(points, voxel_size=None)`` uses.

    Geometric mode (``model=None``): the largest of ``config.auto_voxel_sizes`` (0.1 ... 0.3
    m by default) whose point-weighted occupancy is at most ``config.auto_occupancy`` (the
    number of points sharing the voxel of an average point; the smallest size when none
    qualifies), estimated on a fixed-seed sample of ``config.auto_sample`` points: sparse
    airborne scans get coarse voxels, dense mobile or indoor scans fine ones. With a
    learned model: the model's own grid (``model.voxel_size``), so every graph node is one
    encoder voxel; geometric mode's choice for the hybrid encoder (it works on geometric
    mode's grid) and when the default model is not available (the fallback of
    :func:`segment`).
    """
    cfg = check_config(config)
    provider = resolve(model, caller="overseg.choose_voxel_size")
    v = provider.voxel_size(cfg)
    if v is not None:
        return float(v)
    return auto_voxel_size(split_points(points)[0], cfg)
