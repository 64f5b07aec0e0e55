"""The held-back validation protocol (issue 21 item 4): fixed counts and fixed superpoint
sizes from the occupied ground area, per file and micro-averaged."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import subprocess_env
from overseg import evaluate as ev
from overseg import protocol
from overseg.errors import InputError

synthetic = pytest.importorskip("overseg.synthetic")

REPO = Path(__file__).resolve().parents[2]


def scene(n: int, seed: int, extent: float) -> ev.EvalScene:
    cloud = synthetic.generate_scene("urban", n_points=n, seed=seed, extent=(extent, extent))
    return ev.prepare_scene(cloud, name=f"urban{seed}_{extent:g}m")


@pytest.fixture(scope="module")
def scenes():
    return [scene(12_000, 1, 30.0), scene(20_000, 2, 60.0)]


def test_occupied_ground_area_counts_xy_cells_once():
    xyz = np.array(
        [
            [0.1, 0.2, 0.0],
            [0.9, 0.9, 25.0],  # same 1 m cell, other height: counted once
            [2.5, 3.5, 1.0],
            [-0.5, -0.5, 0.0],  # cells are aligned on multiples of the cell, negative too
            [1.0, 0.0, 0.0],  # on a face: cell floor(x) = 1
        ]
    )
    assert ev.occupied_ground_area(xyz) == 4.0
    assert ev.occupied_ground_area(xyz, 0.5) == 5 * 0.25
    assert ev.occupied_ground_area(np.zeros((0, 3))) == 0.0
    rng = np.random.default_rng(0)
    pts = rng.random((5000, 3)) * [40.0, 25.0, 10.0] + [5e5, 5e6, 100.0]
    for cell in (1.0, 2.0, 0.25):
        ref = len(np.unique(np.floor(pts[:, :2] / cell), axis=0)) * cell * cell
        assert ev.occupied_ground_area(pts, cell) == pytest.approx(ref)
    with pytest.raises(InputError, match="cell"):
        ev.occupied_ground_area(xyz, 0.0)


def test_superpoints_for_area_and_settings():
    assert ev.superpoints_for_area(2500.0, 25.0) == 100
    assert ev.superpoints_for_area(2500.0, 100.0) == 25
    assert ev.superpoints_for_area(37.5, 25.0) == 2  # half up
    assert ev.superpoints_for_area(10.0, 100.0) == 1  # at least one
    assert ev.superpoints_for_area(0.0, 25.0) == 1
    for bad in (-1.0, np.nan, True, "1"):
        with pytest.raises(InputError, match="area_m2"):
            ev.superpoints_for_area(bad, 25.0)
    with pytest.raises(InputError, match="m2_per_superpoint"):
        ev.superpoints_for_area(100.0, 0)
    assert ev.HELDOUT_COUNTS == (250, 1050, 4000) and ev.HELDOUT_AREAS == (25.0, 100.0)
    assert ev.heldout_settings(10_000.0) == [
        ("count=250", 250),
        ("count=1050", 1050),
        ("count=4000", 4000),
        ("area=25m2", 400),
        ("area=100m2", 100),
    ]
    with pytest.raises(InputError, match="counts"):
        ev.heldout_settings(100.0, counts=(10.0,))


def test_fixed_size_settings_give_the_same_superpoint_size(scenes):
    res = ev.evaluate_heldout(scenes, counts=(60,), areas=(25.0, 100.0))
    assert [s["scene"] for s in res["scenes"]] == [sc.name for sc in scenes]
    areas = [s["ground_area_m2"] for s in res["scenes"]]
    assert areas[1] > 3 * areas[0]  # the 60 m scene covers about 4x the ground
    for info, sc in zip(res["scenes"], scenes):
        assert info["ground_area_m2"] == ev.occupied_ground_area(sc.xyz)
    rows = res["results"]
    assert len(rows) == 2 * 1 * 3  # files x modes x settings
    assert {r["mode"] for r in rows} == {"geometric"}
    assert all(r["method"] == "overseg-geometric" for r in rows)
    by = {(r["scene"], r["setting"]): r for r in rows}
    for sc, area in zip(scenes, areas):
        assert by[(sc.name, "count=60")]["target"] == 60
        for a in (25.0, 100.0):
            r = by[(sc.name, f"area={a:g}m2")]
            assert r["target"] == ev.superpoints_for_area(area, a)
            assert abs(r["n_superpoints"] - r["target"]) <= max(1, 0.1 * r["target"])
            assert r["m2_per_superpoint"] == pytest.approx(area / r["n_superpoints"])
    # the fixed count gives the two scenes very different superpoint sizes, the fixed size not
    fixed = [by[(sc.name, "count=60")]["m2_per_superpoint"] for sc in scenes]
    sized = [by[(sc.name, "area=25m2")]["m2_per_superpoint"] for sc in scenes]
    assert fixed[1] / fixed[0] > 3 and 0.8 < sized[1] / sized[0] < 1.25


def test_scores_are_per_file_and_micro_averaged(scenes):
    res = ev.evaluate_heldout(scenes, counts=(40, 120), areas=(50.0,))
    summary = res["summary"]
    assert [s["setting"] for s in summary] == ["count=40", "count=120", "area=50m2"]
    for s in summary:
        rows = [r for r in res["results"] if r["setting"] == s["setting"]]
        assert s["files"] == len(rows) == 2
        # micro average: raw counts summed over the files
        c = protocol.combine(rows)
        for key in ("ooa", "br", "bp", "ooa_correct", "gt_recalled", "pred_correct"):
            assert s[key] == c[key]
        assert s["ooa_total"] == sum(r["ooa_total"] for r in rows)
        # each row is the protocol's score of that file
        for r in rows:
            assert 0 <= r["bp"] <= 100 and r["gt_transitions"] > 0
    md = ev.heldout_markdown(res)
    assert "| mode | count=40 | count=120 | area=50m2 |" in md
    g = summary[0]
    assert f"| geometric | {g['ooa']:.2f} / {g['br']:.2f} / {g['bp']:.2f} |" in md
    assert md.count("| urban1_30m |") == 3 and md.count("| urban2_60m |") == 3
    assert "urban1_30m" not in ev.heldout_markdown(res, per_file=False)


def test_a_model_mode_next_to_geometric_mode(scenes):
    pytest.importorskip("torch")
    res = ev.evaluate_heldout(
        scenes[:1], {"geometric": None, "learned": "default"}, counts=(50,), areas=()
    )
    rows = {r["mode"]: r for r in res["results"]}
    assert set(rows) == {"geometric", "learned"}
    assert rows["learned"]["method"] == "overseg" and rows["geometric"]["method"] == (
        "overseg-geometric"
    )
    assert res["modes"] == {"geometric": None, "learned": "default"}
    assert [s["mode"] for s in res["summary"]] == ["geometric", "learned"]


def test_input_errors(scenes):
    with pytest.raises(InputError, match="modes"):
        ev.evaluate_heldout(scenes, {})
    with pytest.raises(InputError, match="scenes"):
        ev.evaluate_heldout([])
    with pytest.raises(InputError, match="areas"):
        ev.evaluate_heldout(scenes, areas=(0.0,))
    with pytest.raises(InputError, match="counts/areas"):
        ev.evaluate_heldout(scenes, counts=(), areas=())


def test_bench_validation_writes_the_table(tmp_path):
    out, js = tmp_path / "v.md", tmp_path / "v.json"
    cmd = [
        sys.executable, str(REPO / "benchmarks" / "bench_validation.py"),
        "synthetic:urban:8000:3", "synthetic:street:8000:4", "--counts", "30",
        "--areas", "50", "--label-field", "labels", "--label-map", "synthetic",
        "--quiet", "-o", str(out), "--json", str(js),
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, env=subprocess_env(), timeout=300)
    assert run.returncode == 0, run.stderr
    md = out.read_text()
    assert "## bench_validation: geometric on 2 held-back file(s)" in md
    assert "| mode | count=30 | area=50m2 |" in md and "| geometric |" in md
    data = json.loads(js.read_text())
    assert len(data["results"]) == 4 and data["protocol"]["counts"] == [30]
