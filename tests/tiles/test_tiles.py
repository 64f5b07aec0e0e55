"""overseg.tiles: tile planning, stitching, Dask/process-pool execution, agreement with untiled."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import InputError, segment
from overseg.tiles import plan_tiles, segment_tiles
from pipeline.test_segment import toy_scene

TILE = 30.0
HALO = 4.0
REGULARIZATION = 0.5  # fixed Ward threshold: local merges, so tiles agree with an untiled run


@pytest.fixture(scope="module")
def big_scene():
    """A 60 m x 60 m scene: four shifted copies of the toy scene (ground, boxes, a tree)."""
    xyz, lab = toy_scene(12000, seed=3)
    xyz = xyz[(xyz[:, 0] < 30.0) & (xyz[:, 1] < 30.0)]
    parts = [xyz + [dx, dy, 0.0] for dx in (0.0, 30.0) for dy in (0.0, 30.0)]
    pts = np.concatenate(parts) + [699990.0, 4999980.0, 30.0]  # tile-aligned (multiples of 30 m)
    return pts


def tile_of(xyz):
    return np.floor(xyz[:, :2] / TILE).astype(np.int64) @ np.array([1, 1 << 20])


def test_plan_covers_every_point_once(big_scene):
    tiles = plan_tiles(big_scene, TILE, HALO)
    assert len(tiles) == 4
    assert sum(t.n_core for t in tiles) == len(big_scene)
    owner = np.zeros(len(big_scene), np.int64)
    for t in tiles:
        owner += t.contains(big_scene[:, :2])
    np.testing.assert_array_equal(owner, 1)
    # tile size and halo are snapped to the voxel grid
    t = plan_tiles(big_scene, 29.97, 1.04, voxel_size=0.1)[0]
    assert abs((t.xmax - t.xmin) - 30.0) < 1e-9 and abs(t.halo - 1.0) < 1e-9


def check_ids(xyz, labels):
    assert labels.shape == (len(xyz),) and labels.dtype == np.int64
    np.testing.assert_array_equal(
        np.unique(labels), np.arange(labels.max() + 1)
    )  # every point one id, no gaps


def crossing_share(xyz, labels):
    """Share of superpoints with points in more than one tile."""
    tk = tile_of(xyz)
    s = labels.max() + 1
    lo = np.full(s, np.iinfo(np.int64).max)
    hi = np.full(s, np.iinfo(np.int64).min)
    np.minimum.at(lo, labels, tk)
    np.maximum.at(hi, labels, tk)
    return float((lo != hi).mean())


def check_cut(xyz, labels):
    check_ids(xyz, labels)
    # no superpoint crosses a tile border
    tk = tile_of(xyz)
    order = np.argsort(labels, kind="stable")
    ls, ts = labels[order], tk[order]
    same_sp = ls[1:] == ls[:-1]
    assert (ts[1:][same_sp] == ts[:-1][same_sp]).all()


def interior_agreement(xyz, untiled, tiled, margin):
    """Share of untiled superpoints lying at least ``margin`` inside one tile core that the tiled
    run reproduces exactly (same point set, up to renumbering)."""
    local = np.mod(xyz[:, :2], TILE)
    inner = ((local >= margin) & (local < TILE - margin)).all(axis=1)
    s = untiled.max() + 1
    all_inner = np.bincount(untiled, weights=~inner, minlength=s) == 0
    size_u = np.bincount(untiled, minlength=s)
    size_t = np.bincount(tiled)
    # an untiled superpoint is reproduced when all its points carry one tiled id of the same size
    first = np.full(s, -1)
    first[untiled[::-1]] = tiled[::-1]
    same_id = np.bincount(untiled, weights=tiled != first[untiled], minlength=s) == 0
    match = same_id & (size_t[first] == size_u)
    cand = all_inner & (size_u > 0)
    return match[cand].mean(), int(cand.sum())


def test_dask_local_cluster_matches_untiled_interiors(big_scene):
    distributed = pytest.importorskip("distributed")
    reg = {"regularization": REGULARIZATION, "model": None}
    untiled = segment(big_scene, **reg)
    serial = segment_tiles(big_scene, tile_size=TILE, halo=HALO, scheduler="serial", **reg)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        with distributed.Client(cluster) as client:
            tiled = segment_tiles(big_scene, tile_size=TILE, halo=HALO, scheduler=client, **reg)
    np.testing.assert_array_equal(tiled, serial)  # executor-independent numbering
    check_ids(big_scene, tiled)
    # the seam pass replaces only superpoints that touch a border: interiors are the untiled ones
    share, n_cand = interior_agreement(big_scene, untiled, tiled, margin=HALO)
    assert n_cand >= 20
    assert share >= 0.9, (share, n_cand)
    cut = segment_tiles(
        big_scene, tile_size=TILE, halo=HALO, scheduler="serial", stitch=False, **reg
    )
    check_cut(big_scene, cut)
    share, _ = interior_agreement(big_scene, untiled, cut, margin=HALO)
    assert share >= 0.9


def test_seam_pass_lets_superpoints_cross_borders(big_scene):
    """Untiled superpoints cross the tile lines; cut tiles none; stitched ones about as many."""
    reg = {"model": None}
    untiled = segment(big_scene, 300, **reg)
    stitched = segment_tiles(big_scene, 300, tile_size=TILE, halo=HALO, scheduler="serial", **reg)
    cut = segment_tiles(
        big_scene, 300, tile_size=TILE, halo=HALO, scheduler="serial", stitch=False, **reg
    )
    check_ids(big_scene, stitched)
    u, s, c = (
        crossing_share(big_scene, untiled),
        crossing_share(big_scene, stitched),
        crossing_share(big_scene, cut),
    )
    assert c == 0.0 and u > 0.03
    assert s >= 0.7 * u, (u, s)
    assert 270 <= stitched.max() + 1 <= 345


def test_count_target_is_shared_between_tiles(big_scene):
    labels = segment_tiles(
        big_scene, 200, tile_size=TILE, halo=HALO, scheduler="serial", model=None
    )
    check_ids(big_scene, labels)
    assert 180 <= labels.max() + 1 <= 230


@pytest.mark.slow
def test_process_pool(big_scene):
    a = segment_tiles(
        big_scene, 200, tile_size=TILE, halo=HALO, scheduler="processes", workers=2, model=None
    )
    b = segment_tiles(big_scene, 200, tile_size=TILE, halo=HALO, scheduler="serial", model=None)
    np.testing.assert_array_equal(a, b)


def test_features_and_edge_cases(big_scene):
    f = big_scene[:, 2] * 3.0
    lab = segment_tiles(
        np.c_[big_scene, f], 100, tile_size=TILE, halo=HALO, scheduler="serial", model=None
    )
    check_ids(big_scene, lab)
    assert segment_tiles(np.zeros((0, 3)), scheduler="serial", model=None).shape == (0,)
    with pytest.raises(InputError, match="points"):
        segment_tiles(np.zeros((5, 2)), scheduler="serial")
    with pytest.raises(InputError, match="tile_size"):
        segment_tiles(big_scene, tile_size=-1, scheduler="serial")
    with pytest.raises(InputError, match="scheduler"):
        segment_tiles(big_scene, scheduler=42, model=None)


def test_tiles_share_one_automatic_voxel_size(big_scene):
    from overseg import choose_voxel_size

    v = choose_voxel_size(big_scene)
    auto = segment_tiles(big_scene, 100, tile_size=TILE, halo=HALO, scheduler="serial", model=None)
    fixed = segment_tiles(
        big_scene, 100, tile_size=TILE, halo=HALO, scheduler="serial", model=None, voxel_size=v
    )
    np.testing.assert_array_equal(auto, fixed)
    assert plan_tiles(big_scene, TILE, HALO) == plan_tiles(big_scene, TILE, HALO, voxel_size=v)
