"""The overseg command line, run as `python -m overseg` in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import subprocess_env

REPO = Path(__file__).resolve().parents[2]


def run(*args, cwd=None, timeout=300):
    env = subprocess_env()
    return subprocess.run(
        [sys.executable, "-m", "overseg", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


def one_line_error(res):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr and "error:" in lines[0]
    return lines[0]


def write_las(
    path: Path, n: int = 20000, seed: int = 0, offset=(650000.0, 6860000.0, 40.0)
) -> np.ndarray:
    laspy = pytest.importorskip("laspy")
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.random((n // 2, 2)) * 30, rng.normal(0, 0.02, n // 2)]
    roof = np.c_[rng.random((n - n // 2, 2)) * 10 + 10, 5 + rng.normal(0, 0.02, n - n // 2)]
    xyz = np.r_[ground, roof] + offset
    hdr = laspy.LasHeader(point_format=6, version="1.4")
    hdr.offsets = np.array(offset)
    hdr.scales = np.array([0.001, 0.001, 0.001])
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = np.r_[np.full(n // 2, 2), np.full(n - n // 2, 6)].astype(np.uint8)
    las.intensity = rng.integers(0, 1000, n).astype(np.uint16)
    las.write(str(path))
    return xyz


@pytest.mark.parametrize("cmd", [[], ["segment"], ["render"], ["demo"]])
def test_help(cmd):
    res = run(*cmd, "--help")
    assert res.returncode == 0, res.stderr
    assert "usage:" in res.stdout


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    one_line_error(run("segment"))
    one_line_error(
        run("segment", tmp_path / "in.laz", "-o", tmp_path / "o.laz", "--n-superpoints", "-3")
    )
    one_line_error(
        run("segment", tmp_path / "in.laz", "-o", tmp_path / "o.laz", "--voxel-size", "abc")
    )
    one_line_error(run("no-such-command"))
    msg = one_line_error(run("segment", tmp_path / "missing.laz", "-o", tmp_path / "o.laz"))
    assert "missing.laz" in msg


def test_corrupt_file_exit_2(tmp_path):
    bad = tmp_path / "bad.laz"
    bad.write_bytes(b"LASF" + os.urandom(300))
    one_line_error(run("segment", bad, "-o", tmp_path / "o.laz", "--model", "none"))
    txt = tmp_path / "bad.ply"
    txt.write_text("this is not a ply file\n")
    one_line_error(run("render", txt, "-o", tmp_path / "o.png"))


def test_segment_then_render(tmp_path):
    laspy = pytest.importorskip("laspy")
    src = tmp_path / "scan.laz"
    xyz = write_las(src, n=10000)
    out = tmp_path / "seg.laz"
    pic = tmp_path / "seg.png"
    res = run(
        "segment",
        src,
        "-o",
        out,
        "--n-superpoints",
        "60",
        "--model",
        "none",
        "--picture",
        pic,
        "-q",
    )
    assert res.returncode == 0, res.stderr
    assert "points" in res.stdout and "superpoints" in res.stdout
    las = laspy.read(str(out))
    assert len(las.points) == len(xyz)
    sp = np.asarray(las["superpoint"]).astype(np.int64)
    assert 54 <= len(np.unique(sp)) <= 66
    np.testing.assert_allclose(np.c_[las.x, las.y, las.z], xyz, atol=1e-3)
    assert pic.stat().st_size > 500
    pic2 = tmp_path / "render.png"
    res = run("render", out, "-o", pic2)
    assert res.returncode == 0, res.stderr
    assert pic2.stat().st_size > 500
    res = run("render", out, "-o", pic2, "--superpoints", "nope")
    assert "nope" in one_line_error(res)


def test_segment_tiled(tmp_path):
    laspy = pytest.importorskip("laspy")
    src = tmp_path / "scan.laz"
    xyz = write_las(src, n=6000)
    out = tmp_path / "tiled.laz"
    res = run(
        "segment",
        src,
        "-o",
        out,
        "--model",
        "none",
        "--tile-size",
        "15",
        "--halo",
        "2",
        "--scheduler",
        "serial",
        "-q",
    )
    assert res.returncode == 0, res.stderr
    sp = np.asarray(laspy.read(str(out))["superpoint"]).astype(np.int64)
    assert len(sp) == len(xyz)
    np.testing.assert_array_equal(np.unique(sp), np.arange(sp.max() + 1))


def test_demo_offline(tmp_path):
    out = tmp_path / "demo"
    res = run("demo", "-o", out, "--points", "15000")
    assert res.returncode == 0, res.stderr
    for name in ("demo.laz", "demo.png", "metrics.json"):
        assert (out / name).stat().st_size > 0
    m = json.loads((out / "metrics.json").read_text())
    for key in ("ooa", "br", "bp", "n_superpoints", "n_points"):
        assert key in m
    assert m["n_points"] == 15000 and 0 <= m["bp"] <= 100 and m["ooa"] > 50
    assert "OOA" in res.stdout
    # the other mode on the same scene (the bundled encoder when the default is geometric)
    try:
        import torch  # noqa: F401
    except ImportError:
        return
    o = m["other_mode"]
    assert (
        {o["mode"], m["mode"]} == {"geometric", "model"}
        and o["n_superpoints"] > 0
        and o["ooa"] > 50
    )
    assert f"{o['mode']} mode" in res.stdout
    res2 = run("demo", "-o", tmp_path / "demo2", "--points", "15000", "--no-compare")
    assert res2.returncode == 0 and "other_mode" not in json.loads(
        (tmp_path / "demo2" / "metrics.json").read_text()
    )
