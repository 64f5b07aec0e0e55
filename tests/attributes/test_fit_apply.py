"""overseg.attributes.fit_attributes / AttributeNormaliser: the rule split into a fit on a scan
and a per-point apply, as tiled and streamed runs use it."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from overseg import attributes as A
from overseg.errors import InputError
from overseg.io import PointCloud


def _scan(n=6000, seed=0, lines=True):
    """Three overlapping flight lines with their own intensity calibration, 16-bit colour,
    NIR, returns, a multi-valued extra field and a constant one."""
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 60, (n, 3))
    line = np.minimum(xyz[:, 0] // 22, 2).astype(np.uint16) + 1
    line[rng.random(n) < 0.003] = 9  # a small line: too few points to overlap or to own stats
    gain = np.array([1.0, 1.0, 1.6, 0.7, 1, 1, 1, 1, 1, 1.2])[line]
    nr = rng.integers(1, 4, n)
    attrs = {
        "intensity": (rng.gamma(2.0, 300.0, n) * gain).astype(np.uint16),
        "red": rng.integers(0, 65535, n).astype(np.uint16),
        "green": rng.integers(0, 65535, n).astype(np.uint16),
        "blue": np.full(n, 7, np.uint16),
        "nir": rng.integers(0, 255, n).astype(np.uint16),
        "return_number": (1 + (rng.random(n) * nr).astype(int)).astype(np.uint8),
        "number_of_returns": nr.astype(np.uint8),
        "extra": rng.normal(size=(n, 2)),
    }
    if lines:
        attrs["point_source_id"] = line
    return PointCloud(xyz, attrs)


SPECS = ["auto", "none", "intensity", "rgb,nir", "returns,extra", ["blue", "intensity"]]


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("lines", [True, False])
def test_point_attributes_is_fit_then_apply(spec, lines):
    """Fit on the whole cloud + apply = point_attributes, bit for bit, and apply of any subset
    of the points gives the same rows (what every tile of a tiled run gets)."""
    cloud = _scan(lines=lines)
    ref = A.point_attributes(cloud, spec)
    fit = A.fit_attributes(cloud, spec)
    got = fit.apply(cloud)
    assert got.dtype == ref.values.dtype and got.shape == ref.values.shape
    assert got.tobytes() == ref.values.tobytes()
    assert fit.names == ref.names and fit.report == ref.report
    rng = np.random.default_rng(1)
    subsets = (np.arange(0, 6000, 7), np.flatnonzero(cloud.xyz[:, 0] > 41),
               rng.permutation(6000)[:900])
    for sel in subsets:
        part = fit.apply({k: v[sel] for k, v in cloud.attributes.items()})
        assert part.tobytes() == ref.values[sel].tobytes()


def test_per_line_fit_is_what_the_report_says():
    """Intensity per flight line: the fitted gains are align_flight_lines', the small line
    uses the scan's statistics, and the columns are normalised per line as documented."""
    cloud = _scan()
    fit = A.fit_attributes(cloud, "intensity")
    (rule,) = fit.rules
    assert rule.kind == "lines" and rule.aligned and fit.report.per_line
    _, calib = A.align_flight_lines(cloud.xyz, cloud.attributes["intensity"],
                                    cloud.attributes["point_source_id"])  # fmt: skip
    by_id = {t[0]: t for t in rule.lines}
    for c in calib:
        assert by_id[c["point_source_id"]][1:3] == (c["gain"], c["offset"])
    methods = {c["point_source_id"]: c["method"] for c in fit.report.line_calibration}
    assert methods[9] == "scan" and by_id[9][3:] == (rule.center[0], rule.spread[0])
    # a line the fit never saw gets gain 1, offset 0 and the scan's statistics
    unseen = fit.apply({"intensity": np.array([600], np.uint16),
                        "point_source_id": np.array([77], np.uint16)})  # fmt: skip
    want = np.clip((600.0 - rule.center[0]) / rule.spread[0], -A.CLIP, A.CLIP)
    np.testing.assert_allclose(unseen[:, 0], want, rtol=1e-6)


def test_record_is_small_picklable_and_json():
    cloud = _scan()
    fit = A.fit_attributes(cloud, "auto")
    assert fit.names == ("intensity", "red", "green", "nir", *A.RETURN_COLUMNS)
    assert "blue" in fit.report.constant  # constant -> absent
    assert fit.fields == ("intensity", "point_source_id", "red", "green", "nir",
                          "return_number", "number_of_returns")  # fmt: skip
    blob = pickle.dumps(fit)
    assert len(blob) < 4000 and pickle.loads(blob) == fit
    again = A.AttributeNormaliser.from_dict(json.loads(json.dumps(fit.to_dict())))
    assert again == fit
    assert again.apply(cloud).tobytes() == fit.apply(cloud).tobytes()


def test_raw_and_empty_fits():
    cloud = _scan(300)
    raw = A.fit_attributes(cloud, "rgb", normalise=False)
    np.testing.assert_array_equal(raw.apply(cloud), A.point_attributes(cloud, "rgb",
                                                                         normalise=False).values)
    empty = PointCloud(np.zeros((0, 3)), {k: v[:0] for k, v in cloud.attributes.items()})
    fit = A.fit_attributes(empty, "auto")
    assert fit.apply(empty).shape == (0, len(fit.names))
    full = fit.apply(cloud)  # fitted on nothing: zero spread, so the standardised columns are 0
    assert full.shape == (300, len(fit.names)) and not full[:, :-4].any()
    np.testing.assert_array_equal(full[:, -4:], A.point_attributes(cloud, "returns").values)


def test_apply_names_a_missing_field():
    fit = A.fit_attributes(_scan(300), "intensity,red")
    with pytest.raises(InputError, match="no field 'red'"):
        fit.apply({"intensity": np.zeros(3), "point_source_id": np.ones(3)})


def test_spec_fields():
    dims = ("X", "intensity", "return_number", "number_of_returns", "point_source_id", "red",
            "green", "blue", "classification")  # fmt: skip
    assert A.spec_fields("auto", dims) == ("intensity", "red", "green", "blue", "return_number",
                                           "number_of_returns", "point_source_id")  # fmt: skip
    assert A.spec_fields("rgb", dims) == ("red", "green", "blue")
    assert A.spec_fields("none", dims) == ()
    assert A.spec_fields("Intensity", dims) == ("intensity", "point_source_id")
    with pytest.raises(InputError, match="no field 'nir'"):
        A.spec_fields("intensity,nir", dims)
