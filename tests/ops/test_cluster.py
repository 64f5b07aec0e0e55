from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from reference import (
    cluster_grid_edges_ref,
    cluster_superpoints_ref,
    is_connected_partition,
    renumber_by_first_ref,
)


def grid_graph(h, w):
    idx = np.arange(h * w).reshape(h, w)
    return np.concatenate(
        [
            np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
        ]
    )


def knn_graph(xyz, k):
    from scipy.spatial import cKDTree

    _, nn = cKDTree(xyz).query(xyz, k + 1)
    src = np.repeat(np.arange(len(xyz)), k)
    return np.stack([src, nn[:, 1:].reshape(-1)], 1)


def two_planes(rng, n=4000):
    """Ground plane plus a tilted roof: features = scaled xyz + a class-like feature."""
    xy = rng.random((n, 2)) * 20
    roof = xy[:, 0] > 12
    z = np.where(roof, 3 + 0.3 * xy[:, 1], 0.0) + rng.normal(0, 0.02, n)
    xyz = np.column_stack([xy, z])
    feats = np.column_stack([xyz / 8, roof.astype(float)])
    return xyz, feats, roof.astype(np.int64)


# ---------------------------------------------------------------- exactness against brute force


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize(
    "knobs",
    [
        dict(),
        dict(size_exponent=0.5),
        dict(size_exponent=-0.7, boundary_weight=0.05),
        dict(boundary_weight=0.3),
        dict(boundary_exponent=1.0),
        dict(boundary_exponent=0.5, size_exponent=0.3),
    ],
)
def test_matches_bruteforce_greedy(seed, knobs):
    rng = np.random.default_rng(seed)
    n = 40
    edges = np.concatenate([grid_graph(5, 8), rng.integers(0, n, (10, 2))])
    feats = rng.normal(size=(n, 3))
    weights = rng.integers(1, 5, n).astype(float)
    for target in (1, 5, 17):
        got = ops.cluster_superpoints(edges, feats, weights=weights, n_superpoints=target, **knobs)
        ref = cluster_superpoints_ref(edges, feats, weights, n_superpoints=target, **knobs)
        np.testing.assert_array_equal(got, ref, err_msg=f"target={target}")
    # regularization stop
    got = ops.cluster_superpoints(edges, feats, regularization=0.8, **knobs)
    np.testing.assert_array_equal(
        got, cluster_superpoints_ref(edges, feats, regularization=0.8, **knobs)
    )


@settings(max_examples=30)
@given(
    st.integers(1, 25), st.integers(0, 60), st.integers(1, 30), st.integers(0, 2**31), st.booleans()
)
def test_property_bruteforce_and_invariants(n, e, target, seed, ties):
    rng = np.random.default_rng(seed)
    edges = rng.integers(0, n, (e, 2))
    # integer features create many exact ties: the tie-break must still agree
    feats = rng.integers(0, 3, (n, 2)).astype(float) if ties else rng.normal(size=(n, 2))
    got = ops.cluster_superpoints(edges, feats, n_superpoints=target)
    np.testing.assert_array_equal(got, cluster_superpoints_ref(edges, feats, n_superpoints=target))
    assert is_connected_partition(edges, got)
    n_comp = len(np.unique(ops.cluster_superpoints(edges, feats, n_superpoints=1)))
    assert got.max() + 1 == max(min(target, n), n_comp)


# ---------------------------------------------------------------- properties on larger graphs


@pytest.mark.parametrize("target", [10, 137, 1000])
def test_knn_graph_count_connectivity_threads(rng, target):
    xyz, feats, _ = two_planes(rng)
    edges = knn_graph(xyz, 8)
    a = ops.cluster_superpoints(edges, feats, n_superpoints=target, threads=1)
    assert a.dtype == np.int64 and a.shape == (len(xyz),)
    assert a.max() + 1 == target  # exact stop on a connected graph
    assert is_connected_partition(edges, a)
    np.testing.assert_array_equal(a, renumber_by_first_ref(a))
    for t in (2, 4):
        np.testing.assert_array_equal(
            a, ops.cluster_superpoints(edges, feats, n_superpoints=target, threads=t)
        )
    np.testing.assert_array_equal(
        a, ops.cluster_superpoints(edges, feats, n_superpoints=target, threads=1)
    )


def test_respects_feature_boundary(rng):
    xyz, feats, roof = two_planes(rng)
    edges = knn_graph(xyz, 8)
    sp = ops.cluster_superpoints(edges, feats, n_superpoints=40)
    # every superpoint is pure: the feature jump is far more costly than spatial spread
    for s in range(sp.max() + 1):
        assert len(np.unique(roof[sp == s])) == 1


def test_float32_float64_torch_and_weights(rng):
    xyz, feats, _ = two_planes(rng, 1500)
    edges = knn_graph(xyz, 6)
    a = ops.cluster_superpoints(edges, feats, n_superpoints=50)
    b = ops.cluster_superpoints(edges, feats.astype(np.float32), n_superpoints=50)
    assert b.max() + 1 == 50 and is_connected_partition(edges, b)
    # float32 means round differently but the partition stays close
    overlap = np.zeros((a.max() + 1, b.max() + 1), np.int64)
    np.add.at(overlap, (a, b), 1)
    assert overlap.max(0).sum() > 0.8 * len(a)
    torch = pytest.importorskip("torch")
    t = ops.cluster_superpoints(torch.from_numpy(edges), torch.from_numpy(feats), n_superpoints=50)
    np.testing.assert_array_equal(a, t)
    # doubling every weight doubles every key: same partition
    w = np.full(len(xyz), 2.0)
    np.testing.assert_array_equal(
        a, ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=50)
    )
    # edge weights only matter through the boundary term
    ew = rng.random(len(edges))
    np.testing.assert_array_equal(
        a, ops.cluster_superpoints(edges, feats, edge_weights=ew, n_superpoints=50)
    )
    c = ops.cluster_superpoints(
        edges, feats, edge_weights=ew, boundary_weight=0.01, n_superpoints=50
    )
    assert c.max() + 1 == 50 and is_connected_partition(edges, c)


def test_regularization_monotone(rng):
    xyz, feats, _ = two_planes(rng, 2000)
    edges = knn_graph(xyz, 6)
    counts = [
        ops.cluster_superpoints(edges, feats, regularization=r).max() + 1
        for r in (1e-4, 1e-3, 1e-2, 1e-1)
    ]
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]
    # both given: the first stop wins
    both = ops.cluster_superpoints(edges, feats, regularization=1e-1, n_superpoints=counts[-1] + 20)
    assert both.max() + 1 == counts[-1] + 20
    both = ops.cluster_superpoints(edges, feats, regularization=1e-4, n_superpoints=5)
    assert both.max() + 1 == counts[0]


# ---------------------------------------------------------------- degenerate inputs


def test_degenerate():
    assert ops.cluster_superpoints(np.zeros((0, 2)), np.zeros((0, 3)), n_superpoints=5).shape == (
        0,
    )
    assert ops.cluster_superpoints(
        np.zeros((0, 2)), np.zeros((1, 3)), n_superpoints=5
    ).tolist() == [0]
    # no edges: nothing can merge, every node is its own component
    assert ops.cluster_superpoints([], np.zeros((4, 2)), n_superpoints=1).tolist() == [0, 1, 2, 3]
    # disconnected graph: components are a floor on the count
    edges = np.array([[0, 1], [1, 2], [3, 4]])
    assert ops.cluster_superpoints(edges, np.zeros((6, 1)), n_superpoints=1).tolist() == [
        0,
        0,
        0,
        1,
        1,
        2,
    ]
    # identical features: ties broken by id, still exact and connected
    e = grid_graph(10, 10)
    sp = ops.cluster_superpoints(e, np.ones((100, 4)), n_superpoints=7)
    assert sp.max() + 1 == 7 and is_connected_partition(e, sp)
    np.testing.assert_array_equal(
        sp, cluster_superpoints_ref(e, np.ones((100, 4)), n_superpoints=7)
    )
    # self-loops and duplicated / reversed edges
    e2 = np.concatenate([e, e[:, ::-1], np.stack([np.arange(100)] * 2, 1)])
    sp2 = ops.cluster_superpoints(e2, np.ones((100, 4)), n_superpoints=7)
    assert sp2.max() + 1 == 7 and is_connected_partition(e, sp2)
    # target above the node count: nothing merges
    assert ops.cluster_superpoints(e, np.zeros((100, 1)), n_superpoints=1000).tolist() == list(
        range(100)
    )
    # zero columns
    assert ops.cluster_superpoints(e, np.zeros((100, 0)), n_superpoints=3).max() == 2


# ---------------------------------------------------------------- grid


def test_cluster_grid_matches_graph_version(rng):
    h, w = 30, 40
    img = rng.random((h, w, 3))
    img[:, 20:, 0] += 3.0
    mask = rng.random((h, w)) > 0.2
    out = ops.cluster_grid(img, n_segments=25, mask=mask)
    assert out.shape == (h, w) and out.dtype == np.int64
    assert (out[~mask] == -1).all() and (out[mask] >= 0).all()
    e, node = cluster_grid_edges_ref(h, w, mask)
    flat = img.reshape(-1, 3)[mask.reshape(-1)]
    ref = ops.cluster_superpoints(e, flat, n_superpoints=25)
    np.testing.assert_array_equal(out[mask], ref)
    # no segment crosses the strong vertical edge at column 20
    for s in range(out.max() + 1):
        cols = np.nonzero(out == s)[1]
        assert cols.max() < 20 or cols.min() >= 20
    full = ops.cluster_grid(img[:, :, 0], n_segments=10, threads=2)
    assert full.max() + 1 == 10
    np.testing.assert_array_equal(full, ops.cluster_grid(img[:, :, :1], n_segments=10, threads=1))
    e_full, _ = cluster_grid_edges_ref(h, w)
    assert is_connected_partition(e_full, full.reshape(-1))


def test_cluster_grid_degenerate():
    assert ops.cluster_grid(np.zeros((0, 5, 2)), n_segments=3).shape == (0, 5)
    assert (
        ops.cluster_grid(np.zeros((3, 3)), n_segments=3, mask=np.zeros((3, 3), bool)).tolist()
        == [[-1] * 3] * 3
    )
    img = np.full((2, 2), np.nan)
    m = np.array([[True, False], [False, False]])
    assert ops.cluster_grid(np.where(m, 0.0, img), n_segments=1, mask=m).tolist() == [
        [0, -1],
        [-1, -1],
    ]


# ---------------------------------------------------------------- bad input


def test_bad_input():
    e, f = np.array([[0, 1], [1, 2]]), np.zeros((3, 2))
    with pytest.raises(InputError, match="features"):
        ops.cluster_superpoints(e, np.array([[0.0, np.nan]] * 3), n_superpoints=2)
    with pytest.raises(InputError, match="features"):
        ops.cluster_superpoints(e, np.zeros(3), n_superpoints=2)
    with pytest.raises(InputError, match="edges"):
        ops.cluster_superpoints(np.array([[0, 3]]), f, n_superpoints=2)
    with pytest.raises(InputError, match="edges"):
        ops.cluster_superpoints(np.array([[0, -1]]), f, n_superpoints=2)
    with pytest.raises(InputError, match="edges"):
        ops.cluster_superpoints(np.array([0, 1, 2]), f, n_superpoints=2)
    with pytest.raises(InputError, match="weights"):
        ops.cluster_superpoints(e, f, weights=np.ones(2), n_superpoints=2)
    with pytest.raises(InputError, match="weights"):
        ops.cluster_superpoints(e, f, weights=np.array([1.0, 0.0, 1.0]), n_superpoints=2)
    with pytest.raises(InputError, match="edge_weights"):
        ops.cluster_superpoints(e, f, edge_weights=np.ones(3), n_superpoints=2)
    with pytest.raises(InputError, match="edge_weights"):
        ops.cluster_superpoints(e, f, edge_weights=np.array([1.0, -1.0]), n_superpoints=2)
    for bad in (0, -3, 2.5, "4", True):
        with pytest.raises(InputError, match="n_superpoints"):
            ops.cluster_superpoints(e, f, n_superpoints=bad)
    with pytest.raises(InputError, match="neither"):
        ops.cluster_superpoints(e, f)
    for bad in (-1.0, np.nan, np.inf, "x"):
        with pytest.raises(InputError, match="regularization"):
            ops.cluster_superpoints(e, f, regularization=bad)
    with pytest.raises(InputError, match="size_exponent"):
        ops.cluster_superpoints(e, f, n_superpoints=2, size_exponent=np.nan)
    with pytest.raises(InputError, match="boundary_weight"):
        ops.cluster_superpoints(e, f, n_superpoints=2, boundary_weight=-1)
    with pytest.raises(InputError, match="boundary_exponent"):
        ops.cluster_superpoints(e, f, n_superpoints=2, boundary_exponent=-0.5)
    with pytest.raises(InputError, match="threads"):
        ops.cluster_superpoints(e, f, n_superpoints=2, threads=-1)
    with pytest.raises(InputError, match="image"):
        ops.cluster_grid(np.zeros((2, 2, 2, 2)), n_segments=2)
    with pytest.raises(InputError, match="image"):
        ops.cluster_grid(np.full((2, 2), np.nan), n_segments=2)
    with pytest.raises(InputError, match="mask"):
        ops.cluster_grid(np.zeros((2, 2)), n_segments=2, mask=np.ones((3, 2), bool))
    with pytest.raises(InputError, match="n_segments"):
        ops.cluster_grid(np.zeros((2, 2)), n_segments=0)
    with pytest.raises(InputError, match="neither"):
        ops.cluster_grid(np.zeros((2, 2)))


# -------------------------------------------- real scan (skipped without ../shared/data)


def test_real_als_tile_quality(shared_data):
    """The recommended geometric recipe on a real IGN LiDAR HD tile beats the README baselines'
    OOA and BR at ~1050 superpoints (0.05 m voxels, k=20 graph, tolerance 1)."""
    laspy = pytest.importorskip("laspy")
    las = laspy.read(
        shared_data / "ign_lidarhd" / "pdaltools__test_data_77055_627755_LA93_IGN69.laz"
    )
    xyz = np.stack([las.x, las.y, las.z], 1)
    xyz = xyz - np.floor(xyz.min(0))
    lut = np.full(256, -1, np.int64)
    lut[2], lut[[3, 4, 5]], lut[6] = 0, 1, 2
    grid = ops.voxelize(xyz, 0.05)
    p = grid.means
    lab = ops.voxel_majority(lut[np.asarray(las.classification)], grid)
    nn, _ = ops.knn(p, 20)
    gf = ops.geometric_features(p, nn)
    geo = np.column_stack([gf.linearity, gf.planarity, gf.scattering, gf.verticality]).astype(
        np.float64
    )
    geo = (geo + geo[nn].sum(1)) / 21.0  # one smoothing pass over the neighbours
    # height above the lowest point of the 3x3 block of 3 m cells around each point, clipped at 2 m
    cell = np.floor(p[:, :2] / 3.0).astype(np.int64)
    h, w = cell.max(0) + 1
    zmin = np.full(h * w, np.inf)
    np.minimum.at(zmin, cell[:, 0] * w + cell[:, 1], p[:, 2])
    pad = np.pad(zmin.reshape(h, w), 1, constant_values=np.inf)
    ground = np.min([pad[i : i + h, j : j + w] for i in range(3) for j in range(3)], 0)
    elev = np.minimum(p[:, 2] - ground[cell[:, 0], cell[:, 1]], 2.0)
    feats = np.column_stack([p / 64.0, geo, elev])
    src = np.repeat(np.arange(len(p)), 20)
    edges = np.stack([src, nn.reshape(-1)], 1)
    sp = ops.cluster_superpoints(edges, feats, n_superpoints=1050)
    assert sp.max() + 1 == 1050
    ooa = ops.oracle_accuracy(lab, sp).ooa
    bm = ops.boundary_metrics(lab, sp, edges)
    # measured 99.06 / 98.33 / 16.19 (OOA / BR / BP)
    assert ooa > 98.5 and bm.recall > 96.0 and bm.precision > 14.0, (ooa, bm.recall, bm.precision)
    # a regular 2-D grid with about as many cells (measured 91.91 / 98.27 / 12.87) is far less
    # pure and less precise
    side = np.sqrt(np.ptp(p[:, 0]) * np.ptp(p[:, 1]) / 1050)
    cells = np.unique(np.floor(p[:, :2] / side).astype(np.int64), axis=0, return_inverse=True)[
        1
    ].reshape(-1)
    g_ooa = ops.oracle_accuracy(lab, cells).ooa
    g_bm = ops.boundary_metrics(lab, cells, edges)
    assert ooa > g_ooa + 5 and bm.precision > g_bm.precision + 2 and bm.recall > g_bm.recall - 1


# ---------------------------------------------------------------- coarsening pre-phase


def ward_energy(lab, feats, w):
    s = lab.max() + 1
    mass = np.bincount(lab, w, s)
    e = 0.0
    for j in range(feats.shape[1]):
        mu = np.bincount(lab, w * feats[:, j], s) / mass
        e += float((w * (feats[:, j] - mu[lab]) ** 2).sum())
    return e


def spatial_graph(rng, n=6000, k=8):
    """Random points in a slab, class-like step feature, integer weights (like voxel counts)."""
    xyz = rng.random((n, 3)) * [30, 30, 3]
    feats = np.column_stack([xyz / 8, (xyz[:, 0] > 15).astype(float), 0.2 * rng.random(n)])
    w = rng.integers(1, 6, n).astype(float)
    return ops.symmetric_edges(knn_graph(xyz, k)[:, 1].reshape(n, k)), feats, w


@pytest.mark.parametrize("coarsen", [1, 1.5, 2, 4, 8])
@pytest.mark.parametrize("target", [1, 30, 700])
def test_coarsen_count_connectivity_threads(rng, coarsen, target):
    edges, feats, w = spatial_graph(rng)
    a = ops.cluster_superpoints(
        edges, feats, weights=w, n_superpoints=target, coarsen=coarsen, threads=1
    )
    assert a.max() + 1 == target
    assert is_connected_partition(edges, a)
    np.testing.assert_array_equal(a, renumber_by_first_ref(a))
    for t in (2, 3):
        b = ops.cluster_superpoints(
            edges, feats, weights=w, n_superpoints=target, coarsen=coarsen, threads=t
        )
        np.testing.assert_array_equal(a, b)
    # float32 features and unsorted / duplicated / reversed edges give a valid result too
    e2 = np.concatenate([edges[::-1], edges[:100, ::-1]])
    c = ops.cluster_superpoints(
        e2, feats.astype(np.float32), weights=w, n_superpoints=target, coarsen=coarsen
    )
    assert c.max() + 1 == target and is_connected_partition(edges, c)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    "knobs",
    [{}, {"size_exponent": 0.5}, {"boundary_weight": 0.01}, {"edge_weights": True}],
)
def test_width8_kernels_match_generic_width(rng, dtype, knobs):
    """8 features take the fixed-width paths (best partners, SSE2 float distance); a zero 9th
    column leaves every key unchanged (the squares are summed in index order), so the
    generic-width paths must give the same labels, for any thread count."""
    edges, feats, w = spatial_graph(rng, n=5000)
    f8 = np.column_stack([feats, 0.3 * rng.random((len(feats), 3))]).astype(dtype)
    assert f8.shape[1] == 8
    f9 = np.column_stack([f8, np.zeros(len(f8), dtype)])
    kw = dict(knobs)
    if kw.pop("edge_weights", False):
        kw["edge_weights"] = rng.integers(1, 4, len(edges)).astype(float) / 3  # weighted rows
    for target in (40, 400):
        a = ops.cluster_superpoints(
            edges, f8, weights=w, n_superpoints=target, coarsen=2, threads=1, **kw
        )
        assert a.max() + 1 == target and is_connected_partition(edges, a)
        np.testing.assert_array_equal(
            a,
            ops.cluster_superpoints(
                edges, f9, weights=w, n_superpoints=target, coarsen=2, threads=1, **kw
            ),
        )
        for t in (2, 3):
            np.testing.assert_array_equal(
                a,
                ops.cluster_superpoints(
                    edges, f8, weights=w, n_superpoints=target, coarsen=2, threads=t, **kw
                ),
            )
        # the exact greedy (same distance function) too
        np.testing.assert_array_equal(
            ops.cluster_superpoints(edges, f8, weights=w, n_superpoints=target, **kw),
            ops.cluster_superpoints(edges, f9, weights=w, n_superpoints=target, **kw),
        )


@pytest.mark.parametrize("coarsen", [0, 2])
def test_int32_edges_match_int64(rng, coarsen):
    """int32 (E, 2) edges are read in place (no int64 copy) and give the same result, for
    sorted unique edges (the fast path), unsorted / duplicated / reversed ones, with edge
    weights, and in range checks."""
    edges, feats, w = spatial_graph(rng)
    e2 = np.concatenate([edges[::-1], edges[:100, ::-1]])
    ew = rng.random(len(e2)) + 0.5
    for e, kw in ((edges, {}), (e2, {}), (e2, {"edge_weights": ew})):
        for t in (1, 2, 3):
            a = ops.cluster_superpoints(
                e, feats, weights=w, n_superpoints=50, coarsen=coarsen, threads=t, **kw
            )
            b = ops.cluster_superpoints(
                e.astype(np.int32),
                feats,
                weights=w,
                n_superpoints=50,
                coarsen=coarsen,
                threads=t,
                **kw,
            )
            np.testing.assert_array_equal(a, b)
    bad = edges.astype(np.int32)
    bad[5, 1] = len(w)
    with pytest.raises(InputError, match="edges"):
        ops.cluster_superpoints(bad, feats, n_superpoints=5, coarsen=coarsen)
    bad[5, 1] = -1
    with pytest.raises(InputError, match="edges"):
        ops.cluster_superpoints(bad, feats, n_superpoints=5, coarsen=coarsen)
    # non-contiguous int32 still works (converted)
    e3 = np.asfortranarray(edges.astype(np.int32))
    np.testing.assert_array_equal(
        ops.cluster_superpoints(e3, feats, weights=w, n_superpoints=50, coarsen=coarsen),
        ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=50, coarsen=coarsen),
    )


@pytest.mark.parametrize("seed", range(3))
def test_coarsen_quality_close_to_exact(seed):
    rng = np.random.default_rng(seed)
    edges, feats, w = spatial_graph(rng, n=8000)
    for target in (40, 400):
        exact = ward_energy(
            ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=target), feats, w
        )
        # measured (3 seeds): within 1.8 %, except 5.5 % once at target 40 (200 nodes per
        # superpoint: the early satellite merges of the coarse phase cost most there)
        for coarsen, tol in ((1, 1.07), (2, 1.07), (8, 1.07)):
            lab = ops.cluster_superpoints(
                edges, feats, weights=w, n_superpoints=target, coarsen=coarsen
            )
            assert ward_energy(lab, feats, w) <= tol * exact, (target, coarsen)
    # pure random features (no spatial coherence at all) are the hard case: measured <= 6.6 %
    feats = rng.normal(size=(len(w), 4))
    exact = ward_energy(
        ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=300), feats, w
    )
    lab = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=300, coarsen=2)
    assert ward_energy(lab, feats, w) <= 1.08 * exact


def test_coarsen_segment_like_graph(rng):
    """Voxel graph + geometric descriptors as overseg.segment builds them."""
    from overseg._pipeline import geometric_descriptors
    from overseg.synthetic import generate_scene

    pc = generate_scene("urban", n_points=60_000, seed=1)
    grid = ops.voxelize(np.asarray(pc.xyz, dtype=np.float64), 0.1)
    local = np.ascontiguousarray(grid.means - grid.means.min(0), dtype=np.float32)
    nn, _ = ops.knn(local, 16)
    edges = ops.symmetric_edges(np.ascontiguousarray(nn[:, :8]))
    desc = geometric_descriptors(local, nn, None, spatial_scale=30.0)
    w = grid.counts.astype(np.float64)
    target = max(2, len(w) // 60)
    exact = ops.cluster_superpoints(edges, desc, weights=w, n_superpoints=target)
    e0 = ward_energy(exact, desc.astype(np.float64), w)
    for coarsen in (2, 4):
        lab = ops.cluster_superpoints(
            edges, desc, weights=w, n_superpoints=target, coarsen=coarsen, threads=2
        )
        n_comp = len(np.unique(ops.cluster_superpoints(edges, desc, n_superpoints=1)))
        assert lab.max() + 1 == max(target, n_comp) and is_connected_partition(edges, lab)
        # measured <= 0.8 % (+12 % before the global key limit of the coarse rounds)
        assert ward_energy(lab, desc.astype(np.float64), w) <= 1.02 * e0


@pytest.mark.parametrize("reg", [1e-3, 1e-2, 0.05])
def test_coarsen_regularization_only_merges_below(rng, reg):
    edges, feats, w = spatial_graph(rng, n=3000)
    lab = ops.cluster_superpoints(edges, feats, weights=w, regularization=reg, coarsen=2)
    assert is_connected_partition(edges, lab)
    exact = ops.cluster_superpoints(edges, feats, weights=w, regularization=reg)
    # same stop rule: every pair of adjacent superpoints left costs more than reg; the
    # count stays close to the exact greedy's
    s = lab.max() + 1
    mass = np.bincount(lab, w, s)
    mu = (
        np.stack([np.bincount(lab, w * feats[:, j], s) for j in range(feats.shape[1])], 1)
        / mass[:, None]
    )
    a, b = lab[edges[:, 0]], lab[edges[:, 1]]
    m = a != b
    a, b = a[m], b[m]
    key = mass[a] * mass[b] / (mass[a] + mass[b]) * ((mu[a] - mu[b]) ** 2).sum(1)
    assert key.min() > reg
    # no superpoint contains an internal merge above reg: its Ward energy rise is bounded by
    # (size - 1) * reg
    internal = np.bincount(lab, minlength=s) - 1
    rise = np.zeros(s)
    for j in range(feats.shape[1]):
        rise += np.bincount(lab, w * (feats[:, j] - mu[lab, j]) ** 2, s)
    assert (rise <= internal * reg + 1e-9).all()
    assert abs(s - (exact.max() + 1)) <= 0.05 * (exact.max() + 1) + 2
    np.testing.assert_array_equal(
        lab,
        ops.cluster_superpoints(edges, feats, weights=w, regularization=reg, coarsen=2, threads=3),
    )


def test_coarsen_degenerate():
    kw = dict(coarsen=2)
    assert ops.cluster_superpoints(
        np.zeros((0, 2)), np.zeros((1, 3)), n_superpoints=5, **kw
    ).tolist() == [0]
    assert ops.cluster_superpoints([], np.zeros((4, 2)), n_superpoints=1, **kw).tolist() == [
        0,
        1,
        2,
        3,
    ]
    assert ops.cluster_superpoints([], np.zeros((4, 2)), regularization=1.0, **kw).tolist() == [
        0,
        1,
        2,
        3,
    ]
    edges = np.array([[0, 1], [1, 2], [3, 4]])
    assert ops.cluster_superpoints(edges, np.zeros((6, 1)), n_superpoints=1, **kw).tolist() == [
        0,
        0,
        0,
        1,
        1,
        2,
    ]
    # many components: the count floor is the number of components
    e = np.stack([np.arange(0, 1000, 2), np.arange(1, 1000, 2)], 1)
    lab = ops.cluster_superpoints(
        e, np.random.default_rng(0).random((1000, 2)), n_superpoints=10, **kw
    )
    np.testing.assert_array_equal(lab, np.arange(1000) // 2)
    # identical features (all ties), duplicates and self-loops, huge weights
    g = grid_graph(20, 20)
    e2 = np.concatenate([g, g[:, ::-1], np.stack([np.arange(400)] * 2, 1)])
    for w in (None, np.full(400, 1e12), np.where(np.arange(400) % 7 == 0, 1e15, 1.0)):
        lab = ops.cluster_superpoints(e2, np.ones((400, 3)), weights=w, n_superpoints=9, **kw)
        assert lab.max() + 1 == 9 and is_connected_partition(g, lab)
    # coarsen ratios at / above the node count skip the pre-phase: identical to exact
    f = np.random.default_rng(1).random((400, 2))
    np.testing.assert_array_equal(
        ops.cluster_superpoints(g, f, n_superpoints=50, coarsen=8),
        ops.cluster_superpoints(g, f, n_superpoints=50),
    )
    np.testing.assert_array_equal(
        ops.cluster_superpoints(g, f, n_superpoints=50, coarsen=0),
        ops.cluster_superpoints(g, f, n_superpoints=50),
    )
    for bad in (0.5, -1, np.nan, np.inf, "2", True):
        with pytest.raises(InputError, match="coarsen"):
            ops.cluster_superpoints(g, f, n_superpoints=5, coarsen=bad)
