from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from reference import downsample_map_ref, kernel_map_ref


def unique_cells(rng, n, side, dims=3, low=0):
    return np.unique(rng.integers(low, low + side, (n, dims)), axis=0)


@pytest.mark.parametrize("kernel_size, dilation", [(1, 1), (3, 1), (3, 2), (5, 1)])
def test_kernel_map_matches_dict(rng, kernel_size, dilation):
    c = unique_cells(rng, 1500, 14)
    c = c[rng.permutation(len(c))]
    km = ops.kernel_map(c, kernel_size=kernel_size, dilation=dilation)
    assert km.shape == (len(c), kernel_size**3) and km.dtype == np.int64
    np.testing.assert_array_equal(km, kernel_map_ref(c, kernel_size=kernel_size, dilation=dilation))
    # the centre column is the cell itself
    np.testing.assert_array_equal(km[:, kernel_size**3 // 2], np.arange(len(c)))


def test_kernel_offsets_and_symmetry(rng):
    offs = ops.kernel_offsets(3)
    assert offs.shape == (27, 3) and tuple(offs[0]) == (-1, -1, -1) and tuple(offs[13]) == (0, 0, 0)
    assert tuple(offs[1]) == (-1, -1, 0) and tuple(offs[3]) == (-1, 0, -1)
    np.testing.assert_array_equal(ops.kernel_offsets(3, 2), offs * 2)
    c = unique_cells(rng, 800, 10)
    km = ops.kernel_map(c)
    # j is i's neighbour at offset k  <=>  i is j's neighbour at the mirrored offset 26 - k
    i, k = np.nonzero(km >= 0)
    j = km[i, k]
    np.testing.assert_array_equal(km[j, 26 - k], i)
    np.testing.assert_array_equal(c[j] - c[i], offs[k])


def test_kernel_map_batches_negative_and_duplicates(rng):
    c = unique_cells(rng, 600, 8, low=-4)
    batch = rng.integers(0, 3, len(c))
    c2 = np.concatenate([c, c[:50]])  # duplicates map to their first row
    b2 = np.concatenate([batch, batch[:50]])
    km = ops.kernel_map(c2, batch=b2)
    np.testing.assert_array_equal(km, kernel_map_ref(c2, b2))
    assert (km[len(c) :, 13] == np.arange(50)).all()
    # cells in different batches never neighbour each other
    i, k = np.nonzero(km >= 0)
    assert (b2[km[i, k]] == b2[i]).all()


def test_kernel_map_utm_scale_coords(rng):
    c = unique_cells(rng, 500, 12) + np.array([7_700_000, 62_770_000, 500])
    np.testing.assert_array_equal(ops.kernel_map(c), kernel_map_ref(c))


def test_kernel_map_degenerate_and_array_kinds(rng):
    assert ops.kernel_map(np.zeros((0, 3), int)).shape == (0, 27)
    assert ops.kernel_map(np.zeros((0, 3), int), kernel_size=5).shape == (0, 125)
    one = ops.kernel_map(np.array([[5, 5, 5]]))
    assert one.tolist() == [[-1] * 13 + [0] + [-1] * 13]
    base = unique_cells(rng, 400, 9)
    wide = np.repeat(base, 2, axis=1)[:, ::2]  # non-contiguous view
    ref = kernel_map_ref(base)
    np.testing.assert_array_equal(ops.kernel_map(wide), ref)
    np.testing.assert_array_equal(ops.kernel_map(np.asfortranarray(base)), ref)
    np.testing.assert_array_equal(ops.kernel_map(base.astype(np.int32)), ref)
    torch = pytest.importorskip("torch")
    np.testing.assert_array_equal(ops.kernel_map(torch.from_numpy(base.astype(np.int32))), ref)


def test_thread_invariance(rng):
    c = unique_cells(rng, 60000, 50)
    c = c[rng.permutation(len(c))]
    batch = rng.integers(0, 2, len(c))
    a = ops.kernel_map(c, batch=batch, threads=1)
    np.testing.assert_array_equal(a, ops.kernel_map(c, batch=batch, threads=2))
    np.testing.assert_array_equal(a, ops.kernel_map(c, batch=batch, threads=5))
    d1 = ops.downsample_map(c, 2, batch=batch, threads=1)
    d2 = ops.downsample_map(c, 2, batch=batch, threads=3)
    for x, y in zip(d1, d2):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("stride", [1, 2, 3, 4])
def test_downsample_map_matches_unique(rng, stride):
    c = unique_cells(rng, 2000, 20, low=-10)
    c = c[rng.permutation(len(c))]
    batch = rng.integers(0, 3, len(c))
    for b in (None, batch):
        parent, pc, pb = ops.downsample_map(c, stride, batch=b)
        rp, rpc, rpb = downsample_map_ref(c, stride, b)
        np.testing.assert_array_equal(parent, rp)
        np.testing.assert_array_equal(pc, rpc)
        np.testing.assert_array_equal(pb, rpb)
        np.testing.assert_array_equal(pc[parent], np.floor_divide(c, stride))


def test_downsample_map_degenerate():
    parent, pc, pb = ops.downsample_map(np.zeros((0, 3), int))
    assert parent.shape == (0,) and pc.shape == (0, 3) and pb.shape == (0,)
    parent, pc, pb = ops.downsample_map(
        np.array([[-1, -1, -1], [0, 0, 0], [1, 1, 1], [-2, -2, -2]])
    )
    assert parent.tolist() == [0, 1, 1, 0] and pc.tolist() == [[-1, -1, -1], [0, 0, 0]]


@given(
    hnp.arrays(np.int64, st.tuples(st.integers(1, 60), st.just(3)), elements=st.integers(-3, 3)),
    st.sampled_from([1, 3]),
    st.integers(1, 2),
    st.booleans(),
)
def test_property_matches_reference(coords, kernel_size, dilation, batched):
    batch = (np.abs(coords[:, 0]) % 2) if batched else None
    km = ops.kernel_map(coords, batch=batch, kernel_size=kernel_size, dilation=dilation, threads=2)
    np.testing.assert_array_equal(km, kernel_map_ref(coords, batch, kernel_size, dilation))
    for got, want in zip(
        ops.downsample_map(coords, 2, batch=batch), downsample_map_ref(coords, 2, batch)
    ):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(grid_coords=np.zeros((4, 2), int)), "grid_coords.*shape"),
        (dict(grid_coords=np.array([[0.5, 0, 0]])), "grid_coords.*integer"),
        (dict(grid_coords=np.array([[np.inf, 0, 0]])), "grid_coords"),
        (dict(grid_coords=np.zeros((2, 3), int), kernel_size=2), "kernel_size"),
        (dict(grid_coords=np.zeros((2, 3), int), kernel_size=0), "kernel_size"),
        (dict(grid_coords=np.zeros((2, 3), int), kernel_size=17), "kernel_size"),
        (dict(grid_coords=np.zeros((2, 3), int), dilation=0), "dilation"),
        (dict(grid_coords=np.zeros((2, 3), int), batch=[0, 1, 2]), "batch.*length"),
        (dict(grid_coords=np.zeros((2, 3), int), batch=[0, -1]), "batch.*>= 0"),
        (dict(grid_coords=np.array([[0, 0, 0], [2**40, 2**40, 0]])), "grid_coords.*63"),
        (dict(grid_coords=np.zeros((2, 3), int), threads=-1), "threads"),
    ],
)
def test_bad_input(kwargs, match):
    kwargs = dict(kwargs)
    coords = kwargs.pop("grid_coords")
    with pytest.raises(InputError, match=match):
        ops.kernel_map(coords, **kwargs)


def test_downsample_bad_input():
    with pytest.raises(InputError, match="stride"):
        ops.downsample_map(np.zeros((2, 3), int), 0)
    with pytest.raises(InputError, match="stride"):
        ops.downsample_map(np.zeros((2, 3), int), 1.5)
    with pytest.raises(InputError, match="batch"):
        ops.downsample_map(np.zeros((2, 3), int), 2, batch=[0])
    with pytest.raises(InputError, match="grid_coords"):
        ops.downsample_map(np.zeros((2, 4), int), 2)


def submconv_loop_ref(x, km, w):
    """out[i] = sum over present k of x[km[i, k]] @ w[k], as a plain float64 loop."""
    out = np.zeros((len(km), w.shape[2]))
    for i in range(len(km)):
        for k in range(km.shape[1]):
            j = km[i, k]
            if 0 <= j < len(x):
                out[i] += x[j].astype(np.float64) @ w[k].astype(np.float64)
    return out


@pytest.mark.parametrize("cin, cout", [(3, 5), (5, 16), (16, 16), (8, 32), (4, 64), (2, 1)])
def test_submconv_matches_loop(rng, cin, cout):
    c = unique_cells(rng, 150, 6)
    km = ops.kernel_map(c)
    x = rng.standard_normal((len(c), cin)).astype(np.float32)
    w = rng.standard_normal((27, cin, cout)).astype(np.float32)
    ref = submconv_loop_ref(x, km, w)
    got = ops.submconv(x, km, w)
    assert got.shape == (len(c), cout) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    # "absent" may be -1 or any index >= N (the padding-row convention of the model)
    np.testing.assert_array_equal(ops.submconv(x, np.where(km < 0, len(c), km), w), got)
    np.testing.assert_array_equal(ops.submconv(x, np.where(km < 0, 10**9, km), w), got)


def test_submconv_threads_rectangular_and_torch(rng):
    c = unique_cells(rng, 30000, 40)
    km = ops.kernel_map(c)
    x = rng.standard_normal((len(c), 16)).astype(np.float32)
    w = rng.standard_normal((27, 16, 32)).astype(np.float32)
    a = ops.submconv(x, km, w, threads=1)
    np.testing.assert_array_equal(a, ops.submconv(x, km, w, threads=2))
    np.testing.assert_array_equal(a, ops.submconv(x, km, w, threads=7))
    # a map with fewer output rows than inputs and fewer columns than 27
    sub = km[::3, 9:18]
    np.testing.assert_allclose(
        ops.submconv(x, sub, w[9:18]), submconv_loop_ref(x, sub, w[9:18]), rtol=1e-4, atol=1e-4
    )
    torch = pytest.importorskip("torch")
    t = ops.submconv(torch.from_numpy(x), torch.from_numpy(km), torch.from_numpy(w))
    np.testing.assert_array_equal(t, a)
    assert ops.submconv(
        np.zeros((0, 4), np.float32), np.zeros((0, 27), np.int64), np.zeros((27, 4, 3), np.float32)
    ).shape == (0, 3)


def test_submconv_bad_input():
    x = np.zeros((4, 3), np.float32)
    km = np.zeros((4, 27), np.int64)
    with pytest.raises(InputError, match="weight shape"):
        ops.submconv(x, km, np.zeros((27, 2, 5), np.float32))
    with pytest.raises(InputError, match="weight shape"):
        ops.submconv(x, km[:, :8], np.zeros((27, 3, 5), np.float32))
    with pytest.raises(InputError, match="expected features"):
        ops.submconv(x[0], km, np.zeros((27, 3, 5), np.float32))
    with pytest.raises(InputError, match="threads"):
        ops.submconv(x, km, np.zeros((27, 3, 5), np.float32), threads=-1)
