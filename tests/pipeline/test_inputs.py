"""overseg.pipeline.inputs.attribute_columns: the one attribute rule of segment() and the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import attributes as A
from overseg.errors import InputError
from overseg.io import PointCloud
from overseg.pipeline.inputs import as_features, attribute_columns, is_cloud


def _cloud(n=300):
    rng = np.random.default_rng(2)
    return PointCloud(rng.random((n, 3)) * 10, {
        "intensity": rng.integers(0, 4000, n).astype(np.uint16),
        "red": rng.integers(0, 255, n).astype(np.uint16),
        "green": rng.integers(0, 255, n).astype(np.uint16),
        "blue": rng.integers(0, 255, n).astype(np.uint16),
        "point_source_id": (np.arange(n) % 2).astype(np.uint16),
    })  # fmt: skip


def test_clouds_get_point_attributes():
    c = _cloud()
    for spec in ("auto", "rgb", ["intensity", "blue"]):
        got = attribute_columns(c, spec)
        ref = A.point_attributes(c, spec)
        assert got.names == ref.names
        np.testing.assert_array_equal(got.values, ref.values)
    assert attribute_columns(c, "none") is None and attribute_columns(c, None) is None
    empty = attribute_columns(PointCloud(c.xyz), "auto")
    assert empty.features is None and "intensity" in empty.report.absent


def test_arrays_have_no_fields():
    xyz = _cloud().xyz
    assert not is_cloud(xyz) and is_cloud(_cloud())
    for spec in ("auto", "none", None, "", []):
        assert attribute_columns(xyz, spec) is None
    with pytest.raises(InputError, match=r"'intensity', 'red' named, but the points are an array"):
        attribute_columns(xyz, "intensity,red")
    with pytest.raises(InputError, match="attributes: expected 'auto', 'none' or a list"):
        attribute_columns(xyz, 1.5)


def test_bad_fields_and_features():
    c = _cloud()
    with pytest.raises(InputError, match="no field 'nir'"):
        attribute_columns(c, "nir")
    c.attributes["red"] = np.ones(10)
    with pytest.raises(InputError, match=r"'red'.*expected 300 rows"):
        attribute_columns(c, "auto")
    with pytest.raises(InputError, match="features: expected one row per point"):
        as_features(np.zeros((299, 2)), 300)
    with pytest.raises(InputError, match="features"):
        as_features(np.full(300, np.nan), 300)
