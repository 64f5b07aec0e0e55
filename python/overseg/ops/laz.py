"""LAZ extra-byte layers (``cpp/bindings/laz.cpp``): the compressed layers of new extra
bytes of a LAZ 1.4 file, so that adding fields copies every existing layer verbatim."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import as_array, check_threads, describe
from .common import call

__all__ = ["encode_byte_layers"]


def encode_byte_layers(
    values: Any,
    chunk_starts: Any,
    *,
    contexts: Optional[Any] = None,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """LASzip BYTE14 v3 layers of new extra bytes, chunk by chunk.

    Parameters
    ----------
    values : (N, M) uint8 array
        The M new bytes of every point, in file order.
    chunk_starts : (C + 1,) integer array
        Point offsets of the file's chunks: 0, ..., N, strictly increasing.
    contexts : (N,) uint8 array, optional
        Scanner channel (0..3) of every point, the context LASzip codes each point in;
        None: every point in channel 0.
    threads : int
        Worker threads (chunks are independent), 0 = all cores.

    Returns
    -------
    data : (B,) uint8
        Every layer, chunk by chunk and byte by byte within a chunk.
    sizes : (C, M) uint32
        Each layer's length in ``data``; 0 for a byte that never changes in its chunk
        (readers keep the chunk's first value, which is stored raw in the chunk).
    """
    vals = as_array(values, "values")
    if vals.ndim != 2 or vals.dtype != np.uint8:
        raise InputError(f"values: expected an (N, M) uint8 array, got {describe(vals)}")
    starts = as_array(chunk_starts, "chunk_starts")
    if starts.ndim != 1 or starts.dtype.kind not in "iu" or len(starts) < 1:
        raise InputError(f"chunk_starts: expected a 1-D integer array, got {describe(starts)}")
    ctx = None
    if contexts is not None:
        ctx = as_array(contexts, "contexts")
        if ctx.shape != (len(vals),) or ctx.dtype.kind not in "iu":
            raise InputError(
                f"contexts: expected one integer per row of values ({len(vals)}), "
                f"got {describe(ctx)}"
            )
        if len(ctx) and (ctx.min() < 0 or ctx.max() > 3):
            raise InputError("contexts: scanner channels must be 0..3")
        ctx = np.ascontiguousarray(ctx, np.uint8)
    data, sizes = call(
        _core.encode_byte_layers,
        np.ascontiguousarray(vals),
        ctx,
        np.ascontiguousarray(starts, np.int64),
        check_threads(threads),
    )
    return data, sizes
