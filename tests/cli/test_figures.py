"""Issue 24 item 5: the pictures of segment --picture, render, demo and evaluate --figures are
figures (render_figure: a title, panel titles with the superpoint count, a scale bar and a
legend), not the bare render_bev panels."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import cli, io, render, synthetic
from overseg.cli import demo as demo_cli
from overseg.cli import segment as seg_cli
from overseg.cli import visual as visual_cli
from overseg.evaluate import plots


@pytest.fixture
def titles(monkeypatch):
    """The title of every render_figure call of the CLI and of evaluate."""
    seen = []
    real = render.render_figure

    def spy(*a, **k):
        seen.append(k.get("title"))
        return real(*a, **k)

    for mod in (seg_cli, visual_cli, demo_cli):
        monkeypatch.setattr(mod, "render_figure", spy)
    monkeypatch.setattr(render, "render_figure", spy)
    return seen


def _png_size(path):
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def test_segment_picture_and_render_are_figures(tmp_path, titles):
    pytest.importorskip("PIL")
    cloud = synthetic.generate_scene("urban", n_points=4000, seed=0)
    src = tmp_path / "scan.npz"
    io.write(src, cloud)
    out, pic, pic2 = tmp_path / "o.npz", tmp_path / "o.png", tmp_path / "r.png"
    assert cli.main(["segment", str(src), "-o", str(out), "--model", "none", "-q",
                     "--n-superpoints", "40", "--picture", str(pic), "--threads", "1"]) == 0
    assert cli.main(["render", str(out), "-o", str(pic2)]) == 0
    assert titles == ["scan.npz", "o.npz: superpoint"]
    sp = np.asarray(io.read(out).attributes["superpoint"]).astype(np.int64)
    bare = render.render_bev(cloud.xyz, sp, np.asarray(cloud.labels), threads=1)
    w, h = _png_size(pic)
    assert h > bare.shape[0] and (w, h) != bare.shape[1::-1]  # title, legend, scale bar


def test_demo_picture_is_a_figure(tmp_path, titles):
    pytest.importorskip("PIL")
    out = tmp_path / "demo"
    assert cli.main(["demo", "-o", str(out), "--points", "3000", "--n-superpoints", "30",
                     "--model", "none", "--no-compare", "--threads", "1"]) == 0
    assert len(titles) == 1 and titles[0].startswith("overseg demo: 3,000 points (")
    assert (out / "demo.png").exists()


def test_evaluate_figures_are_figures(tmp_path, titles):
    class Scene:
        name, xyz, labels = "s1", np.random.default_rng(0).random((500, 3)) * 10, None

    sp = (np.arange(500) % 7).astype(np.int64)
    paths = plots.render_figures({"_scenes": [Scene], "_superpoints": {("s1", "grid", 7): sp}},
                                 str(tmp_path), threads=1)
    assert titles == ["s1: grid, target 7"] and len(paths) == 1
