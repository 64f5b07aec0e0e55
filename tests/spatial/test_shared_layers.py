"""The shared layers: SegmentConfig, spatial helpers (ground, tiles, blocks), evaluation
protocol."""

from __future__ import annotations

import dataclasses

import numpy as np
import overseg
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops, protocol, spatial
from overseg.config import DEFAULT_CONFIG, DescriptorWeights, SegmentConfig
from overseg.errors import InputError

# ------------------------------------------------------------------ config


def test_config_is_frozen_and_validated():
    cfg = SegmentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.k = 4
    for bad in [
        dict(k=0),
        dict(feature_k=-1),
        dict(coarsen=0.5),
        dict(auto_voxel_sizes=()),
        dict(ground_window=float("nan")),
        dict(weights={"nope": 1.0}),
        dict(weights=3),
        dict(smoothing=-1),
        dict(boundary_weight=-1.0),
    ]:
        with pytest.raises(InputError):
            SegmentConfig(**bad)
    assert SegmentConfig(auto_voxel_sizes=(0.3, 0.1)).auto_voxel_sizes == (0.1, 0.3)


def test_config_replace_and_roundtrip():
    cfg = DEFAULT_CONFIG.replace(coarsen=None, weights={"height": 1.0})
    assert (
        cfg.coarsen is None
        and cfg.weights.height == 1.0
        and cfg.weights.eigen == DEFAULT_CONFIG.weights.eigen
    )
    assert DEFAULT_CONFIG.coarsen == 1.5  # the default is untouched
    assert SegmentConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(InputError):
        cfg.replace(nonsense=1)
    assert isinstance(SegmentConfig(weights={"xyz": 2.0}).weights, DescriptorWeights)


def _scene(n=20000, seed=0):
    from overseg import synthetic

    c = synthetic.generate_scene("urban", n_points=n, seed=seed)
    return c.xyz, c.labels


def test_segment_reads_its_knobs_from_the_config():
    xyz, _ = _scene()
    base = overseg.segment(xyz, 80, model=None, threads=1)
    same = overseg.segment(xyz, 80, model=None, threads=1, config=SegmentConfig())
    np.testing.assert_array_equal(base, same)
    # a different recipe gives a different partition, and the default config is unchanged after it
    other = overseg.segment(
        xyz, 80, model=None, threads=1, config=SegmentConfig(weights={"height": 0.0, "eigen": 3.0})
    )
    assert not np.array_equal(base, other)
    np.testing.assert_array_equal(base, overseg.segment(xyz, 80, model=None, threads=1))
    det = overseg.segment(
        xyz, 80, model=None, threads=1, config=SegmentConfig(coarsen=None), return_details=True
    )
    assert det.config.coarsen is None
    with pytest.raises(InputError, match="config"):
        overseg.segment(xyz, 80, model=None, config={"k": 3})


def test_k_and_resolution_arguments_override_the_config():
    xyz, _ = _scene()
    a = overseg.segment(xyz, model=None, threads=1, resolution=4.0)
    b = overseg.segment(xyz, model=None, threads=1, config=SegmentConfig(resolution=4.0))
    np.testing.assert_array_equal(a, b)
    c = overseg.segment(xyz, 50, model=None, threads=1, k=6)
    d = overseg.segment(xyz, 50, model=None, threads=1, config=SegmentConfig(k=6))
    np.testing.assert_array_equal(c, d)


# ------------------------------------------------------------------ ground


def _ground_reference(xyz, cell, window, origin=(0.0, 0.0)):
    """Brute force: per point, the min z over points whose cell is within the window."""
    p = np.asarray(xyz, dtype=np.float64)
    c = np.floor((p[:, :2] + np.asarray(origin)[:2]) / cell).astype(np.int64)
    r = (max(1, int(round(window / cell))) | 1) // 2
    out = np.empty(len(p))
    for i in range(len(p)):
        near = (np.abs(c[:, 0] - c[i, 0]) <= r) & (np.abs(c[:, 1] - c[i, 1]) <= r)
        out[i] = p[i, 2] - p[near, 2].min()
    return np.maximum(out, 0.0)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 60),
    cell=st.sampled_from([0.5, 1.0, 2.5]),
    window=st.sampled_from([1.0, 3.0, 7.5, 25.0]),
    seed=st.integers(0, 2**16),
    utm=st.booleans(),
)
def test_height_above_ground_matches_brute_force(n, cell, window, seed, utm):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([0, 0, 0], [30, 20, 8], (n, 3))
    if utm:
        xyz += [500000.0, 5000000.0, 100.0]
    got = spatial.height_above_ground(xyz, cell=cell, window=window)
    ref = _ground_reference(xyz, cell, window)
    assert got.dtype == np.float32 and got.shape == (n,)
    np.testing.assert_allclose(got, ref, atol=1e-3 * (1 + 100 * utm))


def test_height_above_ground_local_frame_equals_world_frame():
    rng = np.random.default_rng(1)
    world = rng.uniform([0, 0, 0], [40, 40, 5], (500, 3)) + [700123.37, 6200456.81, 50.0]
    origin = np.floor(world.min(axis=0) / 0.3) * 0.3
    local = (world - origin).astype(np.float32)
    a = spatial.height_above_ground(world, cell=1.0, window=9.0)
    b = spatial.height_above_ground(local, cell=1.0, window=9.0, origin=origin)
    np.testing.assert_allclose(a, b, atol=2e-3)
    assert len(spatial.height_above_ground(np.zeros((0, 3)))) == 0
    np.testing.assert_array_equal(
        spatial.height_above_ground(np.full((5, 3), 3.0)), 0.0
    )  # duplicates


def test_ground_is_local_so_a_tile_with_a_halo_agrees():
    xyz, _ = _scene(30000, seed=2)
    full = spatial.height_above_ground(xyz, cell=1.0, window=15.0)
    x0 = np.floor(xyz[:, 0].min()) + 20.0
    core = (xyz[:, 0] >= x0) & (xyz[:, 0] < x0 + 20.0)
    halo = (xyz[:, 0] >= x0 - 9.0) & (xyz[:, 0] < x0 + 29.0)
    tile = spatial.height_above_ground(xyz[halo], cell=1.0, window=15.0)
    np.testing.assert_array_equal(tile[core[halo]], full[core])


# ------------------------------------------------------------------ tiles and blocks


def test_plan_tiles_cover_every_point_once_with_halo():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-30, 70, (3000, 2))
    tiles, order, spans = spatial.plan_tiles(xy, 25.0, 4.0)
    seen = np.zeros(len(xy), dtype=int)
    prev = None
    for t in tiles:
        core, halo = spatial.tile_members(t, order, spans, xy)
        seen[core] += 1
        assert t.contains(xy[core]).all() and not t.contains(xy[halo]).any()
        assert t.contains(xy[halo], with_halo=True).all()
        # every point within the halo band is found
        band = t.contains(xy, with_halo=True) & ~t.contains(xy)
        np.testing.assert_array_equal(np.sort(halo), np.flatnonzero(band))
        assert t.xmin == t.ix * 25.0 and t.ymin == t.iy * 25.0 and t.n_core == len(core)
        key = (t.iy, t.ix)
        assert prev is None or key > prev
        prev = key
    assert (seen == 1).all()
    np.testing.assert_array_equal(
        spatial.tile_index(xy, 25.0), np.floor(xy / 25.0).astype(np.int64)
    )


def test_grid_blocks_membership_matches_definition():
    rng = np.random.default_rng(4)
    xy = rng.uniform(3, 140, (2000, 2))
    for size, ov in [(50.0, 0.0), (50.0, 10.0), (20.0, 15.0)]:
        cells, pids = spatial.grid_blocks(xy, size, ov)
        step = size - ov
        lo = cells * step
        ok = (xy[pids] >= lo) & (xy[pids] < lo + size)
        assert ok.all()
        # each point is in exactly the blocks covering it
        for i in range(0, 2000, 97):
            covering = {
                (cx, cy)
                for cx in range(-5, 40)
                for cy in range(-5, 40)
                if cx * step <= xy[i, 0] < cx * step + size
                and cy * step <= xy[i, 1] < cy * step + size
            }
            assert {tuple(c) for c in cells[pids == i]} == covering
    with pytest.raises(InputError):
        spatial.grid_blocks(xy, 10.0, 10.0)


# ------------------------------------------------------------------ protocol


def _reference_scores(lab, sp, edges):
    """Plain numpy OOA / BR / BP with tolerance 1 (exact set semantics)."""
    ok = (lab[edges[:, 0]] >= 0) & (lab[edges[:, 1]] >= 0)
    e = edges[ok]
    gt = lab[e[:, 0]] != lab[e[:, 1]]
    pr = sp[e[:, 0]] != sp[e[:, 1]]

    def dilate(mask):
        touched = np.zeros(len(lab), bool)
        touched[e[mask, 0]] = True
        touched[e[mask, 1]] = True
        return touched[e[:, 0]] | touched[e[:, 1]]

    br = 100.0 * (gt & dilate(pr)).sum() / gt.sum() if gt.sum() else 100.0
    bp = 100.0 * (pr & dilate(gt)).sum() / pr.sum() if pr.sum() else 100.0
    good = lab >= 0
    correct = 0
    for s in np.unique(sp[good]):
        m = good & (sp == s)
        correct += np.bincount(lab[m]).max()
    return 100.0 * correct / good.sum(), br, bp


def test_protocol_matches_reference_and_micro_averages():
    rows = []
    for seed in (0, 1):
        xyz, lab = _scene(15000, seed=seed)
        lab = lab.copy()
        lab[::11] = -1
        sp = overseg.segment(xyz, 60, model=None, threads=1)
        s = protocol.sample(xyz, lab)
        r = protocol.evaluate_partition(xyz, lab, sp, sampled=s)
        psp = s.partition(sp)
        ooa, br, bp = _reference_scores(s.labels, psp, s.edges)
        assert (
            r["ooa"] == pytest.approx(ooa)
            and r["br"] == pytest.approx(br)
            and r["bp"] == pytest.approx(bp)
        )
        assert r["n_points"] == len(xyz) and r["n_superpoints"] == 60
        # the sample is one point per 0.05 m voxel, edges directed with k = 20
        assert s.n_samples == ops.voxelize(xyz, 0.05).n_voxels
        assert len(s.edges) == 20 * s.n_samples
        rows.append(r)
    c = protocol.combine(rows)
    assert c["ooa"] == pytest.approx(
        100.0
        * (rows[0]["ooa_correct"] + rows[1]["ooa_correct"])
        / (rows[0]["ooa_total"] + rows[1]["ooa_total"])
    )
    assert c["n_scenes"] == 2 and c["mean_superpoints"] == 60


def test_demo_evaluate_and_training_share_the_protocol():
    from overseg import cli, evaluate, train

    xyz, lab = _scene(12000, seed=5)
    sp = overseg.segment(xyz, 40, model=None, threads=1)
    ref = protocol.evaluate_partition(xyz, lab, sp)
    demo = cli.superpoint_metrics(xyz, lab, sp)
    assert (
        demo["ooa"] == round(ref["ooa"], 2)
        and demo["br"] == round(ref["br"], 2)
        and demo["bp"] == round(ref["bp"], 2)
    )
    assert train.distill.block_metrics(xyz, lab, sp, 0)["br"] == ref["br"]
    cloud = overseg.io.PointCloud(xyz, labels=lab, meta={"format": "synthetic"})
    sc = evaluate.prepare_scene(cloud, name="s")
    s = protocol.sample(xyz, overseg.labelmaps.resolve("synthetic").apply(lab))
    np.testing.assert_array_equal(sc.labels, s.labels)
    np.testing.assert_array_equal(sc.edges, s.edges)


def test_height_above_ground_equals_the_numpy_expression():
    """The kernel tail (ops.point_bounds, ops.height_over_ground) gives the numpy expression's
    values bit for bit, in a local frame with an origin and in UTM coordinates."""
    from overseg import ops

    xyz, _ = _scene(20000, seed=4)
    for pts, origin in (
        (xyz, None),
        ((xyz - xyz.min(axis=0)).astype(np.float32), [5.0e5, 5.4e6, 0]),
    ):
        o = np.zeros(2) if origin is None else np.asarray(origin, np.float64)[:2]
        lo = np.array([pts[:, 0].min(), pts[:, 1].min()], np.float64) + o
        hi = np.array([pts[:, 0].max(), pts[:, 1].max()], np.float64) + o
        blo = np.floor(lo / 1.0) * 1.0 - o
        bhi = (np.floor(hi / 1.0) + 1.0) * 1.0 - o
        r = ops.rasterize_bev(pts, 1.0, bounds=(blo[0], blo[1], bhi[0], bhi[1]))
        ch = list(r.channels)
        min_z = r.image[..., ch.index("min_z")].astype(np.float64)
        min_z = np.where(r.image[..., ch.index("count")] > 0, min_z, np.inf)
        ground = spatial.window_min(min_z, 15)
        g = ground.reshape(-1)[np.where(r.pixel_index >= 0, r.pixel_index, 0)]
        g = np.where(np.isfinite(g), g, float(pts[:, 2].min()))
        want = np.maximum(pts[:, 2] - g, 0.0).astype(np.float32)
        for threads in (1, 2, 3):
            got = spatial.height_above_ground(
                pts, cell=1.0, window=15.0, origin=origin, threads=threads
            )
            np.testing.assert_array_equal(got, want)
