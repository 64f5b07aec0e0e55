"""Hybrid encoder: inputs, checkpoints, segmentation and resumable training."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from overseg import (  # noqa: E402
    ops,  # noqa: E402
    segment,
    synthetic,
)
from overseg.evaluate import prepare_scene  # noqa: E402
from overseg.model import load_model, save_checkpoint  # noqa: E402
from overseg.model.hybrid import HYBRID_INPUTS, build_hybrid, hybrid_embed, hybrid_inputs  # noqa: E402
from overseg.train import block_inputs, train_hybrid  # noqa: E402
from train.test_train import make_dataset  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    return synthetic.generate_scene("urban", n_points=40_000, seed=3)


def test_inputs_are_finite_rotation_invariant_and_match_their_names(scene):
    x, reg, size = block_inputs(scene.xyz, scene.labels, threads=1)
    assert x.shape[1] == len(HYBRID_INPUTS) and x.dtype == np.float32 and np.isfinite(x).all()
    assert len(reg) == len(x) and size > 0
    # first block = ops.geometric_features of the same neighbourhood
    g = ops.voxelize(scene.xyz, size, threads=1)
    local = (g.means - g.origin).astype(np.float32)
    nb, _ = ops.knn_graph(local, 12, 1, threads=1)
    eig = ops.geometric_features(local, nb, threads=1).as_array()
    assert np.allclose(x[:, :4], eig)
    # a rotation about z and a shift leave the inputs unchanged (up to float rounding), all
    # but verticality (SPG's definition sums component-wise |eigenvectors|)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    h = np.zeros(len(local), np.float32) + 1.0
    x0 = hybrid_inputs(local, nb, g.counts, h, voxel_size=size, threads=1)
    moved = (local @ rot.T + [5.0, -3.0, 2.0]).astype(np.float32)
    x1 = hybrid_inputs(moved, nb, g.counts, h, voxel_size=size, threads=1)
    close = np.isclose(x0, x1, atol=2e-3)
    assert close[:, [c for c, n in enumerate(HYBRID_INPUTS) if "verticality" not in n]].all()


def test_checkpoint_round_trip_loads_with_weights_only(tmp_path, scene):
    net = build_hybrid(hidden=16, out_dim=8, embed_weight=0.7)
    net.set_standardisation(np.arange(len(HYBRID_INPUTS)) * 0.1, np.ones(len(HYBRID_INPUTS)) * 2)
    path = save_checkpoint(tmp_path / "h.pt", net)
    ck = torch.load(path, weights_only=True)  # plain dicts of tensors and simple types
    assert ck["config"]["backbone"] == "hybrid"
    again = load_model(path)
    x = np.random.default_rng(0).normal(size=(300, len(HYBRID_INPUTS))).astype(np.float32)
    a = hybrid_embed(net.eval(), x)
    b = hybrid_embed(again, x)
    assert np.array_equal(a, b) and np.allclose(np.linalg.norm(a, axis=1), 1, atol=1e-5)
    assert again.embed_weight == pytest.approx(0.7)


def test_segment_with_a_hybrid_model(scene):
    net = build_hybrid().eval()
    det = segment(scene.xyz, 300, model=net, threads=1, return_details=True)
    assert det.mode == "model" and abs(det.n_superpoints - 300) <= 30
    assert len(det.labels) == len(scene.xyz)
    # embed_weight 0: the embedding columns are zero, so the partition is geometric mode's
    net.config["embed_weight"] = 0.0
    a = segment(scene.xyz, 300, model=net, threads=1)
    b = segment(scene.xyz, 300, model=None, threads=1)
    assert np.array_equal(a, b)


def test_training_learns_logs_validates_and_resumes(tmp_path):
    ds = make_dataset(tmp_path / "ds", n_blocks=6, size=12.0, density=5.0)
    val = [prepare_scene(synthetic.generate_scene("urban", n_points=20_000, seed=9), threads=1)]
    kw = dict(val_scenes=val, epochs=4, batch_blocks=2, threads=1, val_target=100, seed=1)
    full = train_hybrid(ds, tmp_path / "full", **kw)
    hist = full["history"]
    assert len(hist) == 4 and hist[-1]["loss"] < hist[0]["loss"]
    assert all(0 <= h["val_ooa"] <= 100 and 0 <= h["val_br"] <= 100 for h in hist)
    assert (tmp_path / "full" / "best.pt").is_file() and (tmp_path / "full" / "log.jsonl").is_file()
    # interrupted after 2 epochs, then resumed: the same weights as the uninterrupted run
    train_hybrid(ds, tmp_path / "split", stop_epoch=2, **kw)
    res = train_hybrid(ds, tmp_path / "split", resume=True, **kw)
    assert res["epochs_done"] == 4
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "split" / "last.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_training_pools_several_datasets_and_recomputes_a_stale_cache(tmp_path):
    a = make_dataset(tmp_path / "a", n_blocks=3, seed=1, size=12.0, density=5.0)
    b = make_dataset(tmp_path / "b", n_blocks=2, seed=2, size=9.0, density=8.0)
    kw = dict(epochs=1, batch_blocks=2, threads=1, seed=0)
    one = train_hybrid(a, tmp_path / "run", **kw)
    assert one["epochs_done"] == 1
    with np.load(tmp_path / "run" / "inputs.npz") as z:
        n_one = len(z["offsets"]) - 1
    both = train_hybrid(
        [a, b], tmp_path / "run", **kw
    )  # same run folder: the cached inputs are stale
    assert both["epochs_done"] == 1
    with np.load(tmp_path / "run" / "inputs.npz") as z:
        off = z["offsets"]
        assert len(off) - 1 == n_one + 2
    xa = block_inputs(*_block(a, 0))[0]
    xb = block_inputs(*_block(b, 1))[0]
    with np.load(tmp_path / "run" / "inputs.npz") as z:
        assert np.array_equal(z["x"][off[0] : off[1]], xa)
        assert np.array_equal(z["x"][off[n_one + 1] : off[n_one + 2]], xb)


def _block(directory, i):
    from overseg.dataset import DistillationDataset

    s = DistillationDataset(directory, as_numpy=True).read(i)
    return s["coord"], s["region"]


def test_train_cli_refuses_several_datasets_for_other_backbones(tmp_path, capsys):
    from overseg.cli.train import main

    a = make_dataset(tmp_path / "a", n_blocks=2, seed=1)
    assert main([str(a), str(a), "-o", str(tmp_path / "r"), "--backbone", "ptv3"]) == 2
    assert "several datasets need --backbone hybrid" in capsys.readouterr().err
