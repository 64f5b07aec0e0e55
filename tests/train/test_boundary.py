"""Training of the learned contour prior (overseg.train.boundary): resume, a tiny end-to-end
run on generated scenes, the default rule."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("torch")

from overseg import evaluate  # noqa: E402
from overseg.synthetic import generate_scene  # noqa: E402
from overseg.train import boundary as tb  # noqa: E402

SYN = (("urban", 8000, 11), ("street", 8000, 12))


def _cfg(epochs=3):
    return tb.BoundaryTrainConfig(epochs=epochs, batch_size=512, hidden=(8,), threads=1)


def test_split_run_equals_one_run(tmp_path):
    one = tb.train_boundary(str(tmp_path / "a"), _cfg(), files=(), synthetic=SYN, log=str)
    two_dir = str(tmp_path / "b")
    tb.train_boundary(two_dir, _cfg(), files=(), synthetic=SYN, stop_epoch=1, log=str)
    two = tb.train_boundary(two_dir, _cfg(), files=(), synthetic=SYN, log=str)
    assert one.meta["epochs_done"] == two.meta["epochs_done"] == 3
    for a, b in zip(one.weights + one.biases, two.weights + two.biases):
        assert np.array_equal(a, b)
    # resume=False starts over (same seed -> the same prior)
    again = tb.train_boundary(two_dir, _cfg(), files=(), synthetic=SYN, resume=False, log=str)
    assert np.array_equal(again.weights[0], one.weights[0])


def test_tiny_end_to_end(tmp_path):
    prior = tb.train_boundary(str(tmp_path / "r"), _cfg(4), files=(), synthetic=SYN, log=str)
    cloud = generate_scene("urban", n_points=8000, seed=21, attributes=True, rgb=True)
    sc = evaluate.prepare_scene(cloud, name="s", threads=1)
    sg = tb.scene_graph(sc, threads=1)
    p = prior.probability(sg.x)
    v = sg.valid
    # better than chance at telling class changes (balanced accuracy)
    yy = sg.y[v] > 0
    bal = 0.5 * ((p[v][yy] > 0.5).mean() + (p[v][~yy] <= 0.5).mean())
    assert bal > 0.6
    rows = tb.evaluate_boundary([sg], {"geometric": None, "prior": (prior, (), 1.0, 0.5)},
                                counts=(40,), areas=(100.0,), threads=1, log=str)  # fmt: skip
    s = tb.summarise(rows)
    assert set(s) == {("geometric", "40"), ("geometric", "100m2"), ("prior", "40"),
                      ("prior", "100m2")}  # fmt: skip
    assert all(0 <= r["ooa"] <= 100 for r in s.values())


def test_default_rule():
    def sc(ooa, br, bp):
        return {"ooa": ooa, "br": br, "bp": bp}

    base = {("geometric", s): sc(95, 90, 40) for s in tb.DEFAULT_RULE["settings"]}
    win = {**base, **{("v", s): sc(95.1, 90.1, 39.5) for s in tb.DEFAULT_RULE["settings"]}}
    assert tb.meets_default_rule(win, "v")
    lose = {**win, ("v", "1050"): sc(96, 89.9, 45)}
    assert not tb.meets_default_rule(lose, "v")
    bp = {**win, ("v", "25m2"): sc(96, 91, 38.9)}
    assert not tb.meets_default_rule(bp, "v")


def test_fixed_size_count():
    class S:
        xyz = np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [0.2, 0.7, 3], [9.5, 9.5, 1]])

    assert tb.fixed_size_count(S, 1.0) == 3
    assert tb.fixed_size_count(S, 100.0) == 1


def test_cli_backbone_boundary(tmp_path, monkeypatch, capsys):
    from overseg import cli
    from overseg.model.boundary import load_models

    seen = {}

    def fake_prior(run_dir, cfg, *, root, resume, stop_epoch, log):
        seen.update(run_dir=run_dir, cfg=cfg, root=root, resume=resume, stop_epoch=stop_epoch)
        return tb.BoundaryPrior(np.zeros(2, np.float32), np.ones(2, np.float32),
                                [np.zeros((2, 1), np.float32)], [np.zeros(1, np.float32)],
                                meta={"epochs_done": 2})  # fmt: skip

    def fake_emb(run_dir, cfg, *, dim, weight, root, resume, stop_epoch, log):
        seen.update(dim=dim, weight=weight)
        return tb.BoundaryEmbedding(np.zeros(2, np.float32), np.ones(2, np.float32),
                                    [np.zeros((2, dim), np.float32)],
                                    [np.zeros(dim, np.float32)], weight=weight,
                                    meta={"epochs_done": 2})  # fmt: skip

    monkeypatch.setattr(tb, "train_boundary", fake_prior)
    monkeypatch.setattr(tb, "train_embedding", fake_emb)
    data = tmp_path / "data"
    data.mkdir()
    rc = cli.main(["train", str(data), "-o", str(tmp_path / "run"), "--backbone", "boundary",
                   "--epochs", "2", "--resume", "--stop-epoch", "1", "--seed", "4",
                   "--out-dim", "3", "--embed-weight", "2"])  # fmt: skip
    assert rc == 0
    assert seen["root"] == str(data) and seen["resume"] and seen["stop_epoch"] == 1
    assert seen["cfg"].epochs == 2 and seen["cfg"].seed == 4
    assert seen["dim"] == 3 and seen["weight"] == 2.0
    assert '"epochs_done": [2, 2]' in capsys.readouterr().out
    prior, emb = load_models(str(tmp_path / "run" / "boundary.npz"))
    assert prior is not None and emb.dim == 3 and emb.weight == 2.0
    assert seen["cfg"].target == "class"
    # --target region: the teacher-region target, its own file names
    rc = cli.main(["train", str(data), "-o", str(tmp_path / "run"), "--backbone", "boundary",
                   "--epochs", "2", "--target", "region", "--quiet"])  # fmt: skip
    assert rc == 0 and seen["cfg"].target == "region"
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["prior"].endswith("prior_region.npz") and out["both"].endswith("boundary_region.npz")
    assert os.path.exists(out["both"])
