"""Tests of the procedural labeled scenes (overseg.synthetic)."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import synthetic
from overseg.errors import InputError
from overseg.io import PointCloud

KINDS = ["urban", "street", "indoor"]
EXPECTED_CLASSES = {
    "urban": {0, 1, 2, 3, 4, 5},
    "street": {0, 1, 2, 3, 4, 5},
    "indoor": {6, 7, 8, 9},
}


@pytest.fixture(scope="module")
def scenes():
    return {k: synthetic.generate_scene(k, 120_000, seed=3, rgb=True) for k in KINDS}


@pytest.mark.parametrize("kind", KINDS)
def test_exact_count_dtypes_and_attributes(scenes, kind):
    c = scenes[kind]
    assert isinstance(c, PointCloud)
    assert len(c) == 120_000
    assert c.xyz.dtype == np.float64 and c.xyz.shape == (120_000, 3)
    assert np.isfinite(c.xyz).all()
    assert c.labels.dtype == np.int64
    assert c.attributes["intensity"].dtype == np.uint16
    assert c.attributes["instance"].dtype == np.int32
    assert c.attributes["classification"].dtype == np.uint8
    for ch in ("red", "green", "blue"):
        assert c.attributes[ch].dtype == np.uint16
    assert c.meta["format"] == "synthetic" and c.meta["kind"] == kind
    assert set(np.unique(c.labels)) <= set(synthetic.CLASS_NAMES)


@pytest.mark.parametrize("kind", KINDS)
def test_every_class_present(scenes, kind):
    c = scenes[kind]
    present = set(np.unique(c.labels).tolist())
    assert EXPECTED_CLASSES[kind] <= present, (kind, present)
    # each expected class is not a handful of stray points
    counts = np.bincount(c.labels)
    for k in EXPECTED_CLASSES[kind]:
        assert counts[k] >= 30, (kind, synthetic.CLASS_NAMES[k], counts[k])


@pytest.mark.parametrize("kind", KINDS)
def test_deterministic_by_seed(kind):
    a = synthetic.generate_scene(kind, 30_000, seed=11)
    b = synthetic.generate_scene(kind, 30_000, seed=11)
    c = synthetic.generate_scene(kind, 30_000, seed=12)
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.labels, b.labels)
    for k in a.attributes:
        np.testing.assert_array_equal(a.attributes[k], b.attributes[k])
    assert not np.array_equal(a.xyz, c.xyz)


@pytest.mark.parametrize("kind", KINDS)
def test_instances_are_consistent_with_labels(scenes, kind):
    c = scenes[kind]
    inst = c.attributes["instance"].astype(np.int64)
    if kind != "indoor":
        # terrain has no instance, every object point has one
        assert np.all((inst == -1) == (c.labels == 0))
    obj = inst >= 0
    # each instance carries exactly one semantic label
    ids, first = np.unique(inst[obj], return_index=True)
    lab_of = dict(zip(ids.tolist(), c.labels[obj][first].tolist()))
    expect = np.array([lab_of[i] for i in inst[obj].tolist()])
    np.testing.assert_array_equal(expect, c.labels[obj])
    # ASPRS code follows the label
    codes = np.array([synthetic.ASPRS_CODES[int(v)] for v in c.labels[:5000]])
    np.testing.assert_array_equal(codes, c.attributes["classification"][:5000])


def test_urban_objects_are_compact_and_separate(scenes):
    c = scenes["urban"]
    inst = c.attributes["instance"]
    # a building instance is one footprint of plausible size (no points of it far away)
    for lab, max_extent in ((1, 40.0), (4, 7.0), (2, 10.0)):
        ids = np.unique(inst[c.labels == lab])
        assert len(ids) > 0
        for i in ids[:20]:
            p = c.xyz[inst == i]
            ext = p[:, :2].max(0) - p[:, :2].min(0)
            assert np.all(ext < max_extent), (lab, i, ext)
    # roofs are above the ground nearby; cars lower than buildings
    assert np.median(c.xyz[c.labels == 1, 2]) > np.median(c.xyz[c.labels == 0, 2]) + 3
    assert np.median(c.xyz[c.labels == 4, 2]) < np.median(c.xyz[c.labels == 1, 2])


def test_urban_density_and_extent_scaling():
    small = synthetic.generate_scene("urban", 50_000, seed=1)
    big = synthetic.generate_scene("urban", 200_000, seed=1)
    a_small = np.prod(np.ptp(small.xyz[:, :2], axis=0))
    a_big = np.prod(np.ptp(big.xyz[:, :2], axis=0))
    # fixed density: 4x the points -> ~4x the area
    assert 3.5 < a_big / a_small < 4.5
    assert abs(200_000 / a_big - 25.0) < 3.0
    # fixed extent: the density changes instead
    fixed = synthetic.generate_scene("urban", 40_000, seed=1, extent=(50.0, 80.0))
    ext = np.ptp(fixed.xyz[:, :2], axis=0)
    assert np.all(np.abs(ext - [50.0, 80.0]) < 1.0)


def test_street_density_falls_with_range(scenes):
    c = scenes["street"]
    ground = c.labels == 0
    y = c.xyz[ground, 1]
    x = c.xyz[ground, 0]
    length = np.ptp(x)
    near = np.sum(np.abs(y + 1.75) < 4) / (8 * length)
    far = np.sum((np.abs(y) > 12) & (np.abs(y) < 20)) / (16 * length)
    assert near > 3 * max(far, 1e-9)
    # facades are dense: buildings are a large share of a street scan
    assert np.mean(c.labels == 1) > 0.2


def test_indoor_rooms_closed():
    c = synthetic.generate_scene("indoor", 60_000, seed=2)
    z = c.xyz[:, 2]
    assert np.all(z > -0.3) and np.all(z < 3.5)
    assert np.median(z[c.labels == 6]) < 0.1  # floor
    assert np.median(z[c.labels == 8]) > 2.4  # ceiling


def test_utm_offset():
    a = synthetic.generate_scene("urban", 20_000, seed=5)
    b = synthetic.generate_scene("urban", 20_000, seed=5, utm_offset=True)
    utm = np.broadcast_to([500000.0, 5000000.0, 0.0], a.xyz.shape)
    np.testing.assert_allclose(b.xyz - a.xyz, utm)
    c = synthetic.generate_scene("urban", 20_000, seed=5, utm_offset=(1000.0, 2000.0, 30.0))
    np.testing.assert_allclose(c.xyz - a.xyz, np.broadcast_to([1000.0, 2000.0, 30.0], a.xyz.shape))
    assert b.meta["offset"] == (500000.0, 5000000.0, 0.0)


@pytest.mark.parametrize("kind", KINDS)
def test_n_points_honoured(kind):
    for n in (1, 997, 25_000):
        c = synthetic.generate_scene(kind, n, seed=0)
        assert len(c) == n
    assert len(synthetic.generate_scene(kind, 0)) == 0


def test_intensity_depends_on_class(scenes):
    c = scenes["urban"]
    inten = c.attributes["intensity"].astype(float)
    means = {k: inten[c.labels == k].mean() for k in (0, 1, 2)}
    assert np.std(list(means.values())) > 500  # classes are distinguishable in intensity


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(kind="forest"),
        dict(n_points=-1),
        dict(n_points=1.5),
        dict(extent=(-1, 5)),
        dict(extent="big"),
        dict(utm_offset=(1, 2)),
        dict(density=0),
        dict(noise=-1.0),
    ],
)
def test_bad_arguments(kwargs):
    args = dict(kind="urban", n_points=100)
    args.update(kwargs)
    with pytest.raises(InputError) as err:
        synthetic.generate_scene(**args)
    name = next(iter(kwargs))
    assert name in str(err.value)


@pytest.mark.slow
def test_ten_million_points_fast():
    import time

    # CPU time of this process (single-threaded numpy), robust to a busy shared machine
    t = time.process_time()
    c = synthetic.generate_scene("urban", 10_000_000, seed=0)
    dt = time.process_time() - t
    assert len(c) == 10_000_000
    assert np.isfinite(c.xyz).all()
    assert dt < 30.0


def test_extent_box_places_the_scene():
    c = synthetic.generate_scene("urban", 10_000, seed=2, extent=(100.0, 200.0, 150.0, 260.0))
    lo, hi = c.xyz[:, :2].min(0), c.xyz[:, :2].max(0)
    assert np.all(lo > [99.0, 199.0]) and np.all(hi < [151.0, 261.0])
    assert c.meta["extent"][:2] == (100.0, 200.0)


def test_public_names_of_the_package():
    # the split into scene modules keeps every public name at overseg.synthetic
    for name in ("CLASS_NAMES", "ASPRS_CODES", "CLASS_COLORS", "SCENE_KINDS", "UTM_OFFSET",
                 "generate_scene"):
        assert hasattr(synthetic, name), name
    assert set(synthetic.__all__) <= set(dir(synthetic))
    assert synthetic.SCENE_KINDS == ("urban", "street", "indoor")
