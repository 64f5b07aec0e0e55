"""The learned contour prior (overseg.model.boundary) and its provider / edge-weight path."""

from __future__ import annotations

import numpy as np
import overseg
import pytest
import torch
from overseg import providers
from overseg.model.boundary import (
    BoundaryPrior,
    BoundaryProvider,
    attribute_slots,
    drop_groups,
    edge_inputs,
)
from overseg.pipeline import describe, neighbours, voxelize
from overseg.synthetic import generate_scene
from overseg.train.boundary import BoundaryTrainConfig, _net, prior_from_net


def _cloud(n=6000, seed=3):
    c = generate_scene("urban", n_points=n, seed=seed, attributes=True, rgb=True)
    a = c.attributes
    feats = np.stack([a["intensity"], a["red"], a["green"], a["blue"]], 1).astype(np.float64)
    return np.asarray(c.xyz), feats


def _graph(xyz, feats):
    g = voxelize(xyz, feats, voxel_size=0.5)
    g = neighbours(g)
    return describe(g, spatial_scale=1.0)


def _prior(n_in, seed=0):
    torch.manual_seed(seed)
    net = _net(n_in, (16, 8))
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=n_in).astype(np.float32)
    std = (rng.random(n_in) + 0.5).astype(np.float32)
    return net, prior_from_net(net, mean, std, BoundaryTrainConfig())


@pytest.fixture(scope="module")
def graph():
    return _graph(*_cloud())


def _inputs(g, **kw):
    return edge_inputs(g.descriptors, g.layout, g.local, g.neighbors, g.edges, g.voxel_size,
                       g.features, **kw)  # fmt: skip


def test_numpy_inference_matches_torch(graph):
    x = _inputs(graph).x
    net, prior = _prior(x.shape[1])
    with torch.no_grad():
        ref = torch.sigmoid(net(torch.from_numpy((x - prior.mean) / prior.std))).numpy()[:, 0]
    np.testing.assert_allclose(prior.probability(x), ref, rtol=1e-4, atol=1e-5)


def test_save_load_round_trip_and_size(graph, tmp_path):
    x = _inputs(graph).x
    _, prior = _prior(x.shape[1])
    prior.meta = {"k": 1}
    path = str(tmp_path / "p.npz")
    prior.save(path)
    back = BoundaryPrior.load(path)
    assert np.array_equal(back.probability(x), prior.probability(x))
    assert back.meta == {"k": 1} and back.gamma == prior.gamma
    import os

    assert os.path.getsize(path) < 1_000_000


def test_inputs_deterministic_and_finite(graph):
    a, b = _inputs(graph), _inputs(graph)
    assert np.array_equal(a.x, b.x) and np.isfinite(a.x).all()
    assert a.present == ("intensity", "rgb")
    assert len(a.x) == len(graph.edges)


def test_attribute_dropout_equals_absent_attribute(graph):
    xyz, feats = _cloud()
    full = _inputs(graph)
    for drop in [("intensity",), ("rgb",), ("intensity", "rgb")]:
        d = _inputs(graph, drop=drop)
        assert np.array_equal(d.x, drop_groups(full.x, drop))
        assert all(g not in d.present for g in drop)
    # a scan without attributes = every group dropped (nothing zero-filled silently: flags 0)
    g0 = _graph(xyz, None)
    none = edge_inputs(g0.descriptors, g0.layout, g0.local, g0.neighbors, g0.edges,
                       g0.voxel_size, None)  # fmt: skip
    assert none.present == ()
    ref = drop_groups(_inputs(g0, drop=()).x, ("intensity", "rgb"))
    assert np.array_equal(none.x, ref)
    # only rgb columns (3 features): intensity absent
    g3 = _graph(xyz, feats[:, 1:])
    assert _inputs(g3).present == ("rgb",)


def test_attribute_slots_constant_column_is_absent():
    f = np.ones((50, 4))
    f[:, 1:] = np.random.default_rng(0).random((50, 3))
    _, present = attribute_slots(f)
    assert present == ("rgb",)


def test_geometric_mode_unchanged_and_provider_path(graph, tmp_path):
    xyz, feats = _cloud()
    geo = overseg.segment(xyz, 60, features=feats, model=None)
    assert providers.provider_edge_weights(providers.GeometricProvider(), graph) is None
    x = _inputs(graph).x
    _, prior = _prior(x.shape[1])
    path = str(tmp_path / "p.npz")
    prior.save(path)
    seg = overseg.segment(xyz, 60, features=feats, model=path, return_details=True)
    assert seg.mode == "boundary" and seg.attributes == ("intensity", "rgb")
    assert seg.n_superpoints == 60
    # the same through a prior object and a provider object
    lab = overseg.segment(xyz, 60, features=feats, model=prior)
    assert np.array_equal(lab, seg.labels)
    prov = BoundaryProvider(prior)
    ew, be = prov.edge_weights(graph)
    assert ew.shape == (len(graph.edges),) and (ew > 0).all() and (ew <= 1).all()
    assert be == prior.boundary_exponent
    # with all-one weights and exponent 0 the prior's path equals geometric mode
    flat = BoundaryPrior(prior.mean, prior.std, [w * 0 for w in prior.weights],
                         [b * 0 - 50 for b in prior.biases], boundary_exponent=0.0)  # fmt: skip
    same = overseg.segment(xyz, 60, features=feats, model=flat)
    assert np.array_equal(same, geo)
    geo2 = overseg.segment(xyz, 60, features=feats)
    assert np.array_equal(geo2, geo)


def test_embedding_provider_and_bundle(graph, tmp_path):
    from overseg.model.boundary import (
        BoundaryEmbedding,
        drop_voxel_groups,
        load_models,
        save_models,
        voxel_inputs,
    )

    xyz, feats = _cloud()
    base = providers.geometric_layout(overseg.config.DEFAULT_CONFIG, 4)
    v = voxel_inputs(graph.descriptors, base, graph.neighbors, graph.features)
    assert v.present == ("intensity", "rgb") and len(v.x) == graph.n_voxels
    d = voxel_inputs(graph.descriptors, base, graph.neighbors, graph.features, drop=("rgb",))
    assert np.array_equal(d.x, drop_voxel_groups(v.x, ("rgb",)))
    net, _ = _prior(v.x.shape[1], seed=1)
    torch.manual_seed(1)
    net[-1] = torch.nn.Linear(8, 3)
    mean, std = np.zeros(v.x.shape[1], np.float32), np.ones(v.x.shape[1], np.float32)
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    emb = BoundaryEmbedding(mean, std, [m.weight.detach().numpy().T.copy() for m in lin],
                            [m.bias.detach().numpy().copy() for m in lin], weight=2.0)
    with torch.no_grad():
        ref = net(torch.from_numpy(v.x)).numpy()
    np.testing.assert_allclose(emb.forward(v.x), ref, rtol=1e-4, atol=1e-5)
    z = emb.embed(v.x)
    assert abs(np.sqrt((z.astype(np.float64) ** 2).sum(1).mean()) - 2.0) < 1e-3
    _, prior = _prior(_inputs(graph).x.shape[1])
    path = str(tmp_path / "both.npz")
    save_models(path, prior=prior, embedding=emb)
    p2, e2 = load_models(path)
    assert np.array_equal(e2.embed(v.x), z) and p2.gamma == prior.gamma
    seg = overseg.segment(xyz, 40, features=feats, model=emb, return_details=True)
    assert seg.mode == "boundary" and seg.attributes == ("intensity", "rgb")
    assert seg.graph.layout.width == base.width + 3
    both = overseg.segment(xyz, 40, features=feats, model=path, return_details=True)
    assert both.n_superpoints == 40
    assert np.array_equal(overseg.segment(xyz, 40, features=feats, model=(prior, emb)),
                          both.labels)  # fmt: skip


def test_chunked_edge_probabilities_equal_whole(graph):
    from overseg.model.boundary import edge_probabilities

    x = _inputs(graph).x
    _, prior = _prior(x.shape[1])
    whole = prior.probability(x)
    for chunk in (1000, 1 << 18):
        p, present = edge_probabilities(prior, graph.descriptors, graph.layout, graph.local,
                                        graph.neighbors, graph.edges, graph.voxel_size,
                                        graph.features, chunk=chunk)  # fmt: skip
        np.testing.assert_allclose(p, whole, rtol=1e-6, atol=1e-7)
        assert present == ("intensity", "rgb")
