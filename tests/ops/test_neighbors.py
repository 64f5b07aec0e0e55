from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from overseg.ops.neighbors import knn_origin
from reference import BAD_POINTS, knn_brute_ref, knn_ckdtree_ref, symmetric_edges_ref


def F32(x: float) -> float:
    """The float32 nearest ``x``, as a Python float (exact in float32 and float64)."""
    return float(np.float32(x))


def frame(xyz):
    """The coordinates the kernel works on (float64 input is recentred in float64)."""
    x = np.asarray(xyz)
    o = knn_origin(np.ascontiguousarray(x))
    return x.astype(np.float64) - (np.asarray(o) if o is not None else 0.0)


def check(xyz, k, max_radius=np.inf, threads=1):
    idx, dist = ops.knn(xyz, k, max_radius=max_radius, threads=threads)
    ref_idx, ref_dist = knn_brute_ref(frame(xyz), k, max_radius)
    assert idx.dtype == np.int64 and dist.dtype == np.float32
    assert idx.shape == (len(xyz), k) and dist.shape == (len(xyz), k)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_array_equal(dist, ref_dist)
    return idx, dist


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("k", [1, 7, 16])
def test_random_cloud_matches_brute_force(rng, dtype, k):
    xyz = (rng.random((1500, 3)) * [20, 15, 3]).astype(dtype)
    check(xyz, k)


def test_surface_cloud_matches_ckdtree(rng):
    n = 40000
    xy = rng.random((n, 2)) * 50
    xyz = np.c_[xy, np.sin(xy[:, 0] / 5) + rng.normal(0, 0.01, n)]
    idx, dist = ops.knn(xyz, 12, threads=2)
    ref_idx, ref_dist = knn_ckdtree_ref(frame(xyz), 12)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(dist, ref_dist, rtol=1e-6)


def test_ties_and_duplicates_broken_by_index(rng):
    lattice = np.stack(
        np.meshgrid(np.arange(6), np.arange(5), np.arange(4), indexing="ij"), -1
    ).reshape(-1, 3)
    xyz = np.concatenate([lattice, lattice[::3], lattice[:7]]).astype(np.float64)
    xyz = xyz[rng.permutation(len(xyz))]
    idx, dist = check(xyz, 10)
    # a duplicated point sees its twin first, at distance 0
    dup = np.flatnonzero((dist[:, 0] == 0))
    assert len(dup) > 0
    assert np.all(np.abs(xyz[idx[dup, 0]] - xyz[dup]).sum(1) == 0)
    check(xyz.astype(np.float32), 26, threads=3)


def test_all_identical_points():
    xyz = np.tile([[3.0, -2.0, 7.5]], (3000, 1))
    idx, dist = ops.knn(xyz, 16, threads=2)
    assert np.all(dist == 0)
    expect = np.arange(17)
    for i in (0, 5, 16, 17, 2999):
        np.testing.assert_array_equal(idx[i], expect[expect != i][:16])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_collinear_and_coplanar(rng, dtype):
    t = rng.random(800) * 30
    line = np.stack([t, 2 * t + 1, -t], 1).astype(dtype)
    check(line, 9)
    plane = np.c_[rng.random((900, 2)) * 10, np.full(900, 4.0)].astype(dtype)
    check(plane, 9)
    axis_line = np.c_[np.zeros(500), np.zeros(500), np.round(rng.random(500) * 40)].astype(dtype)
    check(axis_line, 12)


def test_tiny_inputs_and_padding():
    idx, dist = ops.knn(np.zeros((0, 3)), 4)
    assert idx.shape == (0, 4) and dist.shape == (0, 4)
    idx, dist = ops.knn(np.array([[1.0, 2.0, 3.0]]), 3)
    assert idx.tolist() == [[-1, -1, -1]] and np.all(np.isinf(dist))
    xyz = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    idx, dist = check(xyz, 5)
    assert idx[0].tolist() == [1, 2, -1, -1, -1]
    np.testing.assert_array_equal(dist[0, :2], [1.0, 2.0])


def test_max_radius(rng):
    xyz = rng.random((2000, 3)) * [30, 30, 2]
    idx, dist = check(xyz, 16, max_radius=0.7)
    assert (idx == -1).any() and (idx >= 0).any()
    assert np.all(dist[idx >= 0] <= 0.7)
    assert np.all(np.isinf(dist[idx < 0]))
    # radius exactly on a distance: included (d <= r)
    pts = np.array([[0.0, 0, 0], [0.5, 0, 0], [2.0, 0, 0]])
    idx, _ = ops.knn(pts, 2, max_radius=0.5)
    assert idx[0].tolist() == [1, -1] and idx[1].tolist() == [0, -1]
    # radius 0 keeps only exact duplicates
    dup = np.array([[1.0, 1, 1], [1.0, 1, 1], [1.0, 1, 1.5]])
    idx, _ = ops.knn(dup, 2, max_radius=0)
    assert idx.tolist() == [[1, -1], [0, -1], [-1, -1]]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_utm_coordinates(rng, dtype):
    xyz = rng.random((2000, 3)) * [60, 60, 20] + [770000.0, 6277000.0, 50.0]
    xyz = xyz.astype(dtype)
    idx, dist = check(xyz, 16, threads=2)
    # distances are local (a few metres), not polluted by the 6e6 offset
    assert dist.max() < 15
    if dtype == np.float64:
        # float64 results equal those of the same cloud moved near the origin
        idx2, dist2 = ops.knn(xyz - [770000.0, 6277000.0, 0.0], 16)
        np.testing.assert_array_equal(idx, idx2)
        np.testing.assert_allclose(dist, dist2, rtol=1e-6)


def test_huge_extent_few_points(rng):
    xyz = np.concatenate(
        [rng.random((50, 3)) * 1e-3, rng.random((50, 3)) * 1e7, [[1e9, -1e9, 5e8]]]
    )
    check(xyz, 6)


def test_non_contiguous_fortran_and_torch(rng):
    base = rng.random((1200, 6)) * 10
    strided = base[:, ::2]
    fortran = np.asfortranarray(base[:, :3])
    expect = knn_brute_ref(frame(np.ascontiguousarray(strided)), 8)[0]
    np.testing.assert_array_equal(ops.knn(strided, 8)[0], expect)
    expect_f = knn_brute_ref(frame(np.ascontiguousarray(fortran)), 8)[0]
    np.testing.assert_array_equal(ops.knn(fortran, 8)[0], expect_f)
    torch = pytest.importorskip("torch")
    t = torch.from_numpy(base[:, :3].copy()).float()
    np.testing.assert_array_equal(ops.knn(t, 8)[0], knn_brute_ref(t.numpy(), 8)[0])


def test_thread_invariance(rng):
    n = 60000
    xyz = np.c_[rng.random((n, 2)) * 100, rng.normal(0, 0.3, n)]
    xyz[::7] = xyz[1::7][: len(xyz[::7])]  # many duplicates
    a = ops.knn(xyz, 16, threads=1)
    b = ops.knn(xyz, 16, threads=2)
    c = ops.knn(xyz, 16, threads=5)
    for x, y in ((a, b), (a, c)):
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
    np.testing.assert_array_equal(
        ops.knn_edges(xyz, 16, threads=1), ops.knn_edges(xyz, 16, threads=2)
    )


@given(
    hnp.arrays(
        np.float64,
        st.integers(1, 80).map(lambda n: (n, 3)),
        elements=st.sampled_from([0.0, 1.0, 2.5, -3.0, 0.125, 7.0])
        | st.floats(-50, 50, allow_nan=False),
    ),
    st.integers(1, 12),
    st.sampled_from([np.inf, 0.0, 1.0, 3.5]),
    st.sampled_from([0.0, 6277000.0]),
)
def test_property_matches_brute_force(xyz, k, radius, offset):
    xyz = xyz + offset
    idx, dist = check(xyz, k, max_radius=radius, threads=1)
    idx2, dist2 = ops.knn(xyz, k, max_radius=radius, threads=3)
    np.testing.assert_array_equal(idx, idx2)
    np.testing.assert_array_equal(dist, dist2)
    edges = ops.knn_edges(xyz, k, max_radius=radius)
    np.testing.assert_array_equal(edges, symmetric_edges_ref(idx))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_knn_query(rng, dtype):
    ref = (rng.random((1500, 3)) * 10).astype(dtype)
    qry = np.concatenate([rng.random((400, 3)) * 12 - 1, ref[:50]]).astype(dtype)
    idx, dist = ops.knn_query(ref, qry, 9, threads=2)
    o = knn_origin(ref)
    shift = np.asarray(o) if o is not None else 0.0
    ridx, rdist = knn_brute_ref(
        ref.astype(np.float64) - shift, 9, query=qry.astype(np.float64) - shift
    )
    np.testing.assert_array_equal(idx, ridx)
    np.testing.assert_array_equal(dist, rdist)
    assert np.all(dist[-50:, 0] == 0)  # query points on reference points find them
    idx, dist = ops.knn_query(ref, qry, 4, max_radius=0.3)
    ridx, _ = knn_brute_ref(
        ref.astype(np.float64) - shift, 4, 0.3, query=qry.astype(np.float64) - shift
    )
    np.testing.assert_array_equal(idx, ridx)
    # mixed dtypes are promoted to float64; empty sides
    assert ops.knn_query(ref.astype(np.float32), qry.astype(np.float64), 3)[0].shape == (
        len(qry),
        3,
    )
    assert ops.knn_query(np.zeros((0, 3)), qry, 3)[0].tolist() == [[-1, -1, -1]] * len(qry)
    assert ops.knn_query(ref, np.zeros((0, 3)), 3)[0].shape == (0, 3)


def test_knn_edges(rng):
    xyz = rng.random((3000, 3)) * 10
    edges = ops.knn_edges(xyz, 8, threads=2)
    idx, _ = ops.knn(xyz, 8)
    np.testing.assert_array_equal(edges, symmetric_edges_ref(idx))
    assert edges.dtype == np.int64 and edges.shape[1] == 2
    assert np.all(edges[:, 0] < edges[:, 1])
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    np.testing.assert_array_equal(order, np.arange(len(edges)))
    # every directed kNN pair is present once
    assert len(edges) >= len(xyz) * 8 / 2
    assert ops.knn_edges(np.zeros((0, 3)), 3).shape == (0, 2)
    assert ops.knn_edges(np.zeros((1, 3)), 3).shape == (0, 2)


def test_symmetric_edges_table():
    table = np.array([[1, 2, -1], [0, -1, -1], [2, 0, 1], [-1, -1, -1]], dtype=np.int32)
    np.testing.assert_array_equal(ops.symmetric_edges(table), [[0, 1], [0, 2], [1, 2]])
    np.testing.assert_array_equal(
        ops.symmetric_edges(table.astype(np.int64)), symmetric_edges_ref(table)
    )
    with pytest.raises(InputError, match="indices"):
        ops.symmetric_edges(np.array([[1, 4]]))
    with pytest.raises(InputError, match="indices"):
        ops.symmetric_edges(np.array([[-2, 0], [0, 1]]))
    with pytest.raises(InputError, match="indices"):
        ops.symmetric_edges(np.array([1, 2]))


@pytest.mark.parametrize("bad, match", BAD_POINTS)
def test_bad_points(bad, match):
    with pytest.raises(InputError, match=match):
        ops.knn(bad, 3)
    with pytest.raises(InputError, match=match):
        ops.knn_edges(bad, 3)


@pytest.mark.parametrize("k", [0, -2, 1.5, "3", True, None])
def test_bad_k(k):
    with pytest.raises(InputError, match="k"):
        ops.knn(np.zeros((4, 3)), k)


@pytest.mark.parametrize("radius", [-1.0, float("nan"), "1", None])
def test_bad_radius(radius):
    with pytest.raises(InputError, match="max_radius"):
        ops.knn(np.zeros((4, 3)), 2, max_radius=radius)


def test_bad_threads_and_query():
    with pytest.raises(InputError, match="threads"):
        ops.knn(np.zeros((4, 3)), 2, threads=-1)
    with pytest.raises(InputError, match="query_xyz"):
        ops.knn_query(np.zeros((4, 3)), np.zeros((4, 2)), 2)
    with pytest.raises(InputError, match="ref_xyz"):
        ops.knn_query(np.full((4, 3), np.nan), np.zeros((4, 3)), 2)


# ---------------------------------------------------------------- grid search, output options


def all_algorithms(xyz, k, max_radius=np.inf, threads=1):
    """knn with every algorithm; asserts they agree exactly and returns the result."""
    res = [
        ops.knn(xyz, k, max_radius=max_radius, threads=threads, algorithm=a)
        for a in ("grid", "kdtree", "auto")
    ]
    for idx, dist in res[1:]:
        np.testing.assert_array_equal(idx, res[0][0])
        np.testing.assert_array_equal(dist, res[0][1])
    return res[0]


def test_grid_surface_scene_matches_ckdtree(rng):
    # roofs / ground / wall / tree-like blob on a 0.1 m lattice, as the voxel centroids of segment()
    g = np.stack(
        np.meshgrid(np.arange(0, 30, 0.1), np.arange(0, 20, 0.1), indexing="ij"), -1
    ).reshape(-1, 2)
    g = g + rng.normal(0, 0.01, g.shape)  # no exact ties (cKDTree does not order them by index)
    ground = np.c_[g, 0.02 * np.sin(g[:, 0])]
    wall = np.c_[np.full(3000, 12.0), rng.random(3000) * 20, rng.random(3000) * 6]
    blob = rng.normal([5, 5, 4], 0.8, (2000, 3))
    xyz = np.concatenate([ground, wall, blob]).astype(np.float32)
    idx, dist = all_algorithms(xyz, 16, threads=2)
    ref_idx, ref_dist = knn_ckdtree_ref(frame(xyz), 16)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(dist, ref_dist, rtol=1e-6)


def test_grid_isolated_points_and_outliers(rng):
    # a dense patch plus far, isolated points: rings grow, the farthest finish on the kd-tree
    dense = rng.random((5000, 3)) * [10, 10, 0.5]
    far = np.array([[60.0, 60, 0], [61, 60, 0], [-300, 5, 2], [5, 5, 400], [2e4, -2e4, 10]])
    xyz = np.concatenate([dense, far])[rng.permutation(5005)]
    idx, dist = all_algorithms(xyz, 8, threads=3)
    ref_idx, ref_dist = knn_brute_ref(frame(xyz), 8)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_array_equal(dist, ref_dist)
    idx, _ = all_algorithms(xyz, 8, max_radius=1.5)
    np.testing.assert_array_equal(idx, knn_brute_ref(frame(xyz), 8, 1.5)[0])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_grid_degenerate_clouds(rng, dtype):
    lattice = np.stack(
        np.meshgrid(np.arange(9), np.arange(8), np.arange(3), indexing="ij"), -1
    ).reshape(-1, 3)
    cases = [
        np.concatenate([lattice, lattice[::2], lattice[:5]]),  # exact ties and duplicates
        np.tile([[3.0, -2.0, 7.5]], (300, 1)),  # all identical
        np.c_[
            np.zeros(400), np.zeros(400), np.round(rng.random(400) * 40)
        ],  # on an axis, many duplicates
        np.c_[rng.random(500) * 100, rng.random(500) * 1e-6, np.zeros(500)],  # nearly collinear
        rng.random((700, 3)) * [60, 60, 20] + [770000.0, 6277000.0, 50.0],  # UTM
    ]
    for xyz in cases:
        xyz = xyz[rng.permutation(len(xyz))].astype(dtype)
        for k in (1, 10, 30):
            idx, dist = all_algorithms(xyz, k, threads=2)
            ref_idx, ref_dist = knn_brute_ref(frame(xyz), k)
            np.testing.assert_array_equal(idx, ref_idx)
            np.testing.assert_array_equal(dist, ref_dist)


def _cloud_of(dtype, n_max: int, samples: list, bound: float):
    """(n, 3) arrays of ``dtype`` whose every drawn value ``dtype`` represents exactly:
    float32-exact samples (``F32(0.1)`` is the float32 nearest 0.1) and floats of the
    dtype's width, as hypothesis >= 6.177 requires."""
    width = 32 if np.dtype(dtype) == np.float32 else 64
    return hnp.arrays(
        dtype,
        st.integers(2, n_max).map(lambda n: (n, 3)),
        elements=st.sampled_from(samples) | st.floats(-bound, bound, allow_nan=False, width=width),
    )


@given(
    st.sampled_from([np.float32, np.float64]).flatmap(
        lambda dt: _cloud_of(dt, 300, [0.0, 1.0, 0.5, -3.0, F32(0.1), 7.0], 20.0)
    ),
    st.integers(1, 20),
    st.sampled_from([np.inf, 0.0, 0.6, 3.5]),
)
def test_property_grid_matches_brute_force(xyz, k, radius):
    idx, dist = ops.knn(xyz, k, max_radius=radius, threads=2, algorithm="grid")
    ref_idx, ref_dist = knn_brute_ref(frame(xyz), k, radius)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_array_equal(dist, ref_dist)


def test_index_dtype_and_no_distances(rng):
    xyz = rng.random((4000, 3)).astype(np.float32) * [20, 20, 1]
    idx, dist = ops.knn(xyz, 12, threads=2)
    only = ops.knn(xyz, 12, threads=2, return_distances=False)
    assert isinstance(only, np.ndarray) and only.dtype == np.int64
    np.testing.assert_array_equal(only, idx)
    i32, d32 = ops.knn(xyz, 12, index_dtype=np.int32)
    assert i32.dtype == np.int32 and i32.shape == (4000, 12)
    np.testing.assert_array_equal(i32, idx)
    np.testing.assert_array_equal(d32, dist)
    tiny = ops.knn(np.array([[1.0, 2, 3]]), 3, return_distances=False, index_dtype="int32")
    assert tiny.dtype == np.int32 and tiny.tolist() == [[-1, -1, -1]]
    q = ops.knn_query(xyz, xyz[:10], 3)
    np.testing.assert_array_equal(q[0][:, 0], np.arange(10))
    with pytest.raises(InputError, match="index_dtype"):
        ops.knn(xyz, 3, index_dtype=np.float32)
    with pytest.raises(InputError, match="algorithm"):
        ops.knn(xyz, 3, algorithm="ball")


@given(
    st.integers(1, 60).flatmap(
        lambda n: st.tuples(
            st.just(n),
            hnp.arrays(
                np.int64, st.integers(0, 12).map(lambda k: (n, k)), elements=st.integers(-1, n - 1)
            ),
        )
    )
)
def test_property_symmetric_edges_any_table(case):
    # arbitrary tables: repeated entries, self entries, padding, asymmetric rows
    n, table = case
    want = symmetric_edges_ref(table)
    for t in (table, table.astype(np.int32)):
        got = ops.symmetric_edges(t, threads=3)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got.reshape(-1, 2), want.reshape(-1, 2))


def test_symmetric_edges_large_thread_invariant(rng):
    n = 50000
    table = rng.integers(-1, n, (n, 9))
    table[::5, 0] = np.arange(0, n, 5)  # self entries
    want = symmetric_edges_ref(table)
    for threads in (1, 2, 7):
        np.testing.assert_array_equal(
            ops.symmetric_edges(table.astype(np.int32), threads=threads), want
        )
    with pytest.raises(InputError, match="indices"):
        ops.symmetric_edges(np.array([[1, 4]], dtype=np.int32))


@pytest.mark.parametrize("k", [8, 16, 5])
def test_symmetric_edges_knn_tables_many_chunks(rng, k):
    # kNN-like tables (mostly mutual, neighbour ids close and far) over many row chunks,
    # with repeated entries (gaps closed after the write), self entries and padding
    n = 90000
    xyz = np.c_[rng.random((n, 2)) * 200, rng.normal(0, 0.3, n)]
    table = ops.knn(xyz[rng.permutation(n)], k, return_distances=False, threads=2)
    table[::97, 1] = table[::97, 0]  # repeats
    table[5::301, -1] = np.arange(5, n, 301)  # self
    table[7::53, 2:] = -1  # padding
    table[n - 3, :] = table[n - 3, 0]  # one row of a single repeated id
    want = symmetric_edges_ref(table)
    for t in (table, table.astype(np.int32)):
        for threads in (1, 2, 3):
            np.testing.assert_array_equal(ops.symmetric_edges(t, threads=threads), want)
    clean = ops.knn(xyz, k, return_distances=False, threads=2)
    np.testing.assert_array_equal(ops.symmetric_edges(clean, threads=2), symmetric_edges_ref(clean))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_knn_graph_equals_knn_then_symmetric_edges(rng, dtype):
    xyz = np.c_[rng.random((6000, 2)) * 30, rng.normal(0, 0.2, 6000)].astype(dtype)
    xyz[::11] = xyz[1::11][: len(xyz[::11])]  # duplicates
    idx = ops.knn(xyz, 16, return_distances=False)
    for kg, dt in ((8, np.int32), (16, np.int64), (1, np.int32), (0, np.int32)):
        nb, edges = ops.knn_graph(xyz, 16, kg, threads=2, index_dtype=dt)
        assert nb.dtype == dt
        np.testing.assert_array_equal(nb, idx)
        want = symmetric_edges_ref(idx[:, :kg]) if kg else np.zeros((0, 2), dtype=np.int64)
        np.testing.assert_array_equal(edges.reshape(-1, 2), want.reshape(-1, 2))
    nb, edges = ops.knn_graph(xyz, 6, 4, max_radius=0.3)
    r_idx = ops.knn(xyz, 6, max_radius=0.3, return_distances=False)
    np.testing.assert_array_equal(nb, r_idx)
    np.testing.assert_array_equal(edges, symmetric_edges_ref(r_idx[:, :4]))
    with pytest.raises(InputError, match="k_graph"):
        ops.knn_graph(xyz, 4, 5)
    nb, edges = ops.knn_graph(np.zeros((1, 3)), 3, 2)
    assert nb.tolist() == [[-1, -1, -1]] and edges.shape == (0, 2)


def test_knn_graph_int32_edges_equal_int64_edges(rng):
    xyz = np.c_[rng.random((5000, 2)) * 20, rng.normal(0, 0.1, 5000)].astype(np.float32)
    xyz[7::7] = xyz[3:-4:7]  # duplicates
    for kg, dt in ((8, np.int32), (12, np.int64), (0, np.int32)):
        for threads in (1, 2):
            nb64, e64 = ops.knn_graph(xyz, 12, kg, threads=threads, index_dtype=dt)
            nb32, e32 = ops.knn_graph(
                xyz, 12, kg, threads=threads, index_dtype=dt, edge_dtype=np.int32
            )
            assert e64.dtype == np.int64 and e32.dtype == np.int32
            np.testing.assert_array_equal(nb32, nb64)
            np.testing.assert_array_equal(e32.reshape(-1, 2), e64.reshape(-1, 2))
    with pytest.raises(InputError, match="edge_dtype"):
        ops.knn_graph(xyz, 4, 2, edge_dtype=np.float32)


GF_FIELDS = ("linearity", "planarity", "scattering", "verticality", "normals", "eigenvalues")


def assert_same_features(got, want):
    for name in GF_FIELDS:
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert a.dtype == b.dtype == np.float32 and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name  # bit-identical, signed zeros included


def fused_cases(rng):
    t = rng.random(1500)
    pts = rng.random((500, 3)).astype(np.float32)
    return [
        ("random", rng.random((4000, 3)).astype(np.float32)),
        ("random64", rng.random((3000, 3)) * 20),
        ("surface", np.c_[rng.random((5000, 2)) * 30, rng.normal(0, 0.2, 5000)].astype(np.float32)),
        ("duplicates", np.repeat(pts, 5, axis=0)),
        ("collinear", np.c_[t, 2 * t, -3 * t].astype(np.float32)),
        ("coplanar", np.c_[rng.random((2000, 2)), np.zeros(2000)]),
        ("identical", np.zeros((40, 3), dtype=np.float32)),
        ("utm64", rng.random((3000, 3)) * [200, 200, 30] + [512345.0, 5412345.0, 250.0]),
        (
            "utm32",
            (rng.random((3000, 3)) * [200, 200, 30] + [512345.0, 5412345.0, 250.0]).astype(
                np.float32
            ),
        ),
        ("outliers", np.r_[rng.random((3000, 3)), rng.random((20, 3)) * 1e4].astype(np.float32)),
        ("tiny", rng.random((5, 3)).astype(np.float32)),
        ("one", np.ones((1, 3))),
        ("empty", np.zeros((0, 3), dtype=np.float32)),
    ]


def test_knn_graph_features_equal_geometric_features(rng):
    for name, xyz in fused_cases(rng):
        n = len(xyz)
        for k, kg in ((16, 8), (4, 4), (1, 0)):
            k = max(1, min(k, n - 1))
            kg = min(kg, k)
            for threads in (1, 3):
                for dt in (np.int32, np.int64):
                    nb, edges, gf = ops.knn_graph(
                        xyz, k, kg, threads=threads, index_dtype=dt, features=True
                    )
                    nb2, edges2 = ops.knn_graph(xyz, k, kg, threads=threads, index_dtype=dt)
                    np.testing.assert_array_equal(nb, nb2, err_msg=name)
                    np.testing.assert_array_equal(edges, edges2, err_msg=name)
                    assert_same_features(gf, ops.geometric_features(xyz, nb, threads=threads))
        if n > 10:
            nb, _, gf = ops.knn_graph(xyz, 8, 2, max_radius=0.05, features=True)
            assert_same_features(gf, ops.geometric_features(xyz, nb))
    with pytest.raises(InputError, match="features"):
        ops.knn_graph(np.zeros((4, 3)), 2, 1, features="yes")


@settings(max_examples=40, deadline=None)
@given(
    xyz=hnp.arrays(
        np.float32,
        st.tuples(st.integers(1, 120), st.just(3)),
        elements=st.sampled_from([0.0, 0.5, 1.0, 1.5, 3.0, -2.0, F32(1e-3)]),
    ),
    k=st.integers(1, 12),
    threads=st.integers(1, 3),
)
def test_property_knn_graph_features(xyz, k, threads):
    k = min(k, max(1, len(xyz) - 1))
    nb, _, gf = ops.knn_graph(xyz, k, min(k, 3), threads=threads, features=True)
    np.testing.assert_array_equal(nb, ops.knn_graph(xyz, k, min(k, 3), threads=threads)[0])
    assert_same_features(gf, ops.geometric_features(xyz, nb, threads=threads))
