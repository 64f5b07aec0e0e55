"""The learned boundary's attribute slots by column name: point_attributes' columns (NIR, the
return columns), their normalisation, presence and dropout."""

from __future__ import annotations

import numpy as np
import pytest
from overseg.attributes import point_attributes
from overseg.errors import InputError
from overseg.model import boundary as mb
from overseg.pipeline import describe, neighbours, voxelize
from overseg.synthetic import generate_scene


def _columns(n=6000, seed=3):
    c = generate_scene("urban", n_points=n, seed=seed, attributes=True, rgb=True)
    cols = point_attributes(c, "auto")
    rng = np.random.default_rng(seed)
    nir = rng.random(len(c.xyz))[:, None]  # the generator has no NIR: a column of our own
    return np.asarray(c.xyz), np.hstack([cols.values, nir]), tuple(cols.names) + ("nir",)


@pytest.fixture(scope="module")
def scan():
    xyz, f, names = _columns()
    g = describe(neighbours(voxelize(xyz, f, voxel_size=0.5)), spatial_scale=1.0)
    return g, names


def test_slots_read_point_attributes_names(scan):
    g, names = scan
    assert set(names) == set(mb.ATTRIBUTE_SLOTS)
    slots, present = mb.attribute_slots(g.features, names)
    assert present == tuple(mb.ATTRIBUTE_GROUPS)  # intensity, rgb, nir, returns
    # the return columns keep point_attributes' fixed scales (voxel means, not refitted)
    for n in ("return_ratio", "number_of_returns", "is_last", "is_single"):
        np.testing.assert_allclose(slots[:, mb.ATTRIBUTE_SLOTS.index(n)],
                                   g.features[:, names.index(n)])  # fmt: skip
    # column order does not matter, only the names
    perm = np.random.default_rng(0).permutation(len(names))
    again, p2 = mb.attribute_slots(g.features[:, perm], [names[i] for i in perm])
    assert p2 == present and np.allclose(again, slots)


def test_standardised_groups_are_affine_invariant():
    rng = np.random.default_rng(1)
    f = rng.random((200, 5)) * [900, 255, 255, 255, 255]
    names = ("intensity", "red", "green", "blue", "nir")
    a, pa = mb.attribute_slots(f, names)
    b, pb = mb.attribute_slots(f * 3.5 + 40.0, names)  # raw vs rescaled (normalised) values
    assert pa == pb == ("intensity", "rgb", "nir")
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert np.abs(a).max() <= 10.0


def test_returns_absent_only_when_all_constant():
    rng = np.random.default_rng(2)
    names = ("return_ratio", "number_of_returns", "is_last", "is_single")
    ones = np.ones((100, 4))
    assert mb.attribute_slots(ones, names)[1] == ()
    some = ones.copy()
    some[:50, 0] = 0.5 * rng.random(50)
    assert mb.attribute_slots(some, names)[1] == ("returns",)
    # a group needs all its names
    assert mb.attribute_slots(some[:, :3], names[:3])[1] == ()


def test_dropout_of_new_groups_equals_absent(scan):
    g, names = scan
    kw = dict(features=g.features, names=names)
    full = mb.edge_inputs(g.descriptors, g.layout, g.local, g.neighbors, g.edges, g.voxel_size,
                          **kw)
    assert full.x.shape[1] == mb.n_inputs(len(mb.geometric_columns(g.layout)))
    v = mb.voxel_inputs(g.descriptors, g.layout, g.neighbors, **kw)
    for drop in [("nir",), ("returns",), ("rgb", "returns")]:
        d = mb.edge_inputs(g.descriptors, g.layout, g.local, g.neighbors, g.edges, g.voxel_size,
                        drop=drop, **kw)  # fmt: skip
        assert np.array_equal(d.x, mb.drop_groups(full.x, drop))
        assert not set(drop) & set(d.present)
        dv = mb.voxel_inputs(g.descriptors, g.layout, g.neighbors, drop=drop, **kw)
        assert np.array_equal(dv.x, mb.drop_voxel_groups(v.x, drop))
    # without names, the CLI's 4 raw columns mean intensity + rgb
    four = g.features[:, [names.index(n) for n in ("intensity", "red", "green", "blue")]]
    assert mb.attribute_slots(four)[1] == ("intensity", "rgb")


def test_provider_reads_columns_by_name(scan):
    torch = pytest.importorskip("torch")
    from overseg.train import boundary as tb

    g, names = scan
    torch.manual_seed(0)
    n_in = mb.n_inputs(len(mb.geometric_columns(g.layout)))
    width = len(names)
    prior = tb.prior_from_net(tb._net(n_in, (8,)), np.zeros(n_in), np.ones(n_in),
                              tb.BoundaryTrainConfig())  # fmt: skip
    named = mb.BoundaryProvider(prior, feature_names=names)
    ew, _ = named.edge_weights(g)
    assert named.last_attributes == tuple(mb.ATTRIBUTE_GROUPS) and ew.shape == (len(g.edges),)
    # without names, 9 columns match no DEFAULT_NAMES entry: no attribute is read (reported)
    bare = mb.BoundaryProvider(prior)
    bare.edge_weights(g)
    assert width not in mb.DEFAULT_NAMES and bare.last_attributes == ()
    with pytest.raises(InputError, match="names"):
        mb.BoundaryProvider(prior, feature_names=names[:3]).edge_weights(g)


def test_segment_hands_the_attribute_names_to_the_provider():
    torch = pytest.importorskip("torch")
    import overseg
    from overseg.train import boundary as tb

    cloud = generate_scene("urban", n_points=6000, seed=3, attributes=True, rgb=True)
    g = describe(neighbours(voxelize(np.asarray(cloud.xyz), None, voxel_size=0.5)),
                 spatial_scale=1.0)  # fmt: skip
    torch.manual_seed(0)
    n_in = mb.n_inputs(len(mb.geometric_columns(g.layout)))
    prior = tb.prior_from_net(tb._net(n_in, (8,)), np.zeros(n_in), np.ones(n_in),
                              tb.BoundaryTrainConfig())  # fmt: skip
    seg = overseg.segment(cloud, 200, model=mb.BoundaryProvider(prior), attributes="auto",
                          voxel_size=0.5, return_details=True)  # fmt: skip
    assert seg.graph.feature_names == point_attributes(cloud, "auto").names
    assert {"intensity", "rgb", "returns"} <= set(seg.attributes)  # the groups it read
    # geometry only: no names, no attribute read
    bare = overseg.segment(cloud, 200, model=mb.BoundaryProvider(prior), attributes="none",
                           voxel_size=0.5, return_details=True)  # fmt: skip
    assert bare.graph.feature_names is None and bare.attributes == ()
