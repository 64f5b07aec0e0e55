"""The neighbourhood averages behind the hybrid encoder's inputs
(``cpp/bindings/hybrid_rounds.cpp``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import as_array, as_points, check_positive, check_threads, describe
from .common import call, index_table

__all__ = ["hybrid_rounds"]

_NO_S1 = np.zeros((0, 4), dtype=np.float32)


def _float32_rows(x: Any, name: str, n: int, min_cols: int) -> np.ndarray:
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] < min_cols:
        raise InputError(f"{name}: expected shape ({n}, {min_cols}), got {describe(arr)}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"{name}: expected a float array, got {describe(arr)}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def hybrid_rounds(
    eigen: Any,
    xyz: Any,
    neighbors: Any,
    *,
    z_mean: float,
    voxel_size: float,
    eigen_s1: Any = None,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Three rounds of neighbourhood averaging of ``[eigen, zc, zc^2]``, ``zc = z - z_mean``.

    Each round is :func:`overseg.ops.smooth_rows`' ``out[i] = (v[i] + sum of v[j] over the
    valid neighbours j) / (valid + 1)`` with the same float32 arithmetic, so round 1 and
    round 3 equal ``smooth_rows(rows, 1)`` and ``smooth_rows(smooth_rows(rows, 1), 2)``
    bit for bit (``rows`` = the (N, 6) float32 array ``[eigen, zc, zc * zc]``).

    Parameters
    ----------
    eigen : (N, 4) float array: linearity, planarity, scattering, verticality.
    xyz : (N, 3) float32 voxel centroids (only z is read).
    neighbors : (N, k) integer array, values in [-1, N).
    z_mean : float32 value subtracted from z.
    voxel_size : the unit of the height steps (``inv_voxel = float32(1 / voxel_size)``).
    eigen_s1 : optional (N, 4) float array, ``smooth_rows(eigen, neighbors, 1)`` already
        computed (e.g. geometric mode's smoothed columns; a column view is read in place when
        it is a float32 C-contiguous block's columns): round 1 then averages only zc, zc^2.
    threads : int

    Returns
    -------
    eigen_s1 : (N, 4) float32
        The eigen-features after 1 round (``eigen_s1`` itself when it was given).
    eigen_s3 : (N, 4) float32
        The eigen-features after 3 rounds.
    steps : (4, N) float32
        Rows ``2 r``, ``2 r + 1`` for the scales r = 0 (1 round), 1 (3 rounds):
        ``((zc - mean_z) * inv_voxel) / 4`` and ``sqrt(max(mean_z2 - mean_z^2, 0)) *
        inv_voxel``, with ``mean_z``, ``mean_z2`` the averages of zc, zc^2 at that scale.
    """
    pts = as_points(xyz, "xyz")
    if pts.dtype != np.float32:
        raise InputError(f"xyz: expected float32 coordinates, got {describe(pts)}")
    n = len(pts)
    eig = _float32_rows(eigen, "eigen", n, 4)[:, :4]
    eig = np.ascontiguousarray(eig)
    idx = index_table(neighbors, "neighbors", n, n)
    threads = check_threads(threads)
    inv_v = float(np.float32(1.0 / check_positive(voxel_size, "voxel_size")))
    zm = float(np.float32(z_mean))
    s1, col = _NO_S1, -1
    if eigen_s1 is not None:
        s1, col = _s1_block(eigen_s1, n)
    fn = _core.hybrid_rounds_i32 if idx.dtype == np.int32 else _core.hybrid_rounds
    e1, e3, steps = call(fn, eig, s1, col, pts, zm, inv_v, idx, threads)
    if col >= 0:
        e1 = s1[:, col : col + 4]
    return e1, e3, steps


def _s1_block(eigen_s1: Any, n: int) -> tuple[np.ndarray, int]:
    """(C-contiguous float32 block, first column) holding ``eigen_s1`` without a copy when it
    is 4 columns of such a block, else a (N, 4) copy and 0."""
    arr = as_array(eigen_s1, "eigen_s1")
    if arr.ndim != 2 or arr.shape != (n, 4):
        raise InputError(f"eigen_s1: expected shape ({n}, 4), got {describe(arr)}")
    base: Optional[np.ndarray] = arr.base if isinstance(arr.base, np.ndarray) else None
    if (
        base is not None
        and arr.dtype == np.float32
        and base.dtype == np.float32
        and base.ndim == 2
        and base.shape[0] == n
        and base.flags.c_contiguous
        and arr.strides == base.strides
    ):
        offset = (arr.__array_interface__["data"][0] - base.__array_interface__["data"][0]) // 4
        if 0 <= offset <= base.shape[1] - 4:
            return base, int(offset)
    return _float32_rows(arr, "eigen_s1", n, 4), 0
