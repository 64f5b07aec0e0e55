"""Blocks, features and BEV rendering of the distillation dataset."""

from __future__ import annotations

import numpy as np
import pytest
from dataset.test_scenes import toy_scene
from overseg.dataset import (
    auto_fill_radius,
    choose_pixel_size,
    fill_gaps,
    height_above_ground,
    make_blocks,
    point_features,
    render_block,
)
from overseg.errors import InputError


def test_blocks_partition_without_overlap(rng):
    xyz = rng.uniform([0, 0, 0], [130, 70, 10], (20000, 3))
    blocks = make_blocks(xyz, 50.0, 0.0, min_points=0)
    ids = np.concatenate([b.point_ids for b in blocks])
    assert np.array_equal(np.sort(ids), np.arange(len(xyz)))  # every point in exactly one block
    assert len(blocks) == 3 * 2
    for b in blocks:
        p = xyz[b.point_ids]
        x0, y0, x1, y1 = b.bounds
        assert x1 - x0 == pytest.approx(50.0) and y1 - y0 == pytest.approx(50.0)
        assert (
            (p[:, 0] >= x0).all()
            and (p[:, 0] < x1).all()
            and (p[:, 1] >= y0).all()
            and (p[:, 1] < y1).all()
        )
        assert np.all(np.diff(b.point_ids) > 0)
    again = make_blocks(xyz, 50.0, 0.0, min_points=0)
    assert [b.index for b in again] == [b.index for b in blocks]
    assert all(np.array_equal(a.point_ids, b.point_ids) for a, b in zip(again, blocks))


def test_blocks_overlap_and_min_points(rng):
    xyz = rng.uniform([0, 0, 0], [100, 100, 5], (30000, 3))
    blocks = make_blocks(xyz, 40.0, 10.0, min_points=0)
    cover = np.zeros(len(xyz), int)
    for b in blocks:
        p = xyz[b.point_ids]
        x0, y0, x1, y1 = b.bounds
        assert ((p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)).all()
        # brute force: every point inside the footprint is in the block
        inside = np.flatnonzero(
            (xyz[:, 0] >= x0) & (xyz[:, 0] < x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] < y1)
        )
        assert np.array_equal(inside, b.point_ids)
        cover[b.point_ids] += 1
    assert cover.min() >= 1 and cover.max() == 4
    big = make_blocks(xyz, 40.0, 10.0, min_points=2000)
    assert all(b.n_points >= 2000 for b in big) and len(big) < len(blocks)


def test_blocks_drop_slivers(rng):
    # 52 m x 52 m tile: 50 m blocks leave 2 m slivers with plenty of points
    xyz = rng.uniform([0, 0, 0], [52, 52, 5], (100000, 3))
    all_ = make_blocks(xyz, 50.0, min_points=1000)
    assert len(all_) == 3  # the 2 x 2 m corner has ~150 points
    kept = make_blocks(xyz, 50.0, min_points=1000, min_coverage=0.1)
    assert [b.index for b in kept] == [(0, 0)]
    with pytest.raises(InputError, match="min_coverage"):
        make_blocks(xyz, 50.0, min_coverage=2.0)


def test_blocks_bad_arguments():
    xyz = np.zeros((10, 3))
    with pytest.raises(InputError, match="overlap"):
        make_blocks(xyz, 10.0, 10.0)
    with pytest.raises(InputError, match="block_size"):
        make_blocks(xyz, -1.0)
    with pytest.raises(InputError, match="xyz"):
        make_blocks(np.zeros((10, 2)), 10.0)
    assert make_blocks(np.zeros((0, 3)), 10.0) == []


def test_pixel_size_from_density(rng):
    dense = rng.uniform(0, 50, (50 * 50 * 200, 2))
    sparse = rng.uniform(0, 50, (50 * 50 * 2, 2))
    mid = rng.uniform(0, 50, (50 * 50 * 80, 2))
    assert choose_pixel_size(dense) == pytest.approx(0.1)
    assert choose_pixel_size(sparse) == pytest.approx(0.25)
    assert choose_pixel_size(mid) == pytest.approx(np.sqrt(2.0 / 80.0), rel=0.05)
    # a half-covered block is as dense as a fully covered one
    half = mid[mid[:, 0] < 25]
    assert choose_pixel_size(half) == pytest.approx(choose_pixel_size(mid), rel=0.05)
    with pytest.raises(InputError, match="pixel_range"):
        choose_pixel_size(mid, pixel_range=(0.3, 0.1))


def test_render_block_fills_small_holes_only(rng):
    xy = rng.uniform(0, 20, (40000, 2))
    hole_small = (np.abs(xy[:, 0] - 5) < 0.3) & (np.abs(xy[:, 1] - 5) < 0.3)
    hole_big = (np.abs(xy[:, 0] - 14) < 3) & (np.abs(xy[:, 1] - 14) < 3)
    xy = xy[~hole_small & ~hole_big]
    pts = np.column_stack([xy, 0.1 * xy[:, 0]]).astype(np.float32)
    img = render_block(pts, bounds=(0.0, 0.0, 20.0, 20.0), pixel_size=0.2, max_hole_area=64)
    r_small, c_small = int((20 - 5) / 0.2), int(5 / 0.2)
    r_big, c_big = int((20 - 14) / 0.2), int(14 / 0.2)
    assert not img.occupied[r_small, c_small] and img.filled[r_small, c_small]
    assert img.image[r_small, c_small].any()
    assert not img.filled[r_big, c_big] and not img.image[r_big, c_big].any()
    none = render_block(
        pts, bounds=(0.0, 0.0, 20.0, 20.0), pixel_size=0.2, max_hole_area=0, fill_radius=0
    )
    assert not none.filled[r_small, c_small]


def test_fill_gaps_nearest_within_radius():
    img = np.zeros((9, 9, 2), np.float32)
    occ = np.zeros((9, 9), bool)
    img[4, 4] = (7.0, 1.0)
    occ[4, 4] = True
    out, filled = fill_gaps(img, occ, 2)
    d = np.hypot(*np.meshgrid(np.arange(9) - 4, np.arange(9) - 4))
    assert np.array_equal(filled, d <= 2)
    assert np.all(out[filled] == (7.0, 1.0)) and np.all(out[~filled] == 0.0)
    assert (
        auto_fill_radius(30.0, 0.25) == 1
        and auto_fill_radius(4.0, 0.25) == 2
        and auto_fill_radius(0.01, 0.25) == 4
    )


def test_sparse_scan_lines_give_a_solid_image(rng):
    # ALS scan lines 0.7 m apart, 0.5 m along the line: ~3 points/m^2 (like lastools/fusa)
    xs = np.arange(0.0, 30.0, 0.7)
    ys = np.arange(0.0, 30.0, 0.5)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]).astype(np.float32)
    img = render_block(pts, bounds=(0.0, 0.0, 30.0, 30.0), pixel_size=0.25)
    assert img.occupied.mean() < 0.2
    assert img.filled[2:-2, 2:-2].all()  # gaps between lines are closed
    raw = render_block(
        pts, bounds=(0.0, 0.0, 30.0, 30.0), pixel_size=0.25, fill_radius=0, max_hole_area=0
    )
    assert raw.filled.mean() < 0.2


def test_render_block_image_and_pixel_index():
    cloud = toy_scene(0)
    xyz = cloud.xyz
    sel = (xyz[:, 0] < 30) & (xyz[:, 1] < 30)
    local = (xyz[sel] - [0, 0, xyz[sel, 2].min()]).astype(np.float32)
    ps = 0.25
    img = render_block(
        local,
        bounds=(0.0, 0.0, 30.0, 30.0),
        pixel_size=ps,
        attrs=point_features(
            xyz[sel], {"intensity": cloud.attributes["intensity"][sel]}, ("intensity",)
        ),
    )
    assert img.image.shape == (120, 120, 3) and img.image.dtype == np.uint8
    # row 0 is the north edge; each point lies in (the closure of) its pixel
    x = local[:, 0].astype(np.float64)
    y = local[:, 1].astype(np.float64)
    pix = img.pixel_index
    assert pix.min() >= 0 and pix.max() < 120 * 120
    row, col = pix // 120, pix % 120
    eps = 1e-9
    assert np.all(col * ps <= x + eps) and np.all(x <= (col + 1) * ps + eps)
    assert np.all(30.0 - (row + 1) * ps <= y + eps) and np.all(y <= 30.0 - row * ps + eps)
    want = pix
    occ = np.zeros(120 * 120, bool)
    occ[want[want >= 0]] = True
    assert np.array_equal(img.occupied.ravel(), occ)
    assert img.filled.sum() >= img.occupied.sum()
    assert img.image[img.filled].max() > 0
    assert np.all(img.image[~img.filled] == 0)


def test_point_features():
    cloud = toy_scene(0)
    f = point_features(cloud.xyz, cloud.attributes, ("intensity", "height", "r"))
    assert f.shape == (len(cloud.xyz), 3) and f.dtype == np.float32
    assert 0.0 <= f[:, 0].min() and f[:, 0].max() <= 1.0
    roof = (cloud.labels == 1) & (cloud.xyz[:, 2] > 5.95)
    assert np.allclose(f[roof, 1], 0.6, atol=0.05)  # 6 m above the ground, in units of 10 m
    assert np.allclose(f[cloud.labels == 0, 1], 0.0, atol=0.06)  # 1 % slope over a 3-cell window
    assert np.all(f[:, 2] == 0.5)  # no colour
    h = height_above_ground(cloud.xyz)
    assert h.min() >= 0
    with pytest.raises(InputError, match="features"):
        point_features(cloud.xyz, cloud.attributes, ("nope",))
