import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import subprocess_env
from overseg import evaluate as ev
from overseg import ops

pytest.importorskip("overseg.synthetic")

SCENE = "synthetic:urban:20000:2"


@pytest.fixture(scope="module")
def scenes():
    return [ev.prepare_scene(SCENE), ev.prepare_scene("synthetic:urban:15000:5")]


def test_prepare_scene_protocol(scenes):
    sc = scenes[0]
    # one sample per 0.05 m voxel: samples are voxel means with the majority label
    assert sc.n_points <= sc.n_raw_points
    g = ops.voxelize(sc.xyz, 0.05)
    assert g.n_voxels == sc.n_points
    assert sc.labels.dtype == np.int64 and sc.labels.min() >= -1
    assert sc.class_names[0] == "ground"
    # directed k=20 edges i->j, each node has 20 out-edges, no self loops
    assert sc.edges.shape == (20 * sc.n_points, 2)
    assert np.all(np.bincount(sc.edges[:, 0], minlength=sc.n_points) == 20)
    assert not np.any(sc.edges[:, 0] == sc.edges[:, 1])
    # a prepared scene is taken as it is (evaluate, evaluate_heldout and training pass them)
    assert ev.prepare_scene(sc, grid=1.0, k=3) is sc


def test_micro_average_equals_summed_counts(scenes):
    res = ev.evaluate(scenes, ["grid", "vccs"], 150)
    assert len(res["results"]) == 4
    for s in res["summary"]:
        rows = [r for r in res["results"] if r["method"] == s["method"]]
        corr = sum(r["ooa_correct"] for r in rows)
        tot = sum(r["ooa_total"] for r in rows)
        assert s["ooa"] == pytest.approx(100.0 * corr / tot)
        assert s["br"] == pytest.approx(
            100.0 * sum(r["gt_recalled"] for r in rows) / sum(r["gt_transitions"] for r in rows)
        )
        assert s["bp"] == pytest.approx(
            100.0 * sum(r["pred_correct"] for r in rows) / sum(r["pred_transitions"] for r in rows)
        )
        for r in rows:  # per-scene percentages are consistent with the counts
            assert r["ooa"] == pytest.approx(100.0 * r["ooa_correct"] / r["ooa_total"])
    # the micro-average equals the metrics of the disjoint union of the scenes
    res2 = ev.evaluate(scenes, ["grid"], 150, keep_superpoints=True)
    sp = [res2["_superpoints"][(sc.name, "grid", 150)] for sc in scenes]
    off = len(scenes[0].labels)
    labels = np.concatenate([sc.labels for sc in scenes])
    sup = np.concatenate([sp[0], sp[1] + sp[0].max() + 1])
    edges = np.concatenate([scenes[0].edges, scenes[1].edges + off])
    bm = ops.boundary_metrics(labels, sup, edges, tolerance=1)
    oa = ops.oracle_accuracy(labels, sup)
    s = res2["summary"][0]
    assert s["br"] == pytest.approx(bm.recall) and s["bp"] == pytest.approx(bm.precision)
    assert s["ooa"] == pytest.approx(oa.ooa)


def test_bisection_hits_target(scenes):
    for method in ("grid", "vccs"):
        row = ev.evaluate_scene(scenes[0], method, 200)
        assert abs(row["n_superpoints"] - 200) <= 10, row
        assert row["bisection_runs"] >= 1 and row["seconds_total"] >= row["seconds"] >= 0


def test_unknown_method_and_markdown(scenes):
    with pytest.raises(ValueError, match="methods"):
        ev.evaluate(scenes[:1], ["nope"], 100)
    res = ev.evaluate(scenes[:1], ["grid"], [60, 120])
    md = ev.to_markdown(res)
    assert "| grid | 60 |" in md and "| grid | 120 |" in md


def test_package_reexports_every_module_name():
    import importlib

    names = []
    for mod in ("runs", "tables", "scenes", "plots", "consistency", "heldout"):
        m = importlib.import_module(f"overseg.evaluate.{mod}")
        names += m.__all__
        for name in m.__all__:
            assert getattr(ev, name) is getattr(m, name), name
    assert ev.__all__ == names and len(set(names)) == len(names)


def test_markdown_table():
    assert ev.markdown_table(["a", "b c"], [[1, "x"], [2.5, None]]) == [
        "| a | b c |",
        "|---|---|",
        "| 1 | x |",
        "| 2.5 | None |",
    ]
    assert ev.markdown_table(["a"], []) == ["| a |", "|---|"]


def test_cli_json_markdown_curves(tmp_path):
    out_json, out_md, png = tmp_path / "r.json", tmp_path / "r.md", tmp_path / "c.png"
    env = subprocess_env()
    cmd = [
        sys.executable,
        "-m",
        "overseg",
        "evaluate",
        SCENE,
        "--methods",
        "grid,grid3d",
        "--n-superpoints",
        "80,160",
        "--json",
        str(out_json),
        "--markdown",
        str(out_md),
        "--curves",
        str(png),
        "--quiet",
        "--threads",
        "1",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    data = json.loads(out_json.read_text())
    assert {r["method"] for r in data["results"]} == {"grid", "grid3d"}
    assert len(data["summary"]) == 4 and data["protocol"]["k"] == 20
    assert "| method | target |" in out_md.read_text()
    from PIL import Image

    im = Image.open(png)
    assert im.size[0] > 600 and im.size[1] > 300
    # bad input: one-line error, exit code 2
    p = subprocess.run(
        [sys.executable, "-m", "overseg", "evaluate", "/nonexistent.laz"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert p.returncode == 2 and "no such file" in p.stderr


def test_feature_consistency_and_plot(tmp_path):
    rng = np.random.default_rng(0)
    n = 3000
    lab = rng.integers(0, 3, n)
    lab[:100] = -1
    blocks = rng.integers(0, 4, n)
    good = np.eye(3)[np.maximum(lab, 0)] * 5 + rng.normal(0, 0.1, (n, 3))  # separable embedding
    fc = ev.feature_consistency(good, lab, blocks, queries_per_class=50, pool_size=500)
    assert fc["classes"] == [0, 1, 2]
    for setting in ("same_block", "cross_block"):
        assert fc["mean"][setting][1] == pytest.approx(100.0)
        assert fc["mean"][setting][10] == pytest.approx(100.0)
    # random neighbours: chance level of ~1/3 per class
    assert 20 < fc["mean"]["random"][10] < 47
    noise = rng.normal(0, 1, (n, 8))
    fc2 = ev.feature_consistency(noise, lab, blocks, queries_per_class=50, pool_size=500)
    assert fc2["mean"]["same_block"][5] < 50
    png = tmp_path / "f4.png"
    ev.plot_consistency(fc, str(png), ["a", "b", "c"])
    assert png.stat().st_size > 1000
    assert np.array_equal(
        ev.block_ids(np.array([[0, 0, 0], [11, 0, 0], [0, 25, 1.0]]), 10.0), [0, 2, 1]
    )


def test_bad_arguments_are_named(scenes, tmp_path):
    from overseg.errors import InputError

    sc = scenes[1]
    cases = [
        (lambda: ev.to_markdown({}), r"result: expected a result of overseg.evaluate.evaluate\(\), "
                                     r"missing the key\(s\) \['summary', 'results'\]"),
        (lambda: ev.to_markdown([]), r"result: expected a result of .*, got list"),
        (lambda: ev.write_json(None, tmp_path / "r.json"), r"result: expected a result"),
        (lambda: ev.write_json({}, None), r"path: expected a file or folder name"),
        (lambda: ev.heldout_markdown({"summary": []}), r"result: .*evaluate_heldout.*'results'"),
        (lambda: ev.plot_curves({}, str(tmp_path / "c.png")), r"result: .*\['summary'\]"),
        (lambda: ev.summarize([{"method": "grid"}]), r"rows\[0\]: expected a dict with the keys"),
        (lambda: ev.summarize(3.5), r"rows: expected the rows of overseg.evaluate.evaluate"),
        (lambda: ev.nesting_cost(None), r"summary: expected the output of summarize\(\)"),
        (lambda: ev.run_method("scene.las", "grid", 10), r"sc: expected an overseg.evaluate."
                                                         r"EvalScene \(from prepare_scene\)"),
        (lambda: ev.run_method(sc, ["grid"], 10), r"methods: expected names from overseg, "),
        (lambda: ev.run_method(sc, "grid", 10, params=[1]), r"params: expected a dict"),
        (lambda: ev.scene_metrics(None, np.zeros(3)), r"sc: expected an overseg.evaluate.EvalS"),
        (lambda: ev.evaluate_nested(sc, "overseg", 5), r"targets: expected a list of counts"),
        (lambda: ev.evaluate(None), r"scenes: expected a list of scenes, got NoneType"),
        (lambda: ev.evaluate(sc, "grid"), r"methods: expected a list of method names, got str"),
        (lambda: ev.evaluate([np.zeros((4, 2))], ["grid"]), r"scene: expected a path, a 'synth"),
        (lambda: ev.prepare_scene(3.5), r"scene: expected a path, a 'synthetic:KIND"),
        (lambda: ev.count_superpoints("ab"), r"sp: expected a 1-D integer array"),
        (lambda: ev.block_ids(np.zeros((4, 1)), 1.0), r"xyz: expected shape \(N, 2\+\)"),
        (lambda: ev.feature_consistency(3.5, [0], [0]), r"embeddings: expected shape \(N, C\)"),
        (lambda: ev.plot_consistency({}, "x.png"), r"fc: expected a feature_consistency\(\) dict"),
        (lambda: ev.render_figures({}, None), r"out_dir: expected a file or folder name"),
    ]
    for call, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            call()
    assert ev.count_superpoints([]) == 0
    assert len(ev.block_ids(np.zeros((0, 3)), 1.0)) == 0


def test_every_method_is_overseg_or_a_baseline():
    # run_method dispatches METHODS to overseg or baselines.run (no third kind)
    from overseg import baselines

    assert set(ev.METHODS) - {"overseg", "overseg-geometric"} == set(baselines.METHODS)
