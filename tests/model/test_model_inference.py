"""Checkpoints, load_model and the tiled embed() of overseg.model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from overseg.errors import InputError
from overseg.model import build_model, embed, inference, load_model, save_checkpoint


def _cloud(rng, n=6000, extent=30.0, offset=(650000.0, 6860000.0, 40.0)):
    xy = rng.uniform(0, extent, (n, 2))
    z = (
        0.3 * np.sin(xy[:, 0] / 4)
        + np.where((xy[:, 0] % 10) < 4, 3.0, 0.0)
        + rng.normal(0, 0.02, n)
    )
    return np.c_[xy, z] + np.asarray(offset)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model("ptv3", "tiny", voxel_size=0.5).eval()


def test_embed_shape_dtype_and_norm(model, rng):
    xyz = _cloud(rng)
    z = embed(model, xyz, threads=1)
    assert z.shape == (len(xyz), model.out_dim) and z.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-4)
    assert embed(model, np.zeros((0, 3)), threads=1).shape == (0, model.out_dim)
    # float32 input at UTM scale works too (recentred in float64 internally)
    assert embed(model, xyz.astype(np.float32), threads=1).shape == z.shape


def test_chunking_invariance_in_tile_cores(model, rng):
    xyz = _cloud(rng, n=6000, extent=30.0)
    whole = embed(model, xyz, tile=100.0, threads=1)
    tiled = embed(model, xyz, tile=15.0, halo=6.0, threads=1)
    cos = (whole * tiled).sum(1)
    assert np.median(cos) > 0.98
    assert np.mean(cos > 0.9) > 0.9
    # max_points forces a quadtree split, and gives the same kind of agreement
    split = embed(model, xyz, tile=100.0, halo=6.0, max_points=2000, threads=1)
    assert np.median((whole * split).sum(1)) > 0.98


def test_tiles_cover_every_point_once(model, rng):
    xy = rng.uniform(3.0, 33.0, (5000, 2))
    xy[:50] = 3.0 + np.round((xy[:50] - 3.0) / 15.0) * 15.0  # points on tile edges
    for max_points in (10**9, 400):
        tiles = inference._tiles(xy, 16.0, 2.0, max_points)
        seen = np.zeros(len(xy), dtype=int)
        for core, members in tiles:
            seen[core] += 1
            assert len(core) <= max_points
            np.testing.assert_array_equal(members[: len(core)], core)
            if max_points == 10**9:
                # one tile per 16 m grid cell; members = every point within 2 m of its square
                lo = np.floor(xy[core[0]] / 16.0) * 16.0
                near = ((xy >= lo - 2.0) & (xy < lo + 18.0)).all(axis=1)
                np.testing.assert_array_equal(np.sort(members), np.flatnonzero(near))
        assert (seen == 1).all()
    assert len(inference._tiles(xy, 16.0, 2.0, 10**9)) == 9  # 3 x 3 tiles on multiples of 16 m
    for tile, halo in ((7.5, 3.0), (10.0, 2.0)):
        z = embed(model, _cloud(rng, n=3000), tile=tile, halo=halo, threads=1)
        np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-4)  # no row left empty
    grid = np.stack(np.meshgrid(np.arange(0, 30.01, 2.5), np.arange(0, 30.01, 2.5)), -1).reshape(
        -1, 2
    )
    z = embed(model, np.c_[grid, np.zeros(len(grid))] + 1000.0, tile=7.5, halo=3.0, threads=1)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-4)


def test_embed_into_out_view(model, rng):
    xyz = _cloud(rng, n=2000, extent=15.0)
    ref = embed(model, xyz, threads=1)
    wide = np.full((len(xyz), model.out_dim + 3), 7.0, dtype=np.float32)
    got = embed(model, xyz, threads=1, out=wide[:, : model.out_dim])
    assert np.shares_memory(got, wide)
    np.testing.assert_array_equal(wide[:, : model.out_dim], ref)
    assert (wide[:, model.out_dim :] == 7.0).all()
    for bad in (
        np.zeros((len(xyz), model.out_dim)),
        np.zeros((3, model.out_dim), np.float32),
        [[0.0]],
    ):
        with pytest.raises(InputError, match="out"):
            embed(model, xyz, threads=1, out=bad)


def test_embed_is_deterministic_and_threads_independent(model, rng):
    xyz = _cloud(rng, n=2000, extent=15.0)
    a = embed(model, xyz, threads=1)
    b = embed(model, xyz, threads=2)
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_checkpoint_roundtrip(tmp_path, rng):
    torch.manual_seed(1)
    m = build_model("sparseconv", "tiny", voxel_size=0.5, recipe=("offset", "feat"), n_feat=1)
    path = save_checkpoint(tmp_path / "m.pt", m, note="x")
    loaded = load_model(path)
    assert loaded.config == m.config and not loaded.training
    xyz = _cloud(rng, n=2000)
    f = rng.uniform(0, 1, (len(xyz), 1)).astype(np.float32)
    np.testing.assert_allclose(
        embed(m, xyz, f, threads=1), embed(loaded, xyz, f, threads=1), atol=1e-6
    )
    assert load_model(str(path)).config == m.config
    with pytest.raises(InputError, match="features"):
        embed(loaded, xyz, None)
    with pytest.raises(InputError, match="features"):
        embed(loaded, xyz, np.zeros((len(xyz), 3), np.float32))


def test_model_without_feat_recipe_ignores_features(model, rng):
    xyz = _cloud(rng, n=1000)
    np.testing.assert_allclose(
        embed(model, xyz, None, threads=1),
        embed(model, xyz, np.ones((1000, 2)), threads=1),
        atol=1e-6,
    )


def test_load_model_specs(tmp_path, monkeypatch, model):
    assert load_model(model) is model
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.pt")
    monkeypatch.setattr(
        inference, "weights_path", lambda name=inference.DEFAULT_WEIGHTS: tmp_path / name
    )
    with pytest.raises(FileNotFoundError, match="bundled"):
        load_model("default")
    bad = tmp_path / "bad.pt"
    torch.save({"hello": 1}, bad)
    with pytest.raises(InputError, match="not an overseg model"):
        load_model(bad)
    with pytest.raises(InputError):
        load_model(torch.nn.Linear(2, 2))


def test_bundled_default_model_loads_and_embeds(rng):
    path = inference.weights_path()
    if not path.is_file():
        pytest.fail(f"bundled weights missing: {path}")
    from overseg.model.hybrid import HYBRID_INPUTS, HybridEncoder, hybrid_embed

    m = load_model("default")
    assert path.stat().st_size < 5 * 1024 * 1024
    assert isinstance(m, HybridEncoder) and not m.training
    z = hybrid_embed(m, rng.normal(size=(3000, len(HYBRID_INPUTS))).astype(np.float32), threads=1)
    assert z.shape == (3000, m.out_dim) and np.isfinite(z).all()
    # embed() runs point encoders; the hybrid encoder is refused with a pointer to segment()
    with pytest.raises(InputError, match=r"embed\(\) runs a point encoder.*overseg.segment"):
        embed("default", _cloud(rng, n=500))
