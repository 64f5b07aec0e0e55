"""segment(PointCloud): the scan's attributes by the one rule (pipeline.inputs.attribute_columns),
reported in Segmentation.attributes, defaulting by the held-back measurement."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import overseg
import pytest
from overseg import attributes as A
from overseg import synthetic
from overseg.errors import InputError
from overseg.io import PointCloud
from overseg.pipeline import DEFAULT_ATTRIBUTES, attribute_columns

REPO = Path(__file__).resolve().parents[2]
RECORD = REPO / "benchmarks" / "attributes" / "heldout_test.json"
N_SP = 120


@pytest.fixture(scope="module")
def scan():
    return synthetic.generate_scene("urban", n_points=12_000, seed=4, rgb=True, attributes=True,
                                    nir=True)  # fmt: skip


AUTO = ("intensity", "red", "green", "blue", "nir", *A.RETURN_COLUMNS)


def test_cloud_default_is_the_measured_default(scan):
    seg = overseg.segment(scan, N_SP, return_details=True)
    named = overseg.segment(scan, N_SP, attributes=DEFAULT_ATTRIBUTES, return_details=True)
    assert np.array_equal(seg.labels, named.labels)
    if DEFAULT_ATTRIBUTES == "none":  # geometry only: the same as the bare coordinates
        assert np.array_equal(seg.labels, overseg.segment(scan.xyz, N_SP))
        assert seg.attributes == ()


def test_auto_uses_the_rule_and_reports_it(scan):
    seg = overseg.segment(scan, N_SP, attributes="auto", return_details=True)
    assert seg.attributes == AUTO
    cols = A.point_attributes(scan, "auto")
    assert cols.names == AUTO
    # the same columns given by hand are the same segmentation
    by_hand = overseg.segment(scan.xyz, N_SP, features=cols.values)
    assert np.array_equal(seg.labels, by_hand)
    assert not np.array_equal(seg.labels, overseg.segment(scan.xyz, N_SP))


def test_named_lists_keep_their_order(scan):
    seg = overseg.segment(scan, N_SP, attributes="rgb,intensity", return_details=True)
    assert seg.attributes == ("red", "green", "blue", "intensity")
    seg = overseg.segment(scan, N_SP, attributes=["intensity"], return_details=True)
    assert seg.attributes == ("intensity",)


def test_explicit_features_follow_the_attribute_columns(scan):
    extra = np.arange(len(scan.xyz), dtype=np.float64) % 7
    seg = overseg.segment(scan, N_SP, attributes="intensity", features=extra,
                          return_details=True)  # fmt: skip
    assert seg.attributes == ("intensity", "feature_0")
    cols = attribute_columns(scan, "intensity").values
    ref = overseg.segment(scan.xyz, N_SP, features=np.column_stack([cols, extra]))
    assert np.array_equal(seg.labels, ref)
    # features= alone on a cloud, and the (N, 3 + C) columns of an array, stay as before
    own = overseg.segment(scan, N_SP, features=extra, attributes="none", return_details=True)
    assert own.attributes == ("feature_0",)
    assert np.array_equal(own.labels, overseg.segment(scan.xyz, N_SP, features=extra))
    wide = overseg.segment(np.column_stack([scan.xyz, extra]), N_SP, return_details=True)
    assert wide.attributes == ("feature_0",) and np.array_equal(wide.labels, own.labels)


def test_absent_attributes_are_absent_not_zero_filled():
    rng = np.random.default_rng(0)
    cloud = PointCloud(rng.random((3000, 3)) * 20, {"intensity": rng.integers(0, 900, 3000)})
    seg = overseg.segment(cloud, 40, attributes="auto", return_details=True)
    assert seg.attributes == ("intensity",)
    report = attribute_columns(cloud, "auto").report
    assert {"red", "green", "blue", "nir"} <= set(report.absent)
    # nothing at all: geometry only, identical to the coordinates
    bare = PointCloud(cloud.xyz)
    seg = overseg.segment(bare, 40, attributes="auto", return_details=True)
    assert seg.attributes == () and np.array_equal(seg.labels, overseg.segment(cloud.xyz, 40))


def test_arrays_stay_geometry_only(scan):
    for spec in ("auto", "none", None):
        seg = overseg.segment(scan.xyz, N_SP, attributes=spec, return_details=True)
        assert seg.attributes == ()
    with pytest.raises(InputError, match="array without named fields"):
        overseg.segment(scan.xyz, N_SP, attributes="intensity")


def test_nested_levels_report_the_attributes(scan):
    h = overseg.segment(scan, [200, 50], attributes="intensity", return_details=True)
    flat = overseg.segment(scan, [200, 50], attributes="intensity")
    assert all(np.array_equal(a, b) for a, b in zip(h.labels, flat))


# ------------------------------------------------------------------ bad input


def test_bad_inputs_raise_clear_errors(scan):
    n = len(scan.xyz)
    with pytest.raises(InputError, match=r"features: expected one row per point"):
        overseg.segment(scan, N_SP, features=np.zeros(n - 1))
    with pytest.raises(InputError, match="no field 'reflectance'"):
        overseg.segment(scan, N_SP, attributes="intensity,reflectance")
    with pytest.raises(InputError, match="attributes: expected 'auto', 'none' or a list"):
        overseg.segment(scan, N_SP, attributes=3)
    bad = PointCloud(scan.xyz.copy(), {"intensity": np.ones(n)})
    bad.attributes["intensity"][5] = np.nan
    with pytest.raises(InputError, match=r"intensity.*NaN or inf in 1 point.*row 5"):
        overseg.segment(bad, N_SP, attributes="auto")
    short = PointCloud(scan.xyz.copy(), {"intensity": np.ones(n)})
    short.attributes["intensity"] = np.ones(n - 3)  # changed after the checks of PointCloud
    with pytest.raises(InputError, match=rf"intensity.*expected {n} rows"):
        overseg.segment(short, N_SP, attributes="intensity")
    with pytest.raises(InputError, match="PointCloud.labels: expected shape"):
        PointCloud(scan.xyz, labels=np.zeros(n + 1, np.int64))
    # NaN in a field that is not used is not an error
    ok = PointCloud(scan.xyz, {"intensity": np.arange(n) % 50, "other": np.full(n, np.nan)})
    assert overseg.segment(ok, N_SP, attributes="intensity").shape == (n,)


# ------------------------------------------------------------------ the default's measurement


def test_the_default_follows_the_recorded_measurement():
    """benchmarks/attributes/heldout_test.json (bench_attributes.py on the model card's
    held-back test files) under the defaults' rule decides DEFAULT_ATTRIBUTES."""
    pytest.importorskip("torch")  # overseg.train imports the learned models' package
    from overseg.train.boundary import DEFAULT_RULE, meets_default_rule

    rec = json.loads(RECORD.read_text())
    from overseg.train.boundary import TEST_FILES

    assert rec["files"] == [Path(f).name for f in TEST_FILES]
    assert rec["rule"] == {"settings": list(DEFAULT_RULE["settings"]),
                           "bp_max_loss": DEFAULT_RULE["bp_max_loss"]}  # fmt: skip
    summary = {(s["mode"], s["setting"].split("=")[-1]): s for s in rec["summary"]}
    wins = meets_default_rule(summary, "attributes", base="xyz")
    assert rec["meets_rule"] == wins
    assert DEFAULT_ATTRIBUTES == ("auto" if wins else "none") == rec["default"]


def test_rule_by_hand():
    """meets_default_rule as the brief states it: beat xyz on OOA and BR at every setting,
    BP at most 1 lower."""
    pytest.importorskip("torch")
    from overseg.train.boundary import meets_default_rule

    base = {"ooa": 95.0, "br": 80.0, "bp": 40.0}

    def summary(**change):
        out = {}
        for s in ("1050", "25m2", "100m2"):
            out[("xyz", s)] = base
            out[("attributes", s)] = {**base, "ooa": 95.1, "br": 80.1, "bp": 39.1, **change}
        return out

    assert meets_default_rule(summary(), "attributes", base="xyz")
    assert not meets_default_rule(summary(bp=38.9), "attributes", base="xyz")
    assert not meets_default_rule(summary(ooa=95.0), "attributes", base="xyz")
    assert not meets_default_rule(summary(br=79.0), "attributes", base="xyz")
