"""overseg demo: the scene segmented by the attribute rule of overseg segment --features."""

from __future__ import annotations

import json

import numpy as np
import pytest
from overseg import io, segment, synthetic
from overseg.cli import main
from overseg.pipeline import DEFAULT_ATTRIBUTES


@pytest.mark.parametrize("spec", [None, "auto", "none"])
def test_demo_uses_the_attribute_rule(tmp_path, capsys, spec):
    out = tmp_path / "demo"
    argv = ["demo", "-o", str(out), "--points", "15000", "--no-compare", "--model", "none"]
    assert main(argv + ([] if spec is None else ["--features", spec])) == 0
    line = capsys.readouterr().out
    scene = synthetic.generate_scene("urban", n_points=15000, seed=0)
    want = segment(scene, 1000, model=None, attributes=DEFAULT_ATTRIBUTES if spec is None
                   else spec, return_details=True)  # fmt: skip
    got = io.read(out / "demo.laz").attributes["superpoint"].astype(np.int64)
    np.testing.assert_array_equal(got, want.labels)
    m = json.loads((out / "metrics.json").read_text())
    assert m["attributes"] == list(want.attributes)
    if spec == "auto":  # the scene's intensity, normalised per scan
        assert m["attributes"] == ["intensity"] and "attributes: intensity" in line
        assert not np.array_equal(got, segment(scene.xyz, 1000, model=None))
    else:
        assert m["attributes"] == [] and "geometry only" in line


def test_demo_bad_features_is_one_line(tmp_path, capsys):
    argv = ["demo", "-o", str(tmp_path / "d"), "--points", "2000", "--features", "nir"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--features" in err[0] and "nir" in err[0]
