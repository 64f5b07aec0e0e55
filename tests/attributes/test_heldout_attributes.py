"""evaluate_heldout modes with an attribute spec: the columns of the one rule, averaged per
evaluation sample (the measurement behind DEFAULT_ATTRIBUTES)."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import evaluate as ev
from overseg import ops, synthetic
from overseg.errors import InputError
from overseg.evaluate import heldout
from overseg.evaluate.heldout import rule_summary
from overseg.pipeline import attribute_columns

KW = {"counts": (40,), "areas": (100.0,), "threads": 1}


@pytest.fixture(scope="module")
def cloud():
    c = synthetic.generate_scene("urban", n_points=6_000, seed=11, extent=(30.0, 30.0), rgb=True,
                                 attributes=True)  # fmt: skip
    c.meta["name"] = "urban11"
    return c


def _rows(res, mode):
    return [r for r in res["results"] if r["mode"] == mode]


def test_attribute_modes_segment_with_the_rule_per_sample(cloud, monkeypatch):
    seen = {}
    real = heldout.evaluate_scene

    def spy(sc, method, target, **kw):
        seen.setdefault(method, []).append(sc.features())
        return real(sc, method, target, **kw)

    monkeypatch.setattr(heldout, "evaluate_scene", spy)
    modes = {"auto": {"model": None, "attributes": "auto"},
             "xyz": {"model": None, "attributes": "none"}}  # fmt: skip
    res = ev.evaluate_heldout([cloud], modes, **KW)
    feats = seen["overseg-geometric"]
    auto, xyz = feats[0], feats[2]  # two settings per mode, modes in order
    assert xyz is None
    cols = attribute_columns(cloud, "auto")
    grid = ops.voxelize(cloud.xyz, 0.05)
    np.testing.assert_allclose(auto, ops.voxel_mean(cols.values, grid), rtol=0, atol=0)
    sc = ev.prepare_scene(cloud)
    assert len(auto) == sc.n_points
    assert all(r["attributes"] == list(cols.names) for r in _rows(res, "auto"))
    assert all(r["attributes"] == [] for r in _rows(res, "xyz"))
    assert res["modes"]["auto"] == {"model": None, "attributes": "auto"}


def test_plain_modes_keep_the_scene_columns(cloud):
    plain = ev.evaluate_heldout([cloud], {"geometric": None}, **KW)
    mixed = ev.evaluate_heldout(
        [cloud], {"geometric": None, "xyz": {"model": None, "attributes": "none"}}, **KW
    )
    for a, b in zip(_rows(plain, "geometric"), _rows(mixed, "geometric")):
        assert (a["ooa"], a["br"], a["bp"], a["n_superpoints"]) == (
            b["ooa"], b["br"], b["bp"], b["n_superpoints"])  # fmt: skip
        assert "attributes" not in a and "attributes" not in b


def test_rule_summary_names_the_settings_as_the_rule(cloud):
    res = ev.evaluate_heldout([cloud], {"xyz": {"model": None, "attributes": "none"}}, **KW)
    keys = set(rule_summary(res))
    assert keys == {("xyz", "40"), ("xyz", "100m2")}


def test_attribute_modes_need_per_point_fields(cloud, tmp_path):
    modes = {"a": {"model": None, "attributes": "auto"}}
    sc = ev.prepare_scene(cloud)
    with pytest.raises(InputError, match="needs the scene's per-point fields"):
        ev.evaluate_heldout([sc], modes, **KW)
    with pytest.raises(InputError, match="needs the scene's per-point fields"):
        ev.evaluate_heldout(["synthetic:urban:2000"], modes, **KW)
    with pytest.raises(InputError, match="no such file"):
        ev.evaluate_heldout([str(tmp_path / "nope.laz")], modes, **KW)
    with pytest.raises(InputError, match=r"modes\['a'\]: expected a model argument or a dict"):
        ev.evaluate_heldout([cloud], {"a": {"model": None}}, **KW)
    with pytest.raises(InputError, match="no field 'nope'"):
        ev.evaluate_heldout([cloud], {"a": {"model": None, "attributes": "nope"}}, **KW)
