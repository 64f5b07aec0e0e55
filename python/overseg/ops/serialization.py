"""Space-filling-curve serialization of grid cells (PointTransformerV3)
(``cpp/bindings/serialize.cpp``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    check_count,
    check_threads,
)
from .common import as_batch, as_grid_coords, call

__all__ = [
    "SERIALIZE_ORDERS",
    "serialize",
]


SERIALIZE_ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")
_MAX_DEPTH = 21


def serialize(
    grid_coords: Any,
    order: str = "z",
    *,
    batch: Any = None,
    depth: Optional[int] = None,
    threads: int = 0,
) -> np.ndarray:
    """Space-filling-curve codes of integer grid cells (PointTransformerV3 serialization).

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
        Non-negative cell coordinates (e.g. ``VoxelGrid.coords``), each ``< 2**depth``.
    order : {"z", "z-trans", "hilbert", "hilbert-trans"}
        ``"z"``: Morton code, bits of (x, y, z) interleaved with x most significant in each
        3-bit group. ``"hilbert"``: 3-D Hilbert index (Skilling's transpose algorithm), so
        consecutive codes are face-adjacent cells. The ``-trans`` variants encode the
        permuted cell (y, x, z), as PTv3 does, giving a second, differently oriented curve.
    batch : (N,) integer array, optional
        Sample index >= 0 of each cell, stored in the bits above the ``3 * depth`` curve
        bits, so sorting the codes groups cells by sample first.
    depth : int, optional
        Bits per axis, 1..21. Default: the smallest depth with ``max(grid_coords) <
        2**depth`` (PTv3 computes it the same way from the batch's largest coordinate). The
        code uses ``3 * depth`` bits plus the bits of the largest batch index, at most 63.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    (N,) int64
        Codes in ``[0, 2**63)``: distinct for distinct cells of the same batch, so
        ``np.argsort(codes)`` is the serialization order and its inverse the
        deserialization.
    """
    if order not in SERIALIZE_ORDERS:
        raise InputError(f"order: expected one of {SERIALIZE_ORDERS}, got {order!r}")
    coords = as_grid_coords(grid_coords)
    n = len(coords)
    bat = as_batch(batch, n)
    threads = check_threads(threads)
    if n and coords.min() < 0:
        raise InputError(f"grid_coords: expected values >= 0, found {int(coords.min())}")
    cmax = int(coords.max()) if n else 0
    if depth is None:
        depth = max(1, cmax.bit_length())
        if depth > _MAX_DEPTH:
            raise InputError(
                f"grid_coords: expected values < 2**{_MAX_DEPTH} (63-bit codes), found {cmax}"
            )
    else:
        depth = check_count(depth, "depth", maximum=_MAX_DEPTH)
        if cmax >= (1 << depth):
            raise InputError(
                f"grid_coords: expected values < 2**depth = {1 << depth}, found {cmax}"
            )
    if bat is not None and n:
        bits = int(bat.max()).bit_length()
        if 3 * depth + bits > 63:
            raise InputError(
                f"batch: largest index {int(bat.max())} needs {bits} bits, "
                f"but depth {depth} leaves "
                f"{63 - 3 * depth} of the 63 code bits"
            )
    return call(_core.serialize, coords, bat, SERIALIZE_ORDERS.index(order), depth, threads)
