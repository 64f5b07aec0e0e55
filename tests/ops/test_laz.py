"""ops.encode_byte_layers (the LASzip BYTE14 v3 layers of new extra bytes) against the plain
Python FastAC reference, on degenerate inputs too, and the same bytes for any thread count."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from reference import laz_byte_layer_ref


def _ref_layers(values, starts, contexts=None):
    data, sizes = [], []
    for c in range(len(starts) - 1):
        s, e = starts[c], starts[c + 1]
        row = []
        for j in range(values.shape[1]):
            layer = laz_byte_layer_ref(values[s:e, j], None if contexts is None else contexts[s:e])
            data.append(layer)
            row.append(len(layer))
        sizes.append(row)
    return b"".join(data), np.array(sizes, np.uint32).reshape(len(starts) - 1, values.shape[1])


def _check(values, starts, contexts=None, threads=1):
    data, sizes = ops.encode_byte_layers(values, starts, contexts=contexts, threads=threads)
    ref_data, ref_sizes = _ref_layers(values, starts, contexts)
    np.testing.assert_array_equal(sizes, ref_sizes)
    assert data.tobytes() == ref_data
    return data, sizes


def test_random_bytes_several_chunks(rng):
    values = rng.integers(0, 256, (3000, 4)).astype(np.uint8)
    values[:, 3] = 7  # a constant byte: empty layers
    data, sizes = _check(values, [0, 1000, 1001, 2500, 3000])
    assert (sizes[:, 3] == 0).all() and (sizes[[0, 2, 3], :3] > 0).all()
    assert (sizes[1] == 0).all()  # a one-point chunk: its point is stored raw


def test_long_chunk_halves_the_counts(rng):
    """Enough symbols for the model's counts to be halved (total above 2**15) many times, and
    the last symbol (255, the product-free branch) often."""
    v = rng.choice(np.array([0, 1, 255, 128], np.uint8), size=(60000, 1), p=[0.4, 0.3, 0.2, 0.1])
    _check(np.cumsum(v, axis=0, dtype=np.uint8), [0, 60000])


def test_superpoint_like_ids(rng):
    ids = np.sort(rng.integers(0, 40000, 20000)).astype("<u4")
    values = ids.view(np.uint8).reshape(-1, 4)
    _, sizes = _check(values, [0, 7000, 20000])
    assert (sizes[:, 3] == 0).all()  # ids below 2**24: the top byte never changes


def test_contexts(rng):
    values = rng.integers(0, 256, (2000, 2)).astype(np.uint8)
    ctx = rng.integers(0, 4, 2000).astype(np.uint8)
    _check(values, [0, 900, 2000], ctx)
    ctx = np.repeat(np.array([2, 0, 2, 3, 1, 0], np.uint8), [300, 300, 400, 300, 400, 300])
    _check(values, [0, 2000], ctx)


@pytest.mark.parametrize("threads", [2, 3, 7])
def test_same_bytes_for_any_thread_count(rng, threads):
    values = rng.integers(0, 256, (5000, 3)).astype(np.uint8)
    starts = [0, 10, 11, 2000, 4999, 5000]
    a = ops.encode_byte_layers(values, starts, threads=1)
    b = ops.encode_byte_layers(values, starts, threads=threads)
    assert a[0].tobytes() == b[0].tobytes()
    np.testing.assert_array_equal(a[1], b[1])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 255), min_size=1, max_size=400),
    st.lists(st.integers(1, 50), min_size=0, max_size=6),
    st.one_of(st.none(), st.integers(0, 3)),
    st.booleans(),
)
def test_degenerate_inputs(vals, cuts, ctx_seed, duplicate):
    """One point, one-point chunks, runs of duplicates, every byte constant, a context per point."""
    v = np.array(vals, np.uint8)
    if duplicate:
        v = np.repeat(v, 3)
    values = np.stack([v, v[::-1], np.zeros_like(v)], 1)
    n = len(values)
    starts = sorted({0, n, *[min(n, c) for c in np.cumsum(cuts)]})
    ctx = None
    if ctx_seed is not None:
        ctx = ((np.arange(n) * (ctx_seed + 1)) // 5 % 4).astype(np.uint8)
    _check(values, starts, ctx)


def test_bad_input_is_named():
    v = np.zeros((10, 2), np.uint8)
    with pytest.raises(InputError, match="values"):
        ops.encode_byte_layers(v.astype(np.int32), [0, 10])
    with pytest.raises(InputError, match="chunk_starts"):
        ops.encode_byte_layers(v, [0, 5])
    with pytest.raises(InputError, match="chunk_starts"):
        ops.encode_byte_layers(v, [0, 5, 5, 10])
    with pytest.raises(InputError, match="contexts"):
        ops.encode_byte_layers(v, [0, 10], contexts=np.full(10, 4, np.uint8))
    with pytest.raises(InputError, match="contexts"):
        ops.encode_byte_layers(v, [0, 10], contexts=np.zeros(9, np.uint8))
    data, sizes = ops.encode_byte_layers(np.zeros((0, 2), np.uint8), [0])
    assert data.size == 0 and sizes.shape == (0, 2)
