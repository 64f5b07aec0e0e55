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


def morton_ref(x: int, y: int, z: int, depth: int) -> int:
    """Bit-loop Morton code: bit b of x, y, z -> bits 3b+2, 3b+1, 3b."""
    code = 0
    for b in range(depth):
        code |= ((x >> b) & 1) << (3 * b + 2)
        code |= ((y >> b) & 1) << (3 * b + 1)
        code |= ((z >> b) & 1) << (3 * b)
    return code


def hilbert_ref(x: int, y: int, z: int, depth: int) -> int:
    """Skilling's AxesToTranspose in plain Python, then the transpose bits read out MSB first."""
    X = [x, y, z]
    m = 1 << (depth - 1)
    q = m
    while q > 1:
        p = q - 1
        for i in range(3):
            if X[i] & q:
                X[0] ^= p
            else:
                t = (X[0] ^ X[i]) & p
                X[0] ^= t
                X[i] ^= t
        q >>= 1
    for i in range(1, 3):
        X[i] ^= X[i - 1]
    t = 0
    q = m
    while q > 1:
        if X[2] & q:
            t ^= q - 1
        q >>= 1
    X = [v ^ t for v in X]
    code = 0
    for b in range(depth - 1, -1, -1):
        for i in range(3):
            code = (code << 1) | ((X[i] >> b) & 1)
    return code


def serialize_ref(coords, order: str, depth: int, batch=None) -> np.ndarray:
    c = np.asarray(coords, dtype=np.int64)
    if order.endswith("-trans"):
        c = c[:, [1, 0, 2]]
    fn = hilbert_ref if order.startswith("hilbert") else morton_ref
    out = np.array([fn(int(a), int(b), int(d), depth) for a, b, d in c], dtype=np.int64).reshape(-1)
    if batch is not None:
        out = out | (np.asarray(batch, dtype=np.int64) << (3 * depth))
    return out


# ---------------------------------------------------------------- features


# ---------------------------------------------------------------- metrics
