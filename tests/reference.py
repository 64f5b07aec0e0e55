"""Plain numpy/scipy reference implementations that the native kernels are tested against.

Each is written for clarity, not speed, and follows the documented semantics of the
kernel it checks.
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------- voxel


def voxelize_ref(xyz: np.ndarray, size: float, origin=None):
    """np.floor + np.unique(axis=0). Returns (inverse, coords, counts, means, origin)."""
    x = np.asarray(xyz, dtype=np.float64)
    if origin is None:
        base = np.floor(x.min(axis=0) / size) if len(x) else np.zeros(3)
        cells = np.floor(x / size) - base
        origin = base * size
    else:
        origin = np.asarray(origin, dtype=np.float64)
        cells = np.floor((x - origin) / size)
    cells = cells.astype(np.int64)
    coords, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    means = np.zeros((len(coords), 3))
    np.add.at(means, inverse, x)
    means /= np.maximum(counts, 1)[:, None]
    return inverse, coords, counts, means, origin


def voxel_majority_ref(labels: np.ndarray, inverse: np.ndarray, m: int) -> np.ndarray:
    out = np.full(m, -1, dtype=np.int64)
    for v in range(m):
        lab = labels[(inverse == v) & (labels >= 0)]
        if len(lab):
            vals, cnt = np.unique(lab, return_counts=True)
            out[v] = vals[np.argmax(cnt)]
    return out


# ---------------------------------------------------------------- neighbors


# ---------------------------------------------------------------- bev


# ---------------------------------------------------------------- regions


# ---------------------------------------------------------------- cluster


# ---------------------------------------------------------------- serialize


# ---------------------------------------------------------------- features


# ---------------------------------------------------------------- metrics
