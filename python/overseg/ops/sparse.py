"""Sparse-convolution kernel maps, strided pooling maps and the submanifold convolution
(``cpp/bindings/sparse.cpp``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import as_array, check_count, check_threads, describe
from .common import as_batch, as_grid_coords, call

__all__ = [
    "kernel_map",
    "kernel_offsets",
    "downsample_map",
    "submconv",
]


def kernel_offsets(kernel_size: int = 3, dilation: int = 1) -> np.ndarray:
    """(kernel_size**3, 3) int64 offsets in the column order of :func:`kernel_map`.

    Lexicographic in (dx, dy, dz), each in ``-r..r`` (``r = kernel_size // 2``) times
    ``dilation``; the centre (self) offset is column ``kernel_size**3 // 2``.
    """
    k = check_count(kernel_size, "kernel_size")
    d = check_count(dilation, "dilation")
    r = k // 2
    g = np.arange(-r, r + 1, dtype=np.int64) * d
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def kernel_map(
    grid_coords: Any,
    *,
    batch: Any = None,
    kernel_size: int = 3,
    dilation: int = 1,
    threads: int = 0,
) -> np.ndarray:
    """Submanifold sparse-convolution neighbour map of occupied grid cells.

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
        Occupied cells (any sign). Cells should be unique per batch; a duplicated cell
        maps to its smallest row index.
    batch : (N,) integer array >= 0, optional
        Sample index; cells of different samples are never neighbours.
    kernel_size : int
        Odd, 1..15. ``kernel_size**3`` offsets.
    dilation : int
        Spacing of the kernel taps, >= 1.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    (N, kernel_size**3) int64
        Column ``k`` holds the row index of the cell at ``grid_coords[i] +
        kernel_offsets(kernel_size, dilation)[k]`` (same batch), -1 where no cell is there.
        Built with a parallel open-addressing hash table; identical for any thread count.
    """
    coords = as_grid_coords(grid_coords)
    bat = as_batch(batch, len(coords))
    k = check_count(kernel_size, "kernel_size")
    if k % 2 == 0 or k > 15:
        raise InputError(f"kernel_size: expected an odd integer in 1..15, got {kernel_size!r}")
    d = check_count(dilation, "dilation")
    threads = check_threads(threads)
    return call(_core.kernel_map, coords, bat, int(k), int(d), threads)


def downsample_map(
    grid_coords: Any,
    stride: int = 2,
    *,
    batch: Any = None,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parent cells for strided pooling: ``floor(grid_coords / stride)``.

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
    stride : int
        Pooling factor, >= 1.
    batch : (N,) integer array >= 0, optional
    threads : int

    Returns
    -------
    parent : (N,) int64
        Parent id of each cell, 0..P-1.
    parent_coords : (P, 3) int64
        Unique parent cells (floor division, so negative coordinates pool correctly),
        sorted lexicographically by (batch, x, y, z).
    parent_batch : (P,) int64
        Batch index of each parent (zeros without ``batch``).
    """
    coords = as_grid_coords(grid_coords)
    bat = as_batch(batch, len(coords))
    s = check_count(stride, "stride")
    threads = check_threads(threads)
    if len(coords) >= 2**32 - 1:
        raise InputError(f"grid_coords: at most 2**32 - 2 cells supported, got {len(coords)}")
    return tuple(call(_core.downsample_map, coords, bat, int(s), threads))


def submconv(features: Any, kernel_map: Any, weight: Any, *, threads: int = 0) -> np.ndarray:
    """Submanifold sparse convolution on a neighbour map, gathering only present neighbours.

    ``out[i] = sum_k features[kernel_map[i, k]] @ weight[k]`` over the columns ``k`` whose
    entry is in ``[0, N)``; any other entry (the -1 of :func:`kernel_map`, or N as a
    padding row) is an absent neighbour and contributes nothing.

    Parameters
    ----------
    features : (N, C_in) float32 array or CPU tensor
    kernel_map : (M, K) integer array or CPU tensor (e.g. :func:`kernel_map`, M = N)
    weight : (K, C_in, C_out) float32 array or CPU tensor
    threads : int
        Worker threads, 0 = all cores. The result is identical for any thread count.

    Returns
    -------
    (M, C_out) float32
        Sums in float32, per row over the offsets in column order, then the input
        channels (no gathered copy; cost O(present pairs * C_in * C_out)).
    """
    arrays = {n: as_array(a, n) for n, a in (("features", features), ("kernel_map", kernel_map),
                                             ("weight", weight))}  # fmt: skip
    for name, arr in arrays.items():
        if arr.dtype.kind not in "biuf":
            raise InputError(f"{name}: expected a numeric array, got {describe(arr)}")
    x = np.ascontiguousarray(arrays["features"], dtype=np.float32)
    km = np.ascontiguousarray(arrays["kernel_map"], dtype=np.int64)
    w = np.ascontiguousarray(arrays["weight"], dtype=np.float32)
    if x.ndim != 2 or km.ndim != 2 or w.ndim != 3:
        raise InputError(
            f"submconv: expected features (N, C_in), kernel_map (M, K), weight (K, C_in, C_out); "
            f"got shapes {x.shape}, {km.shape}, {w.shape}"
        )
    if w.shape[0] != km.shape[1] or w.shape[1] != x.shape[1]:
        raise InputError(
            f"submconv: weight shape {w.shape} does not match kernel_map columns {km.shape[1]} "
            f"and feature channels {x.shape[1]}"
        )
    return call(_core.submconv_f32, x, km, w, check_threads(threads))
