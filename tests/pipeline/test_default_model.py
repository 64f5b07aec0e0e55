"""The default of ``model`` follows the held-back measurement: one constant, used everywhere."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import overseg
import pytest
from overseg import cli, pipeline, segment, synthetic
from overseg.pipeline import DEFAULT_MODEL


def _parsed_model(command: str, tmp_path) -> object:
    parser = cli.build_parser()
    argv = {
        "segment": ["segment", str(tmp_path / "in.las"), "-o", str(tmp_path / "out.las")],
        "demo": ["demo", "-o", str(tmp_path / "demo")],
    }[command]
    return parser.parse_args(argv).model


def test_documented_default_is_what_segment_and_the_cli_use(tmp_path):
    assert DEFAULT_MODEL in (None, "default")
    assert inspect.signature(segment).parameters["model"].default == DEFAULT_MODEL
    assert inspect.signature(pipeline.segment).parameters["model"].default == DEFAULT_MODEL
    for command in ("segment", "demo"):
        assert _parsed_model(command, tmp_path) == DEFAULT_MODEL
    # the model card and the README state the same default
    card = overseg.__file__.rsplit("/", 1)[0] + "/weights/README.md"
    text = open(card, encoding="utf-8").read()
    phrase = "model=None" if DEFAULT_MODEL is None else 'model="default"'
    assert f"default of `overseg.segment` is `{phrase}`" in text


def test_segment_without_a_model_argument_is_the_default_mode():
    xyz = synthetic.generate_scene("urban", n_points=20_000, seed=5).xyz
    det = segment(xyz, 150, threads=1, return_details=True)
    want = "geometric" if DEFAULT_MODEL is None else "model"
    assert det.mode == want
    assert np.array_equal(det.labels, segment(xyz, 150, model=DEFAULT_MODEL, threads=1))


def test_learned_mode_is_one_argument_away_and_falls_back_loudly(monkeypatch, tmp_path):
    pytest.importorskip("torch")
    from overseg.model import inference

    xyz = synthetic.generate_scene("urban", n_points=20_000, seed=6).xyz
    det = segment(xyz, 150, model="default", threads=1, return_details=True)
    assert det.mode == "model"
    # bundled weights missing: a RuntimeWarning names the fallback, geometric mode runs
    monkeypatch.setattr(
        inference, "weights_path", lambda name=inference.DEFAULT_WEIGHTS: tmp_path / name
    )
    with pytest.warns(RuntimeWarning, match="falling back to geometric"):
        det = segment(xyz, 150, model="default", threads=1, return_details=True)
    assert det.mode == "geometric"
    assert np.array_equal(det.labels, segment(xyz, 150, model=None, threads=1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        segment(xyz, 150, model=None, threads=1)  # geometric mode asked for: no warning
