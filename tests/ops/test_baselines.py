import numpy as np
import pytest
from overseg import baselines, ops
from overseg.errors import InputError
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def n_pieces(edges, labels):
    """Connected pieces of the subgraphs induced by each label."""
    n = len(labels)
    same = labels[edges[:, 0]] == labels[edges[:, 1]]
    e = edges[same]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[0]


@pytest.fixture(scope="module")
def small_scene():
    synthetic = pytest.importorskip("overseg.synthetic")
    c = synthetic.generate_scene("urban", n_points=20_000, seed=4, extent=(30.0, 30.0))
    return c.xyz - c.xyz.min(axis=0)


@pytest.fixture(scope="module")
def scene():
    synthetic = pytest.importorskip("overseg.synthetic")
    c = synthetic.generate_scene("urban", n_points=60_000, seed=3, extent=(40.0, 40.0))
    return c.xyz - c.xyz.min(axis=0)


def steps_scene(n=30_000, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * 30
    z = np.where(xy[:, 0] > 15, 5.0, 0.0) + rng.normal(0, 0.01, n)
    return np.c_[xy, z]


def test_voxel_adjacency_matches_bruteforce():
    rng = np.random.default_rng(1)
    c = np.unique(rng.integers(0, 6, size=(150, 3)), axis=0).astype(np.int32)
    e = ops.voxel_adjacency(c)
    d = np.abs(c[:, None, :] - c[None, :, :]).max(axis=2)
    i, j = np.nonzero((d == 1) & (np.arange(len(c))[:, None] < np.arange(len(c))[None, :]))
    np.testing.assert_array_equal(e, np.stack([i, j], axis=1))


def test_vccs_connected_and_count_knob():
    p = steps_scene()
    g = ops.voxelize(p, 0.2)
    counts = []
    for sr in (1.0, 2.0, 4.0):
        lab = ops.vccs(g.means - g.origin, g.coords, voxel_resolution=0.2, seed_resolution=sr)
        assert lab.shape == (g.n_voxels,) and lab.min() == 0
        k = lab.max() + 1
        assert len(np.unique(lab)) == k
        assert n_pieces(ops.voxel_adjacency(g.coords), lab) == k  # every supervoxel 26-connected
        counts.append(k)
    assert counts[0] > counts[1] > counts[2]
    # flat plane area 900 m^2 (+ the step wall): about area / seed^2 supervoxels
    assert 0.5 * 900 / 4 < counts[1] < 2.0 * 900 / 4


def test_vccs_boundary_follows_step():
    # normal term: the step's vertical wall is absent (no points), but the two heights are
    # not 26-adjacent, so no supervoxel may span both levels
    p = steps_scene()
    lab = baselines.vccs(p, seed_resolution=3.0)
    hi = p[:, 2] > 2.5
    assert not (set(np.unique(lab[hi])) & set(np.unique(lab[~hi])))


def test_vccs_thread_invariant_and_colors():
    p = steps_scene(8000)
    col = np.tile(np.where(p[:, 1:2] > 15, 255, 0), (1, 3))
    a = baselines.vccs(p, seed_resolution=2.0, colors=col, threads=1)
    b = baselines.vccs(p, seed_resolution=2.0, colors=col, threads=2)
    np.testing.assert_array_equal(a, b)


def test_l0_partition_piecewise_constant():
    # chain of 100 nodes, signal with 3 constant pieces
    f = np.r_[np.zeros(30), np.ones(40) * 5, np.ones(30) * 2][:, None].astype(np.float32)
    e = np.stack([np.arange(99), np.arange(1, 100)], axis=1)
    lab = ops.l0_partition(f, e, reg_strength=1.0)
    np.testing.assert_array_equal(lab, np.r_[np.zeros(30), np.ones(40), np.full(30, 2)])
    # huge regularisation: one component; zero: singletons
    assert ops.l0_partition(f, e, reg_strength=1e9).max() == 0
    assert ops.l0_partition(f, e, reg_strength=0.0).max() == 99
    # min_components stops the merge sequence at a count
    assert ops.l0_partition(f, e, reg_strength=1e9, min_components=7).max() + 1 == 7


def test_l0_partition_monotone_and_connected():
    rng = np.random.default_rng(0)
    n = 2000
    p = rng.random((n, 2))
    f = (p[:, :1] > 0.5).astype(np.float32) + rng.normal(0, 0.1, (n, 1)).astype(np.float32)
    # grid-like graph by nearest neighbours (brute force)
    d = ((p[:, None] - p[None]) ** 2).sum(-1)
    nb = np.argsort(d, axis=1)[:, 1:6]
    e = np.stack([np.repeat(np.arange(n), 5), nb.ravel()], axis=1)
    prev = n + 1
    for lam in (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0):
        lab = ops.l0_partition(f, e, reg_strength=lam)
        k = lab.max() + 1
        assert k <= prev
        prev = k
        assert n_pieces(e, lab) == k
    with pytest.raises(InputError, match="reg_strength"):
        ops.l0_partition(f, e, reg_strength=-1.0)
    with pytest.raises(InputError, match="edges"):
        ops.l0_partition(f, e + n, reg_strength=1.0)


def test_grid_counts_cells():
    p = steps_scene(5000)
    lab = baselines.grid(p, cell_size=3.0)
    assert lab.max() + 1 == 100  # 30 m / 3 m squared
    lab3 = baselines.grid(p, cell_size=3.0, mode="3d")
    assert lab3.max() + 1 > 100


def test_bisect_count_hits_target_and_reports_best():
    # a stair-step count function: 1000 / knob^2, rounded
    res = baselines.bisect_count(lambda k: np.arange(int(1000 / k**2)), 250, 0.1, 1.0)
    assert abs(res.count - 250) <= 12 and res.iterations <= 30
    # unreachable tolerance: best seen is returned
    res = baselines.bisect_count(
        lambda k: np.arange(10 if k < 1 else 1000), 500, 0.5, 2.0, max_iter=12
    )
    assert res.count in (10, 1000)


@pytest.mark.parametrize("method", ["grid", "vccs"])
def test_run_count_control(scene, method):
    res = baselines.run(method, scene, 300)
    assert res.labels.shape == (len(scene),)
    assert abs(res.count - 300) <= 0.05 * 300, res
    assert res.count == res.labels.max() + 1


def test_spg_connected_and_count_control(small_scene):
    scene = small_scene
    graph = baselines.spg_graph(scene)
    res = baselines.run("spg", scene, 200)
    assert abs(res.count - 200) <= 10
    vox = baselines.spg(scene, reg_strength=res.knob, _graph=graph)
    lab_vox = np.zeros(graph.grid.n_voxels, dtype=np.int64)
    lab_vox[graph.grid.inverse] = vox
    assert n_pieces(graph.edges, lab_vox) == lab_vox.max() + 1


def test_spg_cut_pursuit_backend_matches_native_scale(small_scene):
    scene = small_scene
    if not baselines.cut_pursuit_available():
        pytest.skip("cut-pursuit-py not installed (optional extra 'spg')")
    graph = baselines.spg_graph(scene)
    lab_cp = baselines.spg(scene, reg_strength=0.1, backend="cut-pursuit", _graph=graph)
    lab_nat = baselines.spg(scene, reg_strength=0.1, backend="native", _graph=graph)
    k_cp, k_nat = lab_cp.max() + 1, lab_nat.max() + 1
    assert 0.33 < k_cp / k_nat < 3.0  # same energy, two solvers: same order of magnitude
    # the regularisation acts (through the edge weights, see the module docstring)
    assert (
        baselines.spg(scene, reg_strength=1.0, backend="cut-pursuit", _graph=graph).max() + 1 < k_cp
    )
    vox = np.zeros(graph.grid.n_voxels, dtype=np.int64)
    vox[graph.grid.inverse] = lab_cp
    assert n_pieces(graph.edges, vox) == k_cp
