"""Checkpoints are read with torch.load(weights_only=True): plain data loads, a pickled
payload that would run code is refused before it runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import subprocess_env
from overseg.errors import InputError
from overseg.model import (
    build_model,
    embed,
    inference,
    load_checkpoint,
    load_model,
    save_checkpoint,
)


class _Payload:
    """Unpickling this object creates ``marker``: the stand-in for arbitrary code."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _trojan_checkpoint(tmp_path: Path) -> tuple[Path, Path]:
    """A checkpoint that is a valid overseg model plus one pickled payload entry."""
    marker = tmp_path / "payload_ran"
    model = build_model("ptv3", "tiny", out_dim=8)
    ck = {
        "format": "overseg-model",
        "version": 1,
        "config": model.config,
        "state_dict": model.state_dict(),
        "meta": _Payload(marker),
    }
    path = tmp_path / "trojan.pt"
    torch.save(ck, path)
    assert not marker.exists()
    return path, marker


def test_pickled_payload_is_refused_and_does_not_run(tmp_path):
    path, marker = _trojan_checkpoint(tmp_path)
    with pytest.raises(InputError, match="refused") as info:
        load_checkpoint(path)
    assert "could run code" in str(info.value) and str(path) in str(info.value)
    with pytest.raises(InputError, match="refused"):
        load_model(path)
    assert not marker.exists()
    # sanity check of the test itself: an unrestricted load does run the payload
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_segment_and_cli_refuse_a_pickled_payload(tmp_path, rng):
    import overseg
    from overseg import io

    path, marker = _trojan_checkpoint(tmp_path)
    xyz = rng.uniform(0, 10, (300, 3))
    with pytest.raises(InputError, match="refused"):
        overseg.segment(xyz, model=str(path), threads=1)
    las = tmp_path / "in.laz"
    io.write(las, io.PointCloud(xyz))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "overseg",
            "segment",
            str(las),
            "-o",
            str(tmp_path / "out.laz"),
            "--model",
            str(path),
        ],
        capture_output=True,
        text=True,
        env=subprocess_env(OMP_NUM_THREADS="1"),
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    assert "refused" in r.stderr and "Traceback" not in r.stderr
    assert not marker.exists() and not (tmp_path / "out.laz").exists()


def test_corrupt_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(InputError, match="not a readable torch checkpoint"):
        load_checkpoint(bad)


def test_training_checkpoint_state_loads_weights_only(tmp_path):
    """Optimizer, scheduler and RNG state round-trip through a weights_only load."""
    model = build_model("ptv3", "tiny", out_dim=8)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=5)
    batch = model.prepare([np.random.default_rng(0).uniform(0, 5, (200, 3))])
    model.point_embeddings(batch).pow(2).sum().backward()
    opt.step()
    sched.step()
    extra = dict(
        optimizer=opt.state_dict(),
        scheduler=sched.state_dict(),
        epoch=0,
        history=[{"loss": 1.5}],
        best_score=None,
        train_config={"recipe": ("offset", "height"), "lr": 1e-3},
        torch_rng=torch.get_rng_state(),
    )
    path = save_checkpoint(tmp_path / "last.pt", model, **extra)
    ck = load_checkpoint(path)
    opt2 = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-4)
    opt2.load_state_dict(ck["optimizer"])
    sched2 = torch.optim.lr_scheduler.CosineAnnealingLR(opt2, T_max=5)
    sched2.load_state_dict(ck["scheduler"])
    assert sched2.last_epoch == 1 and ck["train_config"]["recipe"] == ("offset", "height")
    for k, v in opt.state_dict()["state"].items():
        for name, t in v.items():
            assert torch.equal(
                torch.as_tensor(ck["optimizer"]["state"][k][name]), torch.as_tensor(t)
            )
    assert torch.equal(ck["torch_rng"], torch.get_rng_state())


def test_save_refuses_what_would_not_load(tmp_path):
    model = build_model("ptv3", "tiny", out_dim=8)
    with pytest.raises(InputError, match=r"checkpoint\['meta'\]\['where'\]: PosixPath"):
        save_checkpoint(tmp_path / "x.pt", model, meta={"where": tmp_path})
    with pytest.raises(InputError, match="float64 cannot be stored"):
        save_checkpoint(tmp_path / "x.pt", model, score=np.float64(1.0))
    assert not (tmp_path / "x.pt").exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".x.pt")]


def test_bundled_weights_load_unchanged(rng):
    """The bundled file is plain data: the weights_only load equals an unrestricted one."""
    path = inference.weights_path()
    trusted = torch.load(path, map_location="cpu", weights_only=False)
    model = load_model("default")
    state = model.state_dict()
    assert set(state) == set(trusted["state_dict"])
    for k, v in trusted["state_dict"].items():
        assert torch.equal(state[k], v), k
    if trusted["config"].get("backbone") == "hybrid":
        from overseg.model.hybrid import HYBRID_INPUTS, HybridEncoder, hybrid_embed

        reference = HybridEncoder(trusted["config"])
        reference.load_state_dict(trusted["state_dict"])
        x = rng.normal(size=(2000, len(HYBRID_INPUTS))).astype(np.float32)
        np.testing.assert_array_equal(
            hybrid_embed(model, x, threads=1), hybrid_embed(reference.eval(), x, threads=1)
        )
        return
    xyz = rng.uniform(0, 30, (2000, 3)) + np.array([650000.0, 6860000.0, 40.0])
    reference = inference.OversegModel(trusted["config"])
    reference.load_state_dict(trusted["state_dict"])
    np.testing.assert_array_equal(
        embed(model, xyz, threads=1), embed(reference.eval(), xyz, threads=1)
    )
