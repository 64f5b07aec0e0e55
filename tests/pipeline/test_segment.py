"""overseg.segment: counts, connectivity, inputs (numpy/torch/UTM/features), details, errors."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import overseg
import pytest
from overseg import InputError, Segmentation, segment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def toy_scene(
    n: int = 30000, seed: int = 0, offset=(0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Ground plane, two flat-roofed boxes with walls and a spherical crown; labels 0/1/2."""
    rng = np.random.default_rng(seed)
    n_g, n_b, n_t = n // 2, n // 3, n - n // 2 - n // 3
    g = np.c_[rng.random((n_g, 2)) * 40.0, rng.normal(0.0, 0.02, n_g)]
    roofs = np.c_[
        rng.random((n_b // 2, 2)) * [8.0, 6.0] + [5.0, 5.0], 6.0 + rng.normal(0, 0.02, n_b // 2)
    ]
    t = rng.random(n_b - n_b // 2)
    walls = np.c_[
        5.0 + 8.0 * t, np.full_like(t, 5.0) + rng.normal(0, 0.02, len(t)), rng.random(len(t)) * 6.0
    ]
    d = rng.normal(size=(n_t, 3))
    crown = d / np.linalg.norm(d, axis=1, keepdims=True) * 2.5 * rng.random((n_t, 1)) ** 0.3 + [
        28.0,
        28.0,
        5.0,
    ]
    xyz = np.r_[g, roofs, walls, crown] + np.asarray(offset)
    lab = np.r_[np.zeros(n_g), np.ones(n_b), np.full(n_t, 2)].astype(np.int64)
    return xyz, lab


def assert_connected(det: Segmentation) -> None:
    """Every superpoint is one connected component of the voxel graph restricted to it."""
    vl = det.voxel_labels
    e = det.edges
    same = vl[e[:, 0]] == vl[e[:, 1]]
    m = len(vl)
    g = coo_matrix((np.ones(int(same.sum())), (e[same, 0], e[same, 1])), shape=(m, m))
    ncomp, _ = connected_components(g, directed=False)
    assert ncomp == det.n_superpoints


@pytest.fixture(scope="module")
def scene():
    return toy_scene()


@pytest.mark.parametrize("target", [40, 150, 600])
def test_count_within_ten_percent_and_connected(scene, target):
    xyz, _ = scene
    det = segment(xyz, target, model=None, return_details=True)
    assert isinstance(det, Segmentation)
    assert abs(det.n_superpoints - target) <= 0.1 * target
    lab = det.labels
    assert lab.dtype == np.int64 and lab.shape == (len(xyz),)
    np.testing.assert_array_equal(np.unique(lab), np.arange(det.n_superpoints))
    assert_connected(det)
    # points of one voxel share the voxel's id
    np.testing.assert_array_equal(lab, det.voxel_labels[det.voxel_inverse])


def test_details_are_consistent(scene):
    xyz, _ = scene
    det = segment(xyz, 100, model=None, return_details=True)
    s = det.n_superpoints
    assert det.sizes.sum() == len(xyz) and det.sizes.shape == (s,) and (det.sizes > 0).all()
    ref = (
        np.stack([np.bincount(det.labels, weights=xyz[:, c], minlength=s) for c in range(3)], 1)
        / det.sizes[:, None]
    )
    np.testing.assert_allclose(det.centroids, ref, atol=1e-6)
    assert det.centroids.dtype == np.float64
    assert {"voxelize", "knn", "descriptors", "cluster", "propagate", "total"} <= set(det.timings)
    assert det.mode == "geometric"
    assert (
        det.edges.ndim == 2
        and det.edges.shape[1] == 2
        and (det.edges[:, 0] < det.edges[:, 1]).all()
    )


def test_superpoints_follow_structure(scene):
    xyz, lab = scene
    ids = segment(xyz, 150, model=None)
    # oracle accuracy: share of points agreeing with their superpoint's majority class
    s = ids.max() + 1
    counts = np.zeros((s, 3))
    np.add.at(counts, (ids, lab), 1)
    ooa = counts.max(axis=1).sum() / len(ids)
    assert ooa > 0.97


def test_deterministic_and_thread_independent(scene):
    xyz, _ = scene
    a = segment(xyz, 120, model=None, threads=1)
    b = segment(xyz, 120, model=None, threads=2)
    c = segment(xyz, 120, model=None, threads=2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(b, c)


def test_float32_utm_coordinates():
    xyz, _ = toy_scene(20000, seed=1, offset=(770000.0, 6277000.0, 120.0))
    det64 = segment(xyz, 100, model=None, return_details=True)
    det32 = segment(xyz.astype(np.float32), 100, model=None, return_details=True)
    for det in (det64, det32):
        assert abs(det.n_superpoints - 100) <= 10
        assert_connected(det)
    # centroids stay in the input frame with float64 precision
    assert np.abs(det64.centroids[:, 0] - 770020.0).max() < 30.0
    np.testing.assert_allclose(det64.origin[:2] // 1000, [770, 6277])


def test_torch_input_matches_numpy(scene):
    torch = pytest.importorskip("torch")
    xyz, _ = scene
    a = segment(xyz.astype(np.float32), 80, model=None)
    b = segment(torch.from_numpy(xyz.astype(np.float32)), 80, model=None)
    np.testing.assert_array_equal(a, b)


def test_features_as_columns_or_argument(scene):
    xyz, lab = scene
    intensity = lab * 100.0 + np.random.default_rng(0).normal(0, 5, len(lab))
    a = segment(np.c_[xyz, intensity], 100, model=None)
    b = segment(xyz, 100, model=None, features=intensity)
    np.testing.assert_array_equal(a, b)
    assert abs(a.max() + 1 - 100) <= 10


def test_default_resolution_scales_with_area():
    small, _ = toy_scene(20000, seed=2)
    s_small = segment(small, model=None).max() + 1
    big = np.r_[small, small + [50.0, 0, 0], small + [0, 50.0, 0], small + [50.0, 50.0, 0]]
    s_big = segment(big, model=None).max() + 1
    assert 3.2 * s_small <= s_big <= 4.8 * s_small
    coarse = segment(small, model=None, resolution=4.0).max() + 1
    assert coarse < s_small


def test_empty_and_tiny_inputs():
    for empty in (np.zeros((0, 3)), np.zeros((0, 3), np.float32)):
        out = segment(empty, model=None)
        assert out.dtype == np.int64 and out.shape == (0,)
        det = segment(empty, 10, model=None, return_details=True)
        assert det.n_superpoints == 0 and det.centroids.shape == (0, 3)
    np.testing.assert_array_equal(segment(np.array([[1.0, 2.0, 3.0]]), model=None), [0])
    two = segment(np.array([[0.0, 0, 0], [5.0, 0, 0]]), 2, model=None)
    assert sorted(two.tolist()) == [0, 1]
    # more superpoints requested than voxels: one per voxel, with a warning
    with pytest.warns(RuntimeWarning, match="exceeds"):
        few = segment(np.random.default_rng(0).random((50, 3)) * 10, 1000, model=None)
    assert few.max() + 1 == len(np.unique(few)) <= 50


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((10, 2)), "points: expected shape"),
        (np.zeros(10), "points: expected shape"),
        (np.array([[0.0, 0.0, np.nan]] * 5), "finite"),
        (np.array([[0.0, np.inf, 0.0]] * 5), "finite"),
        ("not points", "points"),
    ],
)
def test_bad_points(bad, match):
    with pytest.raises(InputError, match=match):
        segment(bad, 5, model=None)


def test_bad_parameters(scene):
    xyz, _ = scene
    with pytest.raises(InputError, match="n_superpoints"):
        segment(xyz, 0, model=None)
    with pytest.raises(InputError, match="n_superpoints"):
        segment(xyz, 2.5, model=None)
    with pytest.raises(InputError, match="voxel_size"):
        segment(xyz, 10, voxel_size=-1, model=None)
    with pytest.raises(InputError, match="threads"):
        segment(xyz, 10, threads=-2, model=None)
    with pytest.raises(InputError, match="features"):
        segment(xyz, 10, features=np.ones(5), model=None)
    with pytest.raises(InputError, match="model"):
        segment(xyz, 10, model="/nonexistent/weights.pt")


def test_default_model_falls_back_loudly(scene):
    xyz, _ = scene
    try:
        from overseg import model as model_mod

        model_mod.load_model("default")
        available = True
    except (ImportError, FileNotFoundError, AttributeError):
        available = False
    if available:
        det = segment(xyz[:5000], 20, model="default", return_details=True)
        assert det.mode == "model"
        return
    with pytest.warns(RuntimeWarning, match="falling back to geometric"):
        det = segment(xyz[:5000], 20, model="default", return_details=True)
    assert det.mode == "geometric"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        segment(xyz[:5000], 20, model=None)  # geometric mode asked for: no warning


def test_package_exports():
    assert overseg.segment is segment
    assert overseg.choose_voxel_size(np.zeros((3, 3))) in overseg.SegmentConfig().auto_voxel_sizes
    # no module shadows the function: overseg.segment and overseg.pipeline.segment are it
    assert "overseg.segment" not in sys.modules and "overseg.pipeline.segment" not in sys.modules
    assert overseg.pipeline.segment is segment
    assert issubclass(overseg.InputError, ValueError)
    assert isinstance(overseg.__version__, str)
    assert callable(overseg.load) and callable(overseg.save)


@pytest.mark.slow
def test_model_object_mode(scene):
    pytest.importorskip("torch")
    from overseg import model as model_mod

    net = model_mod.build_model(backbone="ptv3", preset="tiny")
    xyz, _ = scene
    det = segment(xyz[:8000], 50, model=net, return_details=True)
    assert det.mode == "model"
    assert abs(det.n_superpoints - 50) <= 5
    assert_connected(det)


def test_point_cloud_input(scene):
    from overseg.io import PointCloud

    xyz, lab = scene
    cloud = PointCloud(xyz, attributes={"intensity": lab.astype(np.uint16)}, labels=lab)
    np.testing.assert_array_equal(segment(cloud, 60, model=None), segment(xyz, 60, model=None))


@pytest.mark.parametrize("resolution", [0.5, 1.0, 1.5, 2.0, 3.0, 0.7])
def test_area_and_default_count_match_the_two_pass_definitions(resolution):
    from overseg import pipeline as seg_mod
    from overseg.config import DEFAULT_CONFIG as cfg

    xyz, _ = toy_scene(20000, seed=3, offset=(500000.0, 5000000.0, 40.0))
    grid = overseg.ops.voxelize(xyz, 0.1)
    local = np.ascontiguousarray(grid.means - grid.origin, dtype=np.float32)
    area, count = seg_mod.area_and_default_count(local, resolution, None, cfg, 2)
    assert (
        area
        == seg_mod.surface_area(local)
        == overseg.ops.voxelize(local, cfg.area_cell).n_voxels * 0.25
    )
    assert (
        count
        == seg_mod.default_n_superpoints(local, resolution)
        == overseg.ops.voxelize(local, resolution).n_voxels
    )
    assert seg_mod.area_and_default_count(local, resolution, 77, cfg, 1) == (area, 77)


def test_labels_only_path_equals_details_labels():
    # the labels-only path frees arrays early and uses an int32 voxel inverse
    xyz, _ = toy_scene(15000, seed=5, offset=(500000.0, 5000000.0, 10.0))
    det = segment(xyz, 120, model=None, threads=2, return_details=True)
    labels = segment(xyz, 120, model=None, threads=2)
    assert labels.dtype == np.int64 and len(labels) == len(xyz)
    np.testing.assert_array_equal(labels, det.labels)
    assert det.voxel_inverse.dtype == np.int64 and det.edges.dtype == np.int64


def _exact_occupancy(xyz: np.ndarray, size: float) -> float:
    """sum over voxels of count^2 / N, from np.unique on the floor keys (reference)."""
    cells = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    _, c = np.unique(cells, axis=0, return_counts=True)
    return float((c.astype(np.float64) ** 2).sum() / len(xyz))


@pytest.mark.parametrize("size", [0.1, 0.2, 0.3])
def test_sampled_occupancy_estimates_the_exact_one(size):
    from overseg import synthetic
    from overseg.config import DEFAULT_CONFIG
    from overseg.pipeline.voxel_size import sample_occupancy

    AUTO_SAMPLE = DEFAULT_CONFIG.auto_sample

    xyz = synthetic.generate_scene("urban", n_points=600_000, seed=3).xyz
    rng = np.random.default_rng(1)
    idx = np.unique(rng.integers(0, len(xyz), AUTO_SAMPLE))
    sample = xyz[idx] - xyz.min(axis=0)
    est = sample_occupancy(sample, len(idx) / len(xyz), size)
    exact = _exact_occupancy(xyz, size)
    assert exact > 1.02  # the estimator is tested where points do share voxels
    assert abs(est - exact) <= 0.05 * exact


def test_choose_voxel_size_follows_the_density():
    from overseg import choose_voxel_size, synthetic
    from overseg.config import DEFAULT_CONFIG

    AUTO_VOXEL_SIZES = DEFAULT_CONFIG.auto_voxel_sizes

    sparse = synthetic.generate_scene("urban", n_points=300_000, seed=1).xyz  # ALS-like, ~15 pts/m2
    dense = synthetic.generate_scene("street", n_points=300_000, seed=1).xyz  # mobile mapping
    assert choose_voxel_size(sparse) == AUTO_VOXEL_SIZES[-1] == 0.3
    assert choose_voxel_size(dense) == AUTO_VOXEL_SIZES[0] == 0.1
    # a denser copy of the sparse scene (every point twice, jittered by 1 cm) gets a finer voxel:
    # the largest size whose exact occupancy is within the bound (up to the sampling error)
    rng = np.random.default_rng(0)
    denser = np.repeat(sparse, 2, axis=0) + rng.normal(0, 0.01, (2 * len(sparse), 3))
    v = choose_voxel_size(denser)
    assert AUTO_VOXEL_SIZES[0] < v < AUTO_VOXEL_SIZES[-1]
    assert _exact_occupancy(denser, v) <= 3.0 * 1.05
    nxt = AUTO_VOXEL_SIZES[AUTO_VOXEL_SIZES.index(v) + 1]
    assert _exact_occupancy(denser, nxt) > 3.0 * 0.95
    assert v == choose_voxel_size(denser)  # deterministic
    # degenerate inputs give a size
    assert choose_voxel_size(np.zeros((0, 3))) in AUTO_VOXEL_SIZES
    assert choose_voxel_size(np.zeros((1, 3))) in AUTO_VOXEL_SIZES
    assert choose_voxel_size(np.full((50, 3), 5e5)) == AUTO_VOXEL_SIZES[0]  # duplicates


def test_default_voxel_size_is_the_chosen_one(scene):
    from overseg import choose_voxel_size

    xyz, _ = scene
    det = segment(xyz, 100, model=None, return_details=True)
    assert det.voxel_size == choose_voxel_size(xyz)
    ref = segment(xyz, 100, model=None, voxel_size=det.voxel_size)
    np.testing.assert_array_equal(det.labels, ref)


def test_model_mode_uses_the_encoder_grid(scene):
    pytest.importorskip("torch")
    from overseg import choose_voxel_size
    from overseg import model as model_mod

    xyz, _ = scene
    net = model_mod.build_model(backbone="ptv3", preset="tiny", voxel_size=0.4)
    assert choose_voxel_size(xyz, model=net) == 0.4
    det = segment(xyz[:8000], 40, model=net, return_details=True)
    assert det.mode == "model" and det.voxel_size == 0.4
    # the bundled hybrid encoder works on geometric mode's automatic grid
    assert choose_voxel_size(xyz, model="default") == choose_voxel_size(xyz, model=None)


def test_stage_timings_keep_model_loading_apart_and_list_every_stage():
    pytest.importorskip("torch")
    from overseg import synthetic

    xyz = synthetic.generate_scene("urban", n_points=20_000, seed=1).xyz
    det = segment(xyz, [400, 100], model="default", return_details=True, threads=1)
    stages = {
        "load model",
        "voxelize",
        "knn",
        "descriptors",
        "embed",
        "cluster",
        "levels",
        "propagate",
        "total",
    }
    assert stages <= set(det.timings) and stages <= set(det.cpu_timings)
    tiny = segment(xyz[:1], model="default", return_details=True, threads=1)
    assert {"load model", "voxelize", "propagate"} <= set(tiny.timings)
