"""Training: tiny datasets written in the store format, all backbones learn, checkpoints
resume, validation metrics, the CLI entry and DDP with 2 CPU processes (gloo)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import overseg
import pytest
import torch
from conftest import cli_argv, run_overseg, run_python
from overseg.dataset.store import FORMAT, write_manifest, write_shard
from overseg.model import load_model
from overseg.train import Augment, train


def _wall(rng, x0, y0, w, d, h, side, density):
    """Points on one vertical side (0..3) of a box."""
    m = int((w if side < 2 else d) * h * density)
    t = rng.uniform(0, 1, m)
    zz = rng.uniform(0, h, m)
    if side == 0:
        return np.c_[x0 + t * w, np.full(m, y0), zz]
    if side == 1:
        return np.c_[x0 + t * w, np.full(m, y0 + d), zz]
    if side == 2:
        return np.c_[np.full(m, x0), y0 + t * d, zz]
    return np.c_[np.full(m, x0 + w), y0 + t * d, zz]


def make_block(rng, size=16.0, density=6.0):
    """A ground plane cut into 4 m regions and two boxes (roof and each wall a region).

    Returns coords (n, 3) float32, region ids 0..K-1 and labels (0 ground, 1 building)."""
    n = int(size * size * density)
    g = rng.uniform(0, size, (n, 2))
    z = 0.05 * np.sin(g[:, 0] / 3) + rng.normal(0, 0.01, n)
    cell = (g[:, 0] // 4).astype(int) * 10 + (g[:, 1] // 4).astype(int)
    keep = np.ones(n, bool)
    boxes = []
    for _ in range(2):
        x0, y0 = rng.uniform(1, size - 6, 2)
        w, d = rng.uniform(3, 5, 2)
        h = rng.uniform(2, 5)
        boxes.append((x0, y0, w, d, h))
        keep &= ~((g[:, 0] > x0) & (g[:, 0] < x0 + w) & (g[:, 1] > y0) & (g[:, 1] < y0 + d))
    pts = [np.c_[g[keep], z[keep]]]
    reg = [cell[keep]]
    lab = [np.zeros(keep.sum(), int)]
    rid = 1000
    for x0, y0, w, d, h in boxes:
        m = int(w * d * density)
        roof = np.c_[
            rng.uniform(x0, x0 + w, m),
            rng.uniform(y0, y0 + d, m),
            np.full(m, h) + rng.normal(0, 0.01, m),
        ]
        parts = [roof] + [_wall(rng, x0, y0, w, d, h, side, density) for side in range(4)]
        for p in parts:
            pts.append(p)
            reg.append(np.full(len(p), rid))
            lab.append(np.ones(len(p), int))
            rid += 1
    xyz = np.concatenate(pts)
    _, region = np.unique(np.concatenate(reg), return_inverse=True)
    return xyz.astype(np.float32), region.astype(np.int64), np.concatenate(lab).astype(np.int64)


def make_dataset(directory, n_blocks=8, seed=0, size=16.0, density=6.0):
    """A dataset directory in the format of overseg.dataset.store (one shard, manifest)."""
    d = Path(directory)
    (d / "shards").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    samples, meta = [], []
    for i in range(n_blocks):
        xyz, region, label = make_block(rng, size, density)
        samples.append(
            dict(
                coord=xyz,
                feat=rng.uniform(0, 1, (len(xyz), 1)).astype(np.float32),
                region=region,
                label=label,
                origin=np.array([1000.0 * i, 0, 0]),
            )
        )
        h = hashlib.sha256(f"{seed}-{i}".encode()).hexdigest()
        meta.append(
            dict(
                block_hash=h,
                shard="s-0000.npz",
                key=i,
                source=f"synthetic-{i}",
                scene="s",
                block=[i, 0],
            )
        )
    write_shard(d / "shards" / "s-0000.npz", samples)
    write_manifest(
        d,
        {
            "format": FORMAT,
            "samples": meta,
            "settings": {"val_fraction": 0.25, "block_size": size},
            "feature_names": ["intensity"],
        },
    )
    return d


@pytest.fixture(scope="module")
def tiny_ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ds") / "tiny", n_blocks=8, size=12.0, density=5.0)


FAST = dict(
    epochs=3, batch_size=2, voxel_size=0.3, val_blocks=0, threads=1, progress=False, device="cpu"
)


@pytest.mark.parametrize("backbone", ["ptv3", "sparseconv", "kpconv"])
def test_every_backbone_learns(tiny_ds, tmp_path, backbone):
    res = train(tiny_ds, tmp_path / "run", backbone=backbone, **FAST)
    losses = [h["loss"] for h in res["history"]]
    assert len(losses) == 3 and all(np.isfinite(losses))
    assert losses[-1] < 0.8 * losses[0], losses
    m = load_model(tmp_path / "run" / "best.pt")
    assert m.config["backbone"] == backbone


def test_logs_checkpoints_and_resume(tiny_ds, tmp_path):
    run = tmp_path / "run"
    full = train(tiny_ds, tmp_path / "full", **{**FAST, "epochs": 2})
    first = train(tiny_ds, run, **{**FAST, "epochs": 2, "stop_epoch": 1})
    assert first["epochs_done"] == 1
    resumed = train(tiny_ds, run, resume=True, **{**FAST, "epochs": 2})
    assert resumed["epochs_done"] == 2 and len(resumed["history"]) == 2
    # resuming gives the same run as training straight through
    assert resumed["history"][-1]["loss"] == pytest.approx(full["history"][-1]["loss"], rel=1e-3)
    a = torch.load(run / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["state_dict"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-3, atol=1e-4)
    lines = (run / "log.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2]
    assert (run / "log.csv").read_text().splitlines()[0].startswith("epoch,loss,intra,inter,lr")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model"]["voxel_size"] == 0.3 and cfg["train"]["lr"] == 1e-3
    # a model loaded from the run embeds points
    m = load_model(run / "last.pt")
    assert m.config.get("block_size") == 12.0


def test_validation_metrics_are_logged(tiny_ds, tmp_path):
    res = train(tiny_ds, tmp_path / "run", **{**FAST, "epochs": 1, "val_blocks": 2, "val_every": 1})
    row = res["history"][-1]
    for key in ("val_loss", "val_ooa", "val_br", "val_bp", "val_superpoints"):
        assert key in row and np.isfinite(row[key]), key
    assert 0 <= row["val_ooa"] <= 100 and 0 <= row["val_br"] <= 100


def test_time_budget_stops_early(tiny_ds, tmp_path):
    res = train(tiny_ds, tmp_path / "run", **{**FAST, "epochs": 50, "time_budget": 0.01})
    assert res["stopped_early"] and res["epochs_done"] == 1


def test_augment_keeps_points_aligned_and_bounded():
    rng = np.random.default_rng(0)
    xyz, region, label = make_block(rng, 12.0, 5.0)
    s = dict(
        coord=xyz, region=region, label=label, feat=np.arange(len(xyz), dtype=np.float32)[:, None]
    )
    out = Augment(max_points=300)(s, np.random.default_rng(1))
    assert len(out["coord"]) == len(out["region"]) == len(out["label"]) == len(out["feat"]) <= 300
    kept = out["feat"][:, 0].astype(int)
    assert np.all(out["region"] == region[kept])
    # rotation/flip/scale preserve distances up to the scale factor (jitter is small)
    a = Augment(dropout=0, jitter=0, scale=(1.0, 1.0))(s, np.random.default_rng(2))
    d0 = np.linalg.norm(xyz[0] - xyz[1])
    assert np.linalg.norm(a["coord"][0] - a["coord"][1]) == pytest.approx(d0, rel=1e-4)


def test_bad_settings(tiny_ds, tmp_path):
    with pytest.raises(ValueError, match="unknown setting"):
        train(tiny_ds, tmp_path / "r", nonsense=1)
    with pytest.raises(ValueError):
        train(tiny_ds, tmp_path / "r", **{**FAST, "epochs": 0})


def _train_argv(dataset, out, **options) -> list[str]:
    """``overseg train`` of one quick epoch on one thread, no validation, then ``options``."""
    return cli_argv(
        "train", dataset, o=out, epochs=1, voxel_size=0.3, val_blocks=0, threads=1, quiet=True,
        **options
    )


def test_cli_train_entry(tiny_ds, tmp_path):
    out = tmp_path / "cli"
    r = run_overseg(*_train_argv(tiny_ds, out, batch_size=4), timeout=300, OMP_NUM_THREADS="1")
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["epochs_done"] == 1
    assert (out / "last.pt").is_file()


def test_ddp_two_cpu_processes(tiny_ds, tmp_path):
    out = tmp_path / "ddp"
    argv = _train_argv(tiny_ds, out, batch_size=2, device="cpu", backbone="sparseconv")
    r = run_python(
        "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", "-m", "overseg",
        *argv, timeout=300, OMP_NUM_THREADS="1"
    )
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["world_size"] == 2
    hist = torch.load(out / "last.pt", weights_only=True)["history"]
    assert len(hist) == 1
    # the DistributedSampler gives each rank its half of the training blocks; the logged
    # step count is summed over both ranks
    n_train = len(overseg.dataset.DistillationDataset(tiny_ds, split="train"))
    per_rank = math.ceil(n_train / 2)
    assert hist[0]["steps"] == 2 * math.ceil(per_rank / 2)
    assert load_model(out / "best.pt").config["backbone"] == "sparseconv"


def test_cpu_bf16_autocast_trains(tiny_ds, tmp_path):
    res = train(tiny_ds, tmp_path / "run", **{**FAST, "epochs": 2, "amp": "bf16"})
    losses = [h["loss"] for h in res["history"]]
    assert all(np.isfinite(losses)) and losses[-1] < losses[0]
