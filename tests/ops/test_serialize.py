from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from reference import hilbert_ref, morton_ref, serialize_ref

ORDERS = ops.SERIALIZE_ORDERS


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("depth", [1, 3, 10, 16, 21])
def test_matches_bit_loop_reference(rng, order, depth):
    coords = rng.integers(0, 1 << depth, (300, 3))
    codes = ops.serialize(coords, order, depth=depth)
    assert codes.dtype == np.int64 and codes.shape == (300,)
    np.testing.assert_array_equal(codes, serialize_ref(coords, order, depth))
    assert codes.min() >= 0 and codes.max() < (1 << (3 * depth))


def test_known_values():
    assert (
        morton_ref(1, 0, 0, 1) == 4 and morton_ref(0, 1, 0, 1) == 2 and morton_ref(0, 0, 1, 1) == 1
    )
    c = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(ops.serialize(c, "z", depth=1), [4, 2, 1, 7])
    np.testing.assert_array_equal(ops.serialize(c, "z-trans", depth=1), [2, 4, 1, 7])
    # trans orders are the plain orders of the (y, x, z) cell
    rng = np.random.default_rng(0)
    c = rng.integers(0, 1000, (500, 3))
    for o in ("z", "hilbert"):
        np.testing.assert_array_equal(
            ops.serialize(c, o + "-trans"), ops.serialize(c[:, [1, 0, 2]], o)
        )


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_hilbert_walks_adjacent_cells(depth):
    side = 1 << depth
    cells = np.array(list(itertools.product(range(side), repeat=3)), dtype=np.int64)
    for order in ("hilbert", "hilbert-trans"):
        codes = ops.serialize(cells, order, depth=depth)
        # a bijection onto 0 .. 8^depth - 1
        np.testing.assert_array_equal(np.sort(codes), np.arange(side**3))
        path = cells[np.argsort(codes)]
        steps = np.abs(np.diff(path, axis=0))
        assert (steps.sum(axis=1) == 1).all(), "consecutive Hilbert cells must be face neighbours"
        assert tuple(path[0]) == (0, 0, 0)
    # the Z curve is a bijection too but jumps
    z = ops.serialize(cells, "z", depth=depth)
    np.testing.assert_array_equal(np.sort(z), np.arange(side**3))


def test_hilbert_reference_matches_at_depth(rng):
    coords = rng.integers(0, 1 << 12, (50, 3))
    for x, y, z in coords:
        assert ops.serialize(np.array([[x, y, z]]), "hilbert", depth=12)[0] == hilbert_ref(
            int(x), int(y), int(z), 12
        )


def test_batch_in_high_bits(rng):
    coords = rng.integers(0, 64, (1000, 3))
    batch = rng.integers(0, 5, 1000)
    for order in ORDERS:
        codes = ops.serialize(coords, order, batch=batch, depth=6)
        np.testing.assert_array_equal(codes >> 18, batch)
        np.testing.assert_array_equal(
            codes & ((1 << 18) - 1), ops.serialize(coords, order, depth=6)
        )
        np.testing.assert_array_equal(codes, serialize_ref(coords, order, 6, batch))
        # sorting groups by batch
        assert (np.diff(batch[np.argsort(codes, kind="stable")]) >= 0).all()
    # depth 16 leaves 15 bits of batch
    big = ops.serialize(coords, "z", batch=np.full(1000, (1 << 15) - 1), depth=16)
    assert big.min() > 0 and big.max() < 2**63 - 1


def test_default_depth():
    c = np.array([[0, 0, 0], [5, 1, 2]])
    np.testing.assert_array_equal(ops.serialize(c, "hilbert"), ops.serialize(c, "hilbert", depth=3))
    c = np.array([[0, 0, 8]])
    np.testing.assert_array_equal(ops.serialize(c, "z"), ops.serialize(c, "z", depth=4))
    np.testing.assert_array_equal(ops.serialize(np.zeros((2, 3), int), "z"), [0, 0])


def test_degenerate_and_array_kinds(rng):
    for order in ORDERS:
        out = ops.serialize(np.zeros((0, 3), np.int32), order)
        assert out.shape == (0,) and out.dtype == np.int64
    one = ops.serialize(np.array([[3, 4, 5]], np.int32), "hilbert")
    assert one.shape == (1,)
    base = rng.integers(0, 500, (2000, 6))
    ref = serialize_ref(base[:, ::2], "hilbert", 9)
    np.testing.assert_array_equal(ops.serialize(base[:, ::2], "hilbert"), ref)
    np.testing.assert_array_equal(ops.serialize(np.asfortranarray(base[:, ::2]), "hilbert"), ref)
    np.testing.assert_array_equal(ops.serialize(base[:, ::2].astype(np.int32), "hilbert"), ref)
    np.testing.assert_array_equal(ops.serialize(base[:, ::2].astype(np.uint16), "hilbert"), ref)
    torch = pytest.importorskip("torch")
    np.testing.assert_array_equal(
        ops.serialize(torch.from_numpy(base[:, ::2].copy()), "hilbert"), ref
    )


def test_thread_invariance(rng):
    coords = rng.integers(0, 1 << 16, (300000, 3))
    batch = rng.integers(0, 8, 300000)
    for order in ORDERS:
        a = ops.serialize(coords, order, batch=batch, threads=1)
        b = ops.serialize(coords, order, batch=batch, threads=2)
        c = ops.serialize(coords, order, batch=batch, threads=5)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


@given(
    hnp.arrays(
        np.int64, st.tuples(st.integers(1, 80), st.just(3)), elements=st.integers(0, 2**10 - 1)
    ),
    st.sampled_from(ORDERS),
    st.integers(10, 21),
)
def test_property_distinct_for_distinct_cells(coords, order, depth):
    codes = ops.serialize(coords, order, depth=depth)
    n_cells = len(np.unique(coords, axis=0))
    assert len(np.unique(codes)) == n_cells
    np.testing.assert_array_equal(codes, serialize_ref(coords, order, depth))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(grid_coords=np.zeros((4, 2), int)), "grid_coords.*shape"),
        (dict(grid_coords=np.zeros(4, int)), "grid_coords"),
        (dict(grid_coords=np.array([[0.5, 0, 0]])), "grid_coords.*integer"),
        (dict(grid_coords=np.array([[np.nan, 0, 0]])), "grid_coords"),
        (dict(grid_coords=np.array([[-1, 0, 0]])), "grid_coords.*>= 0"),
        (dict(grid_coords=np.array([[8, 0, 0]]), depth=3), "grid_coords.*2\\*\\*depth"),
        (dict(grid_coords=np.array([[1 << 21, 0, 0]])), "grid_coords"),
        (dict(grid_coords=np.zeros((2, 3), int), order="peano"), "order"),
        (dict(grid_coords=np.zeros((2, 3), int), depth=0), "depth"),
        (dict(grid_coords=np.zeros((2, 3), int), depth=22), "depth"),
        (dict(grid_coords=np.zeros((2, 3), int), depth=2.0), "depth"),
        (dict(grid_coords=np.zeros((2, 3), int), batch=[0]), "batch.*length"),
        (dict(grid_coords=np.zeros((2, 3), int), batch=[0, -1]), "batch.*>= 0"),
        (dict(grid_coords=np.zeros((2, 3), int), batch=[0, 1 << 16], depth=16), "batch.*bits"),
        (dict(grid_coords=np.zeros((2, 3), int), threads=-2), "threads"),
    ],
)
def test_bad_input(kwargs, match):
    kwargs = dict(kwargs)
    coords = kwargs.pop("grid_coords")
    order = kwargs.pop("order", "z")
    with pytest.raises(InputError, match=match):
        ops.serialize(coords, order, **kwargs)
