from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from reference import geometric_features_ref

FIELDS = ("linearity", "planarity", "scattering", "verticality", "normals", "eigenvalues")


def compare(f, ref, atol=2e-5):
    for name in FIELDS:
        got = getattr(f, name)
        assert got.dtype == np.float32
        want = ref[name]
        if name == "eigenvalues":
            np.testing.assert_allclose(
                got, want, rtol=1e-5, atol=1e-9 * max(1.0, want.max(initial=0))
            )
        else:
            np.testing.assert_allclose(got, want, atol=atol, err_msg=name)


def scene(rng, n=3000):
    """Ground plane, a wall and a pole, with noise: well-separated eigenvalues."""
    a = n // 3
    ground = np.c_[rng.random((a, 2)) * 10, rng.normal(0, 0.01, a)]
    wall = np.c_[np.full(a, 12.0) + rng.normal(0, 0.01, a), rng.random(a) * 10, rng.random(a) * 5]
    m = n - 2 * a
    pole = np.c_[15 + rng.normal(0, 0.002, m), 5 + rng.normal(0, 0.002, m), rng.random(m) * 8]
    return np.concatenate([ground, wall, pole])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_eigh_reference(rng, dtype):
    xyz = scene(rng).astype(dtype)
    idx, _ = ops.knn(xyz, 12)
    f = ops.geometric_features(xyz, idx, threads=2)
    compare(f, geometric_features_ref(xyz, idx), atol=2e-4 if dtype == np.float32 else 2e-5)
    s = f.linearity + f.planarity + f.scattering
    np.testing.assert_allclose(s, 1.0, atol=1e-5)
    arr = f.as_array()
    assert arr.shape == (len(xyz), 4) and arr.dtype == np.float32
    np.testing.assert_array_equal(arr[:, 3], f.verticality)
    np.testing.assert_allclose(np.linalg.norm(f.normals, axis=1), 1.0, atol=1e-5)
    assert np.all(f.normals[:, 2] >= 0)
    assert len(f) == len(xyz)


def test_semantics_on_simple_shapes(rng):
    xyz = scene(rng, 3000)
    idx, _ = ops.knn(xyz, 16)
    f = ops.geometric_features(xyz, idx)
    ground, wall, pole = slice(0, 1000), slice(1000, 2000), slice(2000, 3000)
    assert np.median(f.planarity[ground]) > 0.6 and np.median(f.scattering[ground]) < 0.05
    assert np.median(f.verticality[ground]) < 0.1
    assert np.median(np.abs(f.normals[ground, 2])) > 0.99
    assert np.median(f.planarity[wall]) > 0.6 and np.median(f.scattering[wall]) < 0.05
    assert np.median(np.abs(f.normals[wall, 0])) > 0.99
    assert 0.5 < np.median(f.verticality[wall]) < 0.9
    assert np.median(f.linearity[pole]) > 0.8 and np.median(f.verticality[pole]) > 0.9


def test_degenerate_neighbourhoods():
    xyz = np.array(
        [[0.0, 0, 0], [5, 5, 5], [5, 5, 5], [5, 5, 5], [1, 0, 0], [9, 9, 9]],
        dtype=np.float64,
    )
    nb = np.array(
        [
            [4, -1, -1],  # two distinct points: a line
            [2, 3, 1],  # identical points (and itself listed)
            [1, 3, -1],
            [-1, -1, -1],  # alone
            [0, -1, -1],
            [5, 5, 5],  # only itself
        ]
    )
    f = ops.geometric_features(xyz, nb)
    arr = f.as_array()
    assert (
        np.isfinite(arr).all() and np.isfinite(f.normals).all() and np.isfinite(f.eigenvalues).all()
    )
    for i in (1, 2, 3, 5):
        assert arr[i].tolist() == [0.0, 0.0, 1.0, 0.0]
        assert f.normals[i].tolist() == [0.0, 0.0, 1.0]
        assert f.eigenvalues[i].tolist() == [0.0, 0.0, 0.0]
    for i in (0, 4):
        np.testing.assert_allclose(arr[i, :3], [1.0, 0.0, 0.0], atol=1e-6)
        assert abs(f.normals[i, 0]) < 1e-6  # perpendicular to the x-axis line
        np.testing.assert_allclose(np.linalg.norm(f.normals[i]), 1.0, atol=1e-6)
        np.testing.assert_allclose(f.eigenvalues[i], [0.25, 0.0, 0.0], atol=1e-12)
    assert f.verticality[0] == pytest.approx(0.0, abs=1e-6)
    empty = ops.geometric_features(np.zeros((0, 3)), np.zeros((0, 5), dtype=np.int64))
    assert empty.as_array().shape == (0, 4) and empty.normals.shape == (0, 3)


def test_collinear_and_coplanar_clouds(rng):
    t = np.sort(rng.random(300)) * 10
    line = np.stack([t, 2 * t, 3 * t], 1)
    idx, _ = ops.knn(line, 8)
    f = ops.geometric_features(line, idx)
    np.testing.assert_allclose(f.linearity, 1.0, atol=1e-5)
    d = np.array([1.0, 2.0, 3.0]) / np.sqrt(14)
    assert np.abs(f.normals @ d).max() < 1e-5
    plane = np.c_[rng.random((400, 2)) * 5, np.full(400, 3.0)]
    idx, _ = ops.knn(plane, 10)
    f = ops.geometric_features(plane, idx)
    np.testing.assert_allclose(f.scattering, 0.0, atol=1e-6)
    np.testing.assert_allclose(f.normals, np.tile([0.0, 0.0, 1.0], (400, 1)), atol=1e-6)
    np.testing.assert_allclose(f.verticality, 0.0, atol=1e-6)


def test_index_dtypes_layouts_and_torch(rng):
    xyz = scene(rng, 900)
    idx, _ = ops.knn(xyz, 10)
    a = ops.geometric_features(xyz, idx)
    b = ops.geometric_features(xyz, idx.astype(np.int32))
    c = ops.geometric_features(np.asfortranarray(xyz), np.asfortranarray(idx))
    wide = np.zeros((len(xyz), 6))
    wide[:, ::2] = xyz
    d = ops.geometric_features(wide[:, ::2], idx[:, :])
    for other in (b, c, d):
        np.testing.assert_array_equal(a.as_array(), other.as_array())
        np.testing.assert_array_equal(a.normals, other.normals)
    torch = pytest.importorskip("torch")
    e = ops.geometric_features(torch.from_numpy(xyz), torch.from_numpy(idx))
    np.testing.assert_array_equal(a.as_array(), e.as_array())


def test_utm_and_thread_invariance(rng):
    xyz = scene(rng, 3000)
    idx, _ = ops.knn(xyz, 12)
    local = ops.geometric_features(xyz, idx, threads=1)
    for t in (2, 5):
        other = ops.geometric_features(xyz, idx, threads=t)
        np.testing.assert_array_equal(local.as_array(), other.as_array())
        np.testing.assert_array_equal(local.normals, other.normals)
        np.testing.assert_array_equal(local.eigenvalues, other.eigenvalues)
    utm = xyz + [770000.0, 6277000.0, 100.0]
    far = ops.geometric_features(utm, idx)
    np.testing.assert_allclose(far.as_array(), local.as_array(), atol=1e-4)
    np.testing.assert_allclose(far.normals, local.normals, atol=1e-4)


@given(
    hnp.arrays(
        np.float64,
        st.integers(1, 40).map(lambda n: (n, 3)),
        elements=st.floats(-100, 100, width=64),
    ),
    st.integers(1, 10),
    st.integers(0, 2**31 - 1),
)
def test_property_finite_and_bounded(xyz, k, seed):
    r = np.random.default_rng(seed)
    nb = r.integers(-1, len(xyz), size=(len(xyz), k))
    f = ops.geometric_features(xyz, nb, threads=2)
    arr = f.as_array()
    assert np.isfinite(arr).all() and np.isfinite(f.normals).all()
    assert (arr >= 0).all() and (arr <= 1 + 1e-6).all()
    np.testing.assert_allclose(arr[:, :3].sum(1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(f.normals, axis=1), 1.0, atol=1e-5)
    assert (f.normals[:, 2] >= 0).all()
    assert (f.eigenvalues[:, 0] >= f.eigenvalues[:, 1]).all() and (
        f.eigenvalues[:, 1] >= f.eigenvalues[:, 2]
    ).all()
    np.testing.assert_array_equal(arr, ops.geometric_features(xyz, nb, threads=1).as_array())
    block = ops.geometric_block(xyz, nb, threads=2)  # the same values in one array
    np.testing.assert_array_equal(block, np.c_[arr, np.abs(f.normals)])


def test_bad_input():
    xyz = np.zeros((4, 3))
    nb = np.zeros((4, 2), dtype=np.int64)
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_features(xyz, np.array([[0, 4]] * 4))
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_features(xyz, np.array([[0, -2]] * 4))
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_features(xyz, nb[:3])
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_features(xyz, nb[:, 0])
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_features(xyz, nb + 0.5)
    with pytest.raises(InputError, match="xyz"):
        ops.geometric_features(np.full((4, 3), np.nan), nb)
    with pytest.raises(InputError, match="xyz"):
        ops.geometric_features(np.zeros((4, 2)), nb)
    with pytest.raises(InputError, match="threads"):
        ops.geometric_features(xyz, nb, threads=-3)


def smooth_ref(values, neighbors, rounds):
    """numpy: (sum of the valid neighbour rows + the row) / (valid + 1), float32, per round."""
    v = np.asarray(values, dtype=np.float32)
    nb = np.asarray(neighbors)
    valid = nb >= 0
    for _ in range(rounds):
        g = v[np.where(valid, nb, 0)] * valid[:, :, None]
        v = (g.sum(axis=1) + v) / (valid.sum(axis=1) + 1).astype(np.float32)[:, None]
    return v


@pytest.mark.parametrize("rounds", [0, 1, 3])
def test_smooth_rows_matches_numpy(rng, rounds):
    xyz = scene(rng, 2400)
    idx, _ = ops.knn(xyz, 16)
    idx[::7, 5:] = -1  # padding
    vals = rng.random((len(xyz), 4)).astype(np.float32)
    want = smooth_ref(vals, idx, rounds)
    for nb in (idx, idx.astype(np.int32)):
        for threads in (1, 3):
            got = ops.smooth_rows(vals, nb, rounds, threads=threads)
            assert got.dtype == np.float32 and got.shape == vals.shape
            np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(ops.smooth_rows(vals[:, 1], idx, rounds), want[:, 1])


def smooth_cases(columns, magnitude, *extra):
    """(values (n, c) float32, neighbours (n, k) int64 with -1 padding and repeats, *extra) for
    1..40 rows, c in ``columns``."""
    return st.integers(1, 40).flatmap(
        lambda n: st.tuples(
            hnp.arrays(
                np.float32,
                st.integers(*columns).map(lambda c: (n, c)),
                elements=st.floats(-magnitude, magnitude, width=32),
            ),
            hnp.arrays(
                np.int64, st.integers(0, 9).map(lambda k: (n, k)), elements=st.integers(-1, n - 1)
            ),
            *extra,
        )
    )


@given(smooth_cases((1, 5), 100), st.integers(0, 3))
def test_property_smooth_rows(case, rounds):
    vals, nb = case
    got, want = ops.smooth_rows(vals, nb, rounds, threads=2), smooth_ref(vals, nb, rounds)
    if vals.shape[1] > 1:  # numpy then sums the k rows in order, as the kernel does
        np.testing.assert_array_equal(got, want)
    else:  # one column: numpy sums pairwise, so only rounding-level agreement
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-4)


@given(
    smooth_cases((2, 9), 1e6, st.integers(0, 2)),
    st.integers(0, 3),
    st.lists(st.floats(-4, 4, width=32), min_size=1, max_size=1),
)
def test_property_smooth_rows_into_columns(case, rounds, weight):
    """Columns of a wider array in, columns of a wider array out, times a float32 weight:
    the values of smooth_rows on a copy times np.float32(weight), for every thread count
    (repeated neighbours, padding, one row, large values)."""
    vals, nb, lo = case
    hi = vals.shape[1]
    lo = min(lo, hi - 1)
    cols = vals[:, lo:hi]  # a strided view (no copy)
    plain = ops.smooth_rows(np.ascontiguousarray(cols), nb, rounds)
    want = plain * np.float32(weight[0])
    for threads in (1, 2, 3, 4):
        wide = np.full((len(vals), hi - lo + 3), -7.0, dtype=np.float32)
        got = ops.smooth_rows(
            cols, nb.astype(np.int32), rounds, threads=threads, out=wide[:, 2:-1], scale=weight[0]
        )
        assert np.shares_memory(got, wide)
        np.testing.assert_array_equal(wide[:, 2:-1], want)
        np.testing.assert_array_equal(wide[:, :2], -7.0)  # the other columns untouched
        np.testing.assert_array_equal(wide[:, -1], -7.0)
        np.testing.assert_array_equal(ops.smooth_rows(cols, nb, rounds, threads=threads), plain)


def test_smooth_rows_into_per_column_scale_and_geometric_columns(rng):
    """The descriptor use: the eigen columns of geometric_block smoothed into a wider float32
    array with one weight per column, equal to smoothing a copy and multiplying numpy-style."""
    xyz = scene(rng, 3000).astype(np.float32) + np.float32(500.0)
    idx, _ = ops.knn(xyz, 12, index_dtype=np.int32)
    block = ops.geometric_block(xyz, idx, threads=2)
    scale = np.array([1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5], dtype=np.float32)
    for rounds in (0, 1, 2):
        want = ops.smooth_rows(np.ascontiguousarray(block), idx, rounds) * scale
        for threads in (1, 2, 4):
            out = np.empty((len(xyz), 11), dtype=np.float32)
            ops.smooth_rows(block, idx, rounds, threads=threads, out=out[:, 3:10], scale=scale)
            np.testing.assert_array_equal(out[:, 3:10], want)
            got = ops.smooth_rows(block[:, :4], idx, rounds, threads=threads)  # strided input
            np.testing.assert_array_equal(got, ops.smooth_rows(block[:, :4].copy(), idx, rounds))


def test_smooth_rows_into_bad_outputs():
    vals = np.ones((4, 3), dtype=np.float32)
    nb = np.zeros((4, 2), dtype=np.int64)
    with pytest.raises(InputError, match="out"):
        ops.smooth_rows(vals, nb, out=np.zeros((4, 2), dtype=np.float32))
    with pytest.raises(InputError, match="out"):
        ops.smooth_rows(vals, nb, out=np.zeros((4, 3), dtype=np.float64))
    with pytest.raises(InputError, match="out"):
        ops.smooth_rows(vals, nb, out=np.zeros((3, 4), dtype=np.float32).T[:, :3][:4])
    with pytest.raises(InputError, match="overlap"):
        ops.smooth_rows(vals, nb, out=vals)
    ro = np.zeros((4, 3), dtype=np.float32)
    ro.flags.writeable = False
    with pytest.raises(InputError, match="writable"):
        ops.smooth_rows(vals, nb, out=ro)
    with pytest.raises(InputError, match="scale"):
        ops.smooth_rows(vals, nb, scale=[1.0, 2.0])
    with pytest.raises(InputError, match="2-D"):
        ops.smooth_rows(vals[:, 0], nb, scale=2.0)


def test_smooth_rows_bad_inputs():
    with pytest.raises(InputError, match="neighbors"):
        ops.smooth_rows(np.zeros((3, 2)), np.array([[0], [3], [1]]))
    with pytest.raises(InputError, match="neighbors"):
        ops.smooth_rows(np.zeros((3, 2)), np.zeros((2, 1), dtype=np.int64))
    with pytest.raises(InputError, match="rounds"):
        ops.smooth_rows(np.zeros((3, 2)), np.zeros((3, 1), dtype=np.int64), -1)
    with pytest.raises(InputError, match="values"):
        ops.smooth_rows(np.zeros((3, 2, 2)), np.zeros((3, 1), dtype=np.int64))


def test_int32_neighbors_same_features(rng):
    xyz = scene(rng).astype(np.float32)
    idx, _ = ops.knn(xyz, 12)
    a = ops.geometric_features(xyz, idx, threads=2)
    b = ops.geometric_features(xyz, idx.astype(np.int32), threads=2)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def block_ref(xyz, nb, threads):
    f = ops.geometric_features(xyz, nb, threads=threads)
    return np.c_[f.as_array(), np.abs(f.normals)].astype(np.float32)


def test_geometric_block_equals_features_and_abs_normals(rng):
    pts = scene(rng, 1500)
    cases = {
        "scene": pts,
        "duplicates": np.repeat(pts[:300], 3, axis=0),
        "collinear": np.c_[np.arange(200.0), 2 * np.arange(200.0), np.zeros(200)],
        "one point": np.zeros((1, 3)),
        "utm": pts + np.array([6.5e5, 5.4e6, 320.0]),
    }
    for name, xyz in cases.items():
        k = max(1, min(12, len(xyz) - 1))
        idx, _ = ops.knn(xyz, k)
        idx[::5, -1] = -1  # padding
        for dtype in (np.float32, np.float64):
            x = xyz.astype(dtype)
            for nb in (idx, idx.astype(np.int32)):
                want = block_ref(x, nb, 1)
                for threads in (1, 2, 3, 4):
                    got = ops.geometric_block(x, nb, threads=threads)
                    assert got.dtype == np.float32 and got.shape == (len(x), 7)
                    np.testing.assert_array_equal(got, want, err_msg=name)
                    eig = ops.geometric_block(x, nb, threads=threads, normals=False)
                    assert eig.shape == (len(x), 4) and eig.flags.c_contiguous
                    np.testing.assert_array_equal(eig, want[:, :4], err_msg=name)
    assert ops.geometric_block(np.zeros((0, 3)), np.zeros((0, 4), np.int32)).shape == (0, 7)
    empty = ops.geometric_block(np.zeros((0, 3)), np.zeros((0, 4), np.int32), normals=False)
    assert empty.shape == (0, 4)
    idx, _ = ops.knn(pts, 8)
    swapped = ops.geometric_block(pts.astype(">f8"), idx.astype(">i8"))  # other byte order
    np.testing.assert_array_equal(swapped, ops.geometric_block(pts, idx))
    with pytest.raises(InputError, match="neighbors"):
        ops.geometric_block(np.zeros((4, 3)), np.array([[0, 4]] * 4))
