"""PLY files that CloudCompare loads with every field, and the CRS in every output format.

The CloudCompare tests run the real program (Debian package ``cloudcompare``, binary
``CloudCompare``, under ``xvfb-run``) in -SILENT mode: it opens the PLY and exports ASC with
a header line, which must list the superpoint field and every attribute. Skipped where
CloudCompare or xvfb-run is not installed.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import plyfile
import pytest
from overseg import io
from overseg.errors import InputError

WKT = (
    'PROJCS["RGF93 v1 / Lambert-93",GEOGCS["RGF93 v1",DATUM["Reseau_Geodesique_Francais_1993_v1",'
    'SPHEROID["GRS 1980",6378137,298.257222101]],PRIMEM["Greenwich",0],'
    'UNIT["degree",0.0174532925199433]],'
    'PROJECTION["Lambert_Conformal_Conic_2SP"],UNIT["metre",1],AUTHORITY["EPSG","2154"]]'
)


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3)) * 50 + [770000.0, 6277000.0, 100.0]
    attrs = {
        "intensity": rng.integers(0, 4000, n).astype(np.uint16),
        "classification": rng.integers(1, 7, n).astype(np.uint8),
        "gps_time": rng.random(n) * 1e5,
        "return_number": rng.integers(1, 4, n).astype(np.uint8),
    }
    return io.PointCloud(xyz, attrs, meta={"crs_wkt": WKT, "epsg": 2154})


def _props(path):
    return [p.name for p in plyfile.PlyData.read(str(path))["vertex"].properties]


@pytest.mark.parametrize("names", ["both", "plain", "cloudcompare"])
def test_ply_names_round_trip(tmp_path, names):
    cloud = _cloud()
    sp = np.arange(len(cloud)) // 7
    p = io.write(tmp_path / "a.ply", cloud, sp, ply_names=names)
    props = _props(p)
    if names != "plain":
        for k in ("superpoint", "classification", "gps_time", "return_number"):
            assert "scalar_" + k in props
        assert "scalar_intensity" not in props  # CloudCompare loads intensity by its own name
    if names != "cloudcompare":
        assert "superpoint" in props and "classification" in props
    else:
        assert "superpoint" not in props
    back = io.read(p)
    # the plain names, once each, with the same values
    assert sorted(back.attributes) == sorted([*cloud.attributes, "superpoint"])
    np.testing.assert_array_equal(back.attributes["superpoint"], sp)
    for k, v in cloud.attributes.items():
        np.testing.assert_array_equal(back.attributes[k], v)
    # writing what was read gives the same file layout again
    p2 = io.write(tmp_path / "b.ply", back, ply_names=names)
    assert _props(p2) == props


def test_ply_names_keep_distinct_scalar_fields(tmp_path):
    """A file's own ``foo`` and ``scalar_foo`` with different values both survive."""
    xyz = np.random.default_rng(0).random((50, 3))
    cloud = io.PointCloud(
        xyz, {"foo": np.arange(50, dtype=np.int32), "scalar_foo": np.zeros(50, np.int32)}
    )
    p = io.write(tmp_path / "a.ply", cloud)
    assert _props(p).count("scalar_foo") == 1
    back = io.read(p)
    assert sorted(back.attributes) == ["foo", "scalar_foo"]
    np.testing.assert_array_equal(back.attributes["scalar_foo"], 0)
    with pytest.raises(InputError, match="ply_names"):
        io.write(tmp_path / "c.ply", cloud, ply_names="cc")


@pytest.mark.parametrize("ext", ["ply", "npz", "csv", "xyz", "npy", "laz"])
def test_crs_survives_every_format(tmp_path, ext):
    cloud = _cloud()
    p = io.write(tmp_path / f"a.{ext}", cloud, np.zeros(len(cloud), np.int64))
    back = io.read(p)
    assert back.meta["crs_wkt"] == WKT
    if ext in ("ply", "npz"):
        assert back.meta["epsg"] == 2154
    if ext in ("csv", "xyz", "npy"):
        assert (tmp_path / "a.prj").read_text().strip() == WKT
    else:
        assert not (tmp_path / "a.prj").exists()
    # and through a second format: written as LAS (a WKT VLR on a new header) and PLY again
    # (text columns come back as float64, which the LAS writer cannot put in sub-byte fields)
    if ext in ("csv", "xyz", "npy"):
        back = io.PointCloud(back.xyz, meta=back.meta)
    las = io.read(io.write(tmp_path / "b.laz", back))
    assert las.meta["crs_wkt"].rstrip("\x00").strip() == WKT
    ply = io.read(io.write(tmp_path / "c.ply", las))
    assert ply.meta["crs_wkt"] == WKT
    assert not [
        c for c in ply.meta["ply_comments"] if c.startswith("crs")
    ]  # no duplicated CRS lines


def test_crs_absent_and_multiline(tmp_path):
    xyz = np.random.default_rng(0).random((20, 3))
    plain = io.PointCloud(xyz)
    assert "crs_wkt" not in io.read(io.write(tmp_path / "a.ply", plain)).meta
    assert "crs_wkt" not in io.read(io.write(tmp_path / "a.npz", plain)).meta
    io.write(tmp_path / "a.csv", plain)
    assert not (tmp_path / "a.prj").exists()
    # multi-line WKT (as in many .prj files) is stored on one line
    pretty = WKT.replace(",", ",\n    ")
    c = io.PointCloud(xyz, meta={"crs_wkt": pretty})
    back = io.read(io.write(tmp_path / "m.ply", c))
    assert "\n" not in back.meta["crs_wkt"] and back.meta["crs_wkt"].replace(
        " ", ""
    ) == WKT.replace(" ", "")
    # a .prj written by another program is read for files without their own CRS
    (tmp_path / "other.prj").write_text(pretty + "\n")
    io.write(tmp_path / "other.ply", plain)
    assert (
        io.read(tmp_path / "other.ply").meta["crs_wkt"].startswith('PROJCS["RGF93 v1 / Lambert-93"')
    )


# ---------------------------------------------------------------- real CloudCompare

_CC = shutil.which("CloudCompare") or shutil.which("cloudcompare")
_XVFB = shutil.which("xvfb-run")


def cloudcompare_header(ply, tmp_path) -> list[str]:
    """Field names of the ASC file CloudCompare exports from ``ply`` (its header line)."""
    out = tmp_path / "cc_export.asc"
    cmd = [
        _XVFB,
        "-a",
        _CC,
        "-SILENT",
        "-AUTO_SAVE",
        "OFF",
        "-O",
        str(ply),
        "-C_EXPORT_FMT",
        "ASC",
        "-ADD_HEADER",
        "-SAVE_CLOUDS",
        "FILE",
        str(out),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.exists(), (
        f"CloudCompare wrote no ASC (rc {r.returncode}): {r.stdout[-1500:]}{r.stderr[-500:]}"
    )
    first = out.read_text().splitlines()[0]
    assert first.startswith("//"), first
    return first[2:].replace(",", " ").split()


@pytest.mark.skipif(_CC is None or _XVFB is None, reason="CloudCompare / xvfb-run not installed")
def test_cloudcompare_loads_every_field(tmp_path):
    from overseg import colorize

    cloud = _cloud()
    sp = np.arange(len(cloud)) // 7
    cloud.attributes["superpoint_1"] = (sp // 5).astype(np.uint32)
    col = colorize.colorize(cloud, sp, threads=1)
    ply = io.write(tmp_path / "seg.ply", col, sp)
    fields = cloudcompare_header(ply, tmp_path)
    for k in (
        "superpoint",
        "superpoint_1",
        "classification",
        "gps_time",
        "return_number",
        "intensity",
    ):
        assert k in fields, fields
    assert fields[:6] == ["X", "Y", "Z", "R", "G", "B"]
    # with plain names CloudCompare drops the superpoint field (why "both" is the default)
    plain = io.write(tmp_path / "plain.ply", cloud, sp, ply_names="plain")
    assert "superpoint" not in cloudcompare_header(plain, tmp_path)


@pytest.mark.skipif(_CC is None or _XVFB is None, reason="CloudCompare / xvfb-run not installed")
def test_cloudcompare_values(tmp_path):
    """The superpoint values CloudCompare reads are the ones written."""
    cloud = _cloud(200)
    sp = np.arange(len(cloud)) % 13
    ply = io.write(tmp_path / "v.ply", cloud, sp, ply_names="cloudcompare", ascii=True)
    fields = cloudcompare_header(ply, tmp_path)
    rows = np.loadtxt(tmp_path / "cc_export.asc", comments="//")
    got = rows[:, fields.index("superpoint")]
    # CloudCompare may reorder nothing but keeps every point
    assert len(rows) == len(cloud)
    np.testing.assert_array_equal(np.sort(got), np.sort(sp.astype(float)))
