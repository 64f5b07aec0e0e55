from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from reference import BAD_POINTS, voxel_majority_ref, voxelize_ref


def check_against_ref(xyz, size, origin=None, threads=1):
    g = ops.voxelize(xyz, size, origin, threads=threads)
    inv, coords, counts, means, org = voxelize_ref(xyz, size, origin)
    np.testing.assert_array_equal(g.inverse, inv)
    np.testing.assert_array_equal(g.coords, coords)
    np.testing.assert_array_equal(g.counts, counts)
    np.testing.assert_allclose(
        g.means, means, rtol=1e-12, atol=1e-9 * max(1.0, np.abs(xyz).max(initial=0))
    )
    np.testing.assert_allclose(g.origin, org)
    # CSR order lists each voxel's points in ascending id order
    assert g.offsets[0] == 0 and g.offsets[-1] == len(xyz)
    np.testing.assert_array_equal(g.inverse[g.order], np.repeat(np.arange(g.n_voxels), g.counts))
    return g


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_random_cloud_matches_unique(rng, dtype):
    xyz = (rng.random((20000, 3)) * [50, 40, 10]).astype(dtype)
    check_against_ref(xyz, 0.7)
    check_against_ref(xyz, 0.7, origin=[-3.0, 1.0, 0.5])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_utm_coordinates(rng, dtype):
    xyz = rng.random((5000, 3)) * [100, 100, 30] + [770000.0, 6277000.0, 50.0]
    xyz = xyz.astype(dtype)
    g = check_against_ref(xyz, 0.1)
    assert g.coords.min() >= 0
    assert g.coords[:, 0].max() <= 1001


def test_degenerate_inputs():
    empty = ops.voxelize(np.zeros((0, 3)), 1.0)
    assert empty.n_voxels == 0 and empty.inverse.shape == (0,) and empty.offsets.tolist() == [0]
    one = ops.voxelize(np.array([[1.5, 2.5, -3.5]]), 1.0)
    assert one.n_voxels == 1 and one.counts.tolist() == [1]
    same = np.tile([[5.0, 5.0, 5.0]], (100, 1))
    g = check_against_ref(same, 0.3)
    assert g.n_voxels == 1
    line = np.stack([np.linspace(0, 10, 500), np.zeros(500), np.zeros(500)], 1)
    check_against_ref(line, 0.25)


def test_non_contiguous_fortran_and_torch(rng):
    base = rng.random((3000, 6)) * 20
    strided = base[:, ::2]
    fortran = np.asfortranarray(base[:, :3])
    np.testing.assert_array_equal(ops.voxelize(strided, 1.0).inverse, voxelize_ref(strided, 1.0)[0])
    np.testing.assert_array_equal(ops.voxelize(fortran, 1.0).inverse, voxelize_ref(fortran, 1.0)[0])
    torch = pytest.importorskip("torch")
    t = torch.from_numpy(base[:, :3].copy())
    np.testing.assert_array_equal(ops.voxelize(t, 1.0).inverse, voxelize_ref(base[:, :3], 1.0)[0])


def test_thread_invariance(rng):
    xyz = rng.random((200000, 3)) * [300, 300, 20]
    a = ops.voxelize(xyz, 0.5, threads=1)
    b = ops.voxelize(xyz, 0.5, threads=2)
    c = ops.voxelize(xyz, 0.5, threads=7)
    for f in ("inverse", "coords", "counts", "means", "order", "offsets"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        np.testing.assert_array_equal(getattr(a, f), getattr(c, f))


@pytest.mark.parametrize("threads", [2, 3])
@pytest.mark.parametrize("span", [[300, 300, 20], [9000, 9000, 600]])
def test_parallel_passes_write_every_entry(rng, threads, span):
    """Clouds large enough for every parallel pass (radix scatter, CSR, per-voxel means),
    with 32-bit and (wide span at 2 cm) 64-bit voxel keys and duplicated points: every
    output matches the reference (the buffers are not zero-filled before those passes)."""
    xyz = rng.random((150000, 3)) * span + [512000.0, 5400000.0, 100.0]
    xyz = np.concatenate([xyz, xyz[:5000]])  # exact duplicates share a voxel
    size = 0.5 if span[0] < 1000 else 0.02
    g = check_against_ref(xyz, size, threads=threads)
    assert g.n_voxels > 1000
    np.testing.assert_array_equal(np.diff(g.offsets), g.counts)


def test_voxel_mean_and_majority(rng):
    xyz = rng.random((5000, 3)) * 10
    g = ops.voxelize(xyz, 1.0)
    attrs = rng.random((5000, 4)).astype(np.float32)
    mean = ops.voxel_mean(attrs, g, threads=2)
    ref = np.zeros((g.n_voxels, 4))
    np.add.at(ref, g.inverse, attrs.astype(np.float64))
    ref /= g.counts[:, None]
    np.testing.assert_allclose(mean, ref, rtol=1e-12)
    np.testing.assert_allclose(ops.voxel_mean(attrs[:, 0], g), ref[:, 0], rtol=1e-12)
    labels = rng.integers(-1, 4, 5000)
    np.testing.assert_array_equal(
        ops.voxel_majority(labels, g), voxel_majority_ref(labels, g.inverse, g.n_voxels)
    )


def point_arrays(max_points: int):
    """(n, 3) float64 clouds of 1..max_points points in [-1000, 1000] (duplicates likely)."""
    return hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=max_points).map(
            lambda s: (s[0], 3)
        ),
        elements=st.floats(-1e3, 1e3, allow_nan=False, width=64),
    )


@given(
    point_arrays(60),
    st.sampled_from([0.01, 0.3, 1.0, 7.5]),
    st.sampled_from([0.0, 500000.0, 5000000.0]),
)
def test_property_matches_reference(xyz, size, offset):
    xyz = xyz + offset
    check_against_ref(xyz, size)
    a = ops.voxelize(xyz, size, threads=1)
    b = ops.voxelize(xyz, size, threads=2)
    np.testing.assert_array_equal(a.inverse, b.inverse)


# (coords, means, order)
FIELD_CHOICES = ((True,) * 3, (False,) * 3, (False, True, False), (True, False, True))


def check_requested_fields(xyz, size, origin=None):
    """Every combination of the optional outputs gives the default grid's arrays (None where
    not asked for), the int32 inverse its values and local the numpy float32 subtraction,
    for thread counts 1-4."""
    full = ops.voxelize(xyz, size, origin, threads=1)
    local = np.empty((full.n_voxels, 3), dtype=np.float32)
    np.subtract(full.means, full.origin, out=local, casting="same_kind")
    for threads in (1, 2, 3, 4):
        for coords, means, order in FIELD_CHOICES:
            for dtype in (np.int64, np.int32):
                g = ops.voxelize(
                    xyz, size, origin, threads=threads, index_dtype=dtype,
                    coords=coords, means=means, order=order, local=True,
                )  # fmt: skip
                assert g.inverse.dtype == dtype
                np.testing.assert_array_equal(g.inverse, full.inverse)
                np.testing.assert_array_equal(g.counts, full.counts)
                np.testing.assert_array_equal(g.offsets, full.offsets)
                np.testing.assert_array_equal(g.origin, full.origin)
                assert g.local.dtype == np.float32 and g.local.shape == (full.n_voxels, 3)
                np.testing.assert_array_equal(g.local, local)
                for name, kept in (("coords", coords), ("means", means), ("order", order)):
                    if kept:
                        np.testing.assert_array_equal(getattr(g, name), getattr(full, name))
                    else:
                        assert getattr(g, name) is None
    return full


def test_requested_fields_on_degenerate_clouds(rng):
    pts = rng.random((3000, 3)) * [40, 30, 8]
    cases = {
        "scene": pts,
        "duplicates": np.repeat(pts[:500], 4, axis=0),
        "collinear": np.c_[np.linspace(0, 50, 800), np.linspace(0, 25, 800), np.zeros(800)],
        "one point": np.array([[1.5, 2.5, -3.5]]),
        "empty": np.zeros((0, 3)),
        "utm": pts + [650000.0, 5400000.0, 320.0],
    }
    for xyz in cases.values():
        for dtype in (np.float32, np.float64):
            check_requested_fields(xyz.astype(dtype), 0.3)
    check_requested_fields(cases["utm"], 0.3, origin=[650010.0, 5400005.0, 300.0])
    big = rng.random((150000, 3)) * [300, 300, 20] + [512000.0, 5400000.0, 100.0]
    check_requested_fields(np.concatenate([big, big[:5000]]), 0.5)


@given(
    point_arrays(60),
    st.sampled_from([0.01, 0.3, 1.0]),
    st.sampled_from([0.0, 500000.0]),
)
def test_property_requested_fields(xyz, size, offset):
    check_requested_fields(xyz + offset, size)


def test_grid_without_order_is_refused_by_the_reductions(rng):
    xyz = rng.random((100, 3))
    g = ops.voxelize(xyz, 0.5, order=False)
    with pytest.raises(InputError, match="order"):
        ops.voxel_mean(np.ones(100), g)
    with pytest.raises(InputError, match="order"):
        ops.voxel_majority(np.zeros(100, dtype=np.int64), g)
    with pytest.raises(InputError, match="index_dtype"):
        ops.voxelize(xyz, 0.5, index_dtype=np.int16)


@pytest.mark.parametrize("bad, match", BAD_POINTS)
def test_bad_input(bad, match):
    with pytest.raises(InputError, match=match):
        ops.voxelize(bad, 1.0)


@pytest.mark.parametrize("size", [0, -1, float("nan"), float("inf"), "1"])
def test_bad_size(size):
    with pytest.raises(InputError, match="size"):
        ops.voxelize(np.zeros((3, 3)), size)


def test_bad_threads_and_origin():
    with pytest.raises(InputError, match="threads"):
        ops.voxelize(np.zeros((3, 3)), 1.0, threads=-1)
    with pytest.raises(InputError, match="origin"):
        ops.voxelize(np.zeros((3, 3)), 1.0, origin=[0, 0])
    with pytest.raises(InputError, match="too many voxels|overflow"):
        ops.voxelize(np.array([[0.0, 0, 0], [1e12, 1e12, 1e12]]), 1e-3)
    with pytest.raises(InputError, match="one row per point"):
        g = ops.voxelize(np.zeros((3, 3)), 1.0)
        ops.voxel_mean(np.zeros(4), g)


def occupied_ref(xyz, size, factor):
    """np.unique over floor(x / size) and floor(cell / factor)."""
    c = np.floor(np.asarray(xyz, np.float64) / size).astype(np.int64)
    return len(np.unique(c, axis=0)), len(np.unique(np.floor_divide(c, factor), axis=0))


@given(
    point_arrays(80),
    st.sampled_from([0.01, 0.3, 0.5, 7.5]),
    st.sampled_from([1, 2, 4, 7]),
    st.sampled_from([0.0, 500000.0, 5000000.0]),
    st.booleans(),
)
def test_property_occupied_cells_matches_unique(xyz, size, factor, offset, dup):
    xyz = xyz + offset
    if dup:  # duplicates and collinear points
        xyz = np.r_[xyz, xyz[:5], np.c_[xyz[:, 0], xyz[:, 0], xyz[:, 0]]]
    got = ops.occupied_cells(xyz, size, factor, threads=1)
    assert got == occupied_ref(xyz, size, factor)
    assert ops.occupied_cells(xyz, size, factor, threads=2) == got
    assert got[0] == ops.voxelize(xyz, size).n_voxels


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_occupied_cells_large_cloud_and_edges(rng, dtype):
    xyz = (rng.random((200000, 3)) * [80, 60, 20] - [40, 10, 5]).astype(dtype)
    assert ops.occupied_cells(xyz, 0.5, 4, threads=2) == occupied_ref(xyz, 0.5, 4)
    assert ops.occupied_cells(xyz, 0.5, threads=2)[0] == ops.voxelize(xyz, 0.5).n_voxels
    assert ops.occupied_cells(np.zeros((0, 3)), 1.0) == (0, 0)
    assert ops.occupied_cells(np.ones((1, 3)), 1.0, 3) == (1, 1)
    with pytest.raises(InputError, match="factor"):
        ops.occupied_cells(xyz, 0.5, 0)
    with pytest.raises(InputError, match="size"):
        ops.occupied_cells(xyz, -1.0)
    with pytest.raises(InputError, match="NaN"):
        ops.occupied_cells(np.array([[0.0, np.nan, 0.0]]), 1.0)
