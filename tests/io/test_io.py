"""Tests of overseg.io: round trips in every format, real scans, corrupt files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from overseg import io, synthetic
from overseg.errors import InputError

laspy = pytest.importorskip("laspy")
plyfile = pytest.importorskip("plyfile")

FORMATS = ["las", "laz", "ply", "npy", "npz", "csv", "xyz", "txt"]


@pytest.fixture(scope="module")
def cloud():
    return synthetic.generate_scene("urban", 20_000, seed=4, rgb=True, utm_offset=True)


@pytest.fixture(scope="module")
def superpoints(cloud):
    return (np.arange(len(cloud)) * 7919) % 1234


def _same_attrs(a, b, exact_dtype=True):
    for k, v in a.attributes.items():
        w = b.attributes[k]
        if exact_dtype:
            assert w.dtype == v.dtype, k
        np.testing.assert_array_equal(
            np.asarray(w).astype(np.float64), np.asarray(v).astype(np.float64), err_msg=k
        )


@pytest.mark.parametrize("ext", FORMATS)
def test_round_trip_generated(tmp_path, cloud, superpoints, ext):
    path = tmp_path / f"scene.{ext}"
    assert io.write(path, cloud, superpoints) == path
    back = io.read(path, labels=None if ext == "npy" else "label")
    assert len(back) == len(cloud)
    if ext in ("las", "laz"):
        # LAS stores integers: quantised to the scale (1 mm) chosen for a new file
        assert np.abs(back.xyz - cloud.xyz).max() <= 0.0005 + 1e-9
    else:
        np.testing.assert_array_equal(back.xyz, cloud.xyz)
    if ext == "npy":  # plain (N, C) array: x, y, z, then the attributes in order, then the ids
        cols = list(cloud.attributes) + ["label", "superpoint"]
        np.testing.assert_array_equal(
            back.attributes[f"col{3 + cols.index('superpoint')}"], superpoints
        )
        np.testing.assert_array_equal(
            back.attributes[f"col{3 + cols.index('intensity')}"], cloud.attributes["intensity"]
        )
        return
    np.testing.assert_array_equal(back.attributes["superpoint"], superpoints)
    np.testing.assert_array_equal(back.labels, cloud.labels)
    _same_attrs(cloud, back, exact_dtype=ext in ("las", "laz", "ply", "npz"))
    if ext in ("las", "laz", "ply", "npz"):
        assert back.attributes["superpoint"].dtype == np.uint32


def test_superpoint_field_readable_by_backends(tmp_path, cloud, superpoints):
    io.write(tmp_path / "a.laz", cloud, superpoints)
    las = laspy.read(tmp_path / "a.laz")
    assert str(las.header.version) == "1.4"
    assert "superpoint" in list(las.point_format.extra_dimension_names)
    np.testing.assert_array_equal(np.asarray(las["superpoint"]), superpoints)
    assert np.asarray(las["superpoint"]).dtype == np.uint32
    small = cloud.subset(slice(0, 1500))
    io.write(tmp_path / "a.ply", small, superpoints[:1500], ascii=True)
    ply = plyfile.PlyData.read(str(tmp_path / "a.ply"))
    assert ply.text
    np.testing.assert_array_equal(ply["vertex"]["superpoint"], superpoints[:1500])
    assert ply["vertex"]["superpoint"].dtype.kind == "u"
    z = np.load(tmp_path / "x.npz") if (io.write(tmp_path / "x.npz", cloud, superpoints)) else None
    np.testing.assert_array_equal(z["superpoint"], superpoints)
    text = tmp_path / "b.csv"
    io.write(text, cloud, superpoints)
    header = text.read_text().split("\n", 1)[0].split(",")
    assert header[:3] == ["x", "y", "z"] and header[-1] == "superpoint"


def test_las_to_las_identical_integers(tmp_path, cloud, superpoints):
    io.write(tmp_path / "a.las", cloud)
    a = io.read(tmp_path / "a.las")
    io.write(tmp_path / "b.laz", a, superpoints, field="sp")
    b = io.read(tmp_path / "b.laz")
    la, lb = laspy.read(tmp_path / "a.las"), laspy.read(tmp_path / "b.laz")
    for c in "XYZ":
        np.testing.assert_array_equal(la[c], lb[c])
    np.testing.assert_array_equal(a.xyz, b.xyz)
    _same_attrs(a, b)
    np.testing.assert_array_equal(b.attributes["sp"], superpoints)
    assert b.meta["scale"] == a.meta["scale"] and b.meta["offset"] == a.meta["offset"]


def test_ply_keeps_other_elements_and_types(tmp_path):
    verts = np.array(
        [(0.5, 1.5, 2.5, 7, 0.25), (1.0, 2.0, 3.0, 8, 0.5), (2.0, 0.0, 1.0, 9, 0.75)],
        dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("flag", "u1"), ("q", "f8")],
    )
    faces = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "O")])
    el_v = plyfile.PlyElement.describe(verts, "vertex")
    el_f = plyfile.PlyElement.describe(faces, "face", val_types={"vertex_indices": "i4"})
    src = tmp_path / "m.ply"
    plyfile.PlyData([el_v, el_f], text=False, comments=["made by a test"]).write(str(src))
    c = io.read(src)
    assert c.attributes["flag"].dtype == np.uint8 and c.attributes["q"].dtype == np.float64
    io.write(tmp_path / "n.ply", c, [0, 0, 1])
    ply = plyfile.PlyData.read(str(tmp_path / "n.ply"))
    assert ply["vertex"]["x"].dtype == np.float32  # coordinate type kept
    np.testing.assert_array_equal(ply["vertex"]["flag"], [7, 8, 9])
    assert list(ply["face"]["vertex_indices"][0]) == [0, 1, 2]
    assert "made by a test" in ply.comments


def test_text_header_delimiters_and_comments(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text(
        "// exported\nX;Y;Z;Intensity;Class\n1.5;2.25;3;10;2\n4;5;6.125;20;6\n\n7;8;9;30;2\n"
    )
    c = io.read(p, labels="class")
    np.testing.assert_array_equal(c.xyz, [[1.5, 2.25, 3], [4, 5, 6.125], [7, 8, 9]])
    np.testing.assert_array_equal(c.attributes["Intensity"], [10, 20, 30])
    np.testing.assert_array_equal(c.labels, [2, 6, 2])
    q = tmp_path / "b.xyz"
    q.write_text("# no header here\n1 2 3\r\n4\t5 6\r\n")
    np.testing.assert_array_equal(io.read(q).xyz, [[1, 2, 3], [4, 5, 6]])
    r = tmp_path / "c.pts"
    r.write_text("2\n1 2 3 4\n5 6 7 8\n")
    c = io.read(r)
    np.testing.assert_array_equal(c.xyz, [[1, 2, 3], [5, 6, 7]])
    np.testing.assert_array_equal(c.attributes["col3"], [4, 8])
    # columns found by name, not position
    s = tmp_path / "d.txt"
    s.write_text("i z y x\n9 3 2 1\n")
    np.testing.assert_array_equal(io.read(s).xyz, [[1, 2, 3]])


def test_text_round_trip_keeps_delimiter_and_values(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("x\ty\tz\tv\n770000.12\t6277000.5\t35.25\t1\n770001.99\t6277001.01\t36\t2\n")
    c = io.read(p)
    io.write(tmp_path / "b.txt", c, [3, 4])
    lines = (tmp_path / "b.txt").read_text().splitlines()
    assert lines[0] == "x\ty\tz\tv\tsuperpoint"
    assert lines[1] == "770000.12\t6277000.50\t35.25\t1\t3"
    d = io.read(tmp_path / "b.txt")
    np.testing.assert_array_equal(d.xyz, c.xyz)


def test_kitti_bin(tmp_path):
    a = np.array([[1, 2, 3, 0.5], [4, 5, 6, 0.25]], np.float32)
    a.tofile(tmp_path / "f.bin")
    c = io.read(tmp_path / "f.bin")
    np.testing.assert_array_equal(c.xyz, a[:, :3])
    assert c.attributes["intensity"].dtype == np.float32
    io.write(tmp_path / "f.laz", c, [0, 1])  # float intensity kept as an extra dimension
    d = io.read(tmp_path / "f.laz")
    np.testing.assert_array_equal(d.attributes["intensity_value"], [0.5, 0.25])
    with pytest.raises(InputError, match="superpoint"):
        io.write(tmp_path / "g.bin", c, [0, 1])


def test_iter_chunks(tmp_path, cloud):
    io.write(tmp_path / "a.laz", cloud)
    full = io.read(tmp_path / "a.laz")
    parts = list(io.iter_chunks(tmp_path / "a.laz", 6000))
    assert [len(p) for p in parts] == [6000, 6000, 6000, 2000]
    np.testing.assert_array_equal(np.concatenate([p.xyz for p in parts]), full.xyz)
    np.testing.assert_array_equal(
        np.concatenate([p.attributes["intensity"] for p in parts]), full.attributes["intensity"]
    )
    io.write(tmp_path / "a.npz", cloud)
    assert sum(len(p) for p in io.iter_chunks(tmp_path / "a.npz", 7000)) == len(cloud)


# ----------------------------------------------------------------- errors


def test_errors_name_the_file(tmp_path, cloud):
    garbage = tmp_path / "garbage.laz"
    garbage.write_bytes(b"LASF" + bytes(range(256)) * 4)
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    unknown = tmp_path / "thing.dat"
    unknown.write_bytes(bytes(range(256)))
    notply = tmp_path / "bad.ply"
    notply.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\n"
        b"end_header\n\x00"
    )
    badnpy = tmp_path / "bad.npy"
    badnpy.write_bytes(b"\x93NUMPY garbage")
    badcsv = tmp_path / "bad.csv"
    badcsv.write_text("x,y,z\n1,2,3\n4,5\n")
    badtok = tmp_path / "tok.xyz"
    badtok.write_text("1 2 3\n4 5 abc\n")
    for p in (garbage, empty, unknown, notply, badnpy, badcsv, badtok, tmp_path / "missing.las"):
        with pytest.raises(InputError) as err:
            io.read(p)
        assert p.name in str(err.value)
    with pytest.raises(InputError, match="line 3"):
        io.read(badcsv)
    with pytest.raises(InputError, match="abc"):
        io.read(badtok)


def test_truncated_files(tmp_path, cloud):
    io.write(tmp_path / "a.laz", cloud)
    io.write(tmp_path / "a.las", cloud)
    for name in ("a.laz", "a.las"):
        data = (tmp_path / name).read_bytes()
        for cut in (100, 400, len(data) // 2, len(data) - 10):
            t = tmp_path / f"t_{cut}_{name}"
            t.write_bytes(data[:cut])
            with pytest.raises(InputError) as err:
                io.read(t)
            assert t.name in str(err.value)
    ply = tmp_path / "a.ply"
    io.write(ply, cloud)
    data = ply.read_bytes()
    (tmp_path / "t.ply").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="t.ply"):
        io.read(tmp_path / "t.ply")


def test_bad_write_arguments(tmp_path, cloud):
    with pytest.raises(InputError, match="superpoints"):
        io.write(tmp_path / "a.laz", cloud, np.arange(len(cloud) - 1))
    with pytest.raises(InputError, match="superpoints"):
        io.write(tmp_path / "a.laz", cloud, -np.ones(len(cloud), int))
    with pytest.raises(InputError, match="superpoints"):
        io.write(tmp_path / "a.laz", cloud, np.full(len(cloud), 0.5))
    with pytest.raises(InputError, match="field"):
        io.write(tmp_path / "a.laz", cloud, np.zeros(len(cloud), int), field="not a name")
    with pytest.raises(InputError, match="unknown"):
        io.write(tmp_path / "a.weird", cloud)
    with pytest.raises(InputError, match="cloud"):
        io.write(tmp_path / "a.laz", cloud.xyz)
    with pytest.raises(InputError, match="does not exist"):
        io.write(tmp_path / "nodir" / "a.laz", cloud)
    with pytest.raises(InputError, match="labels"):
        io.read(io.write(tmp_path / "b.npz", cloud), labels="nope")
    assert not list(tmp_path.glob(".*partial"))


def test_point_cloud_validation():
    with pytest.raises(InputError, match="xyz"):
        io.PointCloud(np.zeros((3, 2)))
    with pytest.raises(InputError, match="attributes"):
        io.PointCloud(np.zeros((3, 3)), {"a": np.zeros(2)})
    with pytest.raises(InputError, match="labels"):
        io.PointCloud(np.zeros((3, 3)), labels=np.zeros(4, int))
    c = io.PointCloud(np.arange(9.0).reshape(3, 3), {"a": np.arange(3)}, labels=[0, 1, -1])
    s = c.subset(np.array([True, False, True]))
    assert len(s) == 2 and list(s.labels) == [0, -1] and list(s.attributes["a"]) == [0, 2]


# ----------------------------------------------------------------- real scans


def _shared_files(root: Path):
    return sorted(
        p for p in root.rglob("*") if p.suffix.lower() in (".las", ".laz", ".ply", ".bin")
    )


SUBSET = 30_000  # points per real file in the default run (full files with -m slow)


def _real_round_trip(src: Path, tmp_path: Path, limit):
    if limit is None:
        c = io.read(src)
    else:  # the first chunk only: fast, and exercises the streaming reader
        c = next(io.iter_chunks(src, limit))
    n = len(c)
    assert n > 0
    sp = (np.arange(n) // 97).astype(np.int64)
    if src.suffix.lower() == ".bin":
        out = tmp_path / (src.stem + ".laz")
        io.write(out, c, sp)
        back = io.read(out)
        assert len(back) == n
        assert np.abs(back.xyz - c.xyz).max() <= 0.0005 + 1e-9
        np.testing.assert_array_equal(back.attributes["superpoint"], sp)
        return
    out = tmp_path / ("rt_" + src.name)
    io.write(out, c, sp)
    back = io.read(out)
    assert len(back) == n, src.name
    with laspy.open(src) as r:
        a = r.read_points(n) if limit is not None else r.read().points
        a_header = r.header
    b = laspy.read(out)
    for dim in "XYZ":
        np.testing.assert_array_equal(np.asarray(a[dim]), b[dim], err_msg=f"{src.name} {dim}")
    for dim in a_header.point_format.dimension_names:
        np.testing.assert_array_equal(
            np.asarray(a[dim]), np.asarray(b[dim]), err_msg=f"{src.name} {dim}"
        )
    np.testing.assert_array_equal(back.xyz, c.xyz)
    _same_attrs(c, back)
    np.testing.assert_array_equal(np.asarray(b["superpoint"]), sp)
    assert np.asarray(b["superpoint"]).dtype == np.uint32
    assert str(b.header.version) == "1.4"
    assert b.point_format.id == a_header.point_format.id
    assert np.allclose(b.header.scales, a_header.scales) and np.allclose(
        b.header.offsets, a_header.offsets
    )
    # CRS and other VLRs survive (laspy regenerates the extra-bytes and LASzip VLRs)
    skip = {("LASF_Spec", 4), ("laszip encoded", 22204)}
    # a COPC source is written as plain LAZ: its octree records describe a layout the output
    # does not have (and laspy cannot write them)
    va = {(v.user_id, v.record_id) for v in a_header.vlrs if v.user_id != "copc"} - skip
    vb = {(v.user_id, v.record_id) for v in b.header.vlrs}
    assert va <= vb, (src.name, va - vb)
    for v in a_header.vlrs:
        if type(v).__name__ in ("WktCoordinateSystemVlr", "GeoKeyDirectoryVlr"):
            same = [w for w in b.header.vlrs if type(w).__name__ == type(v).__name__]
            assert same and bytes(same[0].record_data_bytes()) == bytes(v.record_data_bytes()), (
                src.name
            )


def test_real_scans_round_trip(shared_data, tmp_path):
    files = _shared_files(shared_data)
    assert files, "no scans found in the shared data folder"
    for src in files:
        _real_round_trip(src, tmp_path, SUBSET)


@pytest.mark.slow
def test_real_scans_round_trip_full(shared_data, tmp_path):
    for src in _shared_files(shared_data):
        _real_round_trip(src, tmp_path, None)


def test_real_extra_bytes_and_colour(shared_data, tmp_path):
    src = shared_data / "formats" / "extra_bytes.laz"
    if not src.exists():
        pytest.skip("extra_bytes.laz absent")
    c = next(io.iter_chunks(src, 20_000))
    for k in ("red", "green", "blue", "nir", "Deviation", "ExtraBytes", "gps_time"):
        assert k in c.attributes, k
    assert c.attributes["Deviation"].dtype == np.uint16
    assert c.meta["crs_wkt"] and c.meta["point_format"] == 8
    sub = c.subset(slice(0, 20_000))
    io.write(tmp_path / "s.ply", sub, np.zeros(len(sub), int))
    back = io.read(tmp_path / "s.ply")
    _same_attrs(sub, back)
    np.testing.assert_array_equal(back.xyz, sub.xyz)


def test_real_truncated_laz(shared_data, tmp_path):
    src = (
        next(iter(sorted((shared_data / "ahn").glob("*.laz"))), None)
        if (shared_data / "ahn").exists()
        else None
    )
    if src is None:
        pytest.skip("no AHN tile")
    data = src.read_bytes()
    for frac in (0.1, 0.5, 0.95):
        t = tmp_path / f"cut_{frac}.laz"
        t.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(InputError) as err:
            io.read(t)
        assert t.name in str(err.value)


def test_real_labels_classification(shared_data):
    files = (
        sorted((shared_data / "lastools").glob("*.laz"))
        if (shared_data / "lastools").exists()
        else []
    )
    if not files:
        pytest.skip("no LAStools samples")
    c = io.read(files[0], labels="classification")
    assert c.labels.dtype == np.int64
    np.testing.assert_array_equal(c.labels, c.attributes["classification"])


def test_text_without_header_stays_without_header(tmp_path):
    p = tmp_path / "a.xyz"
    p.write_text("1.5 2 3\n4 5 6.25\n")
    io.write(tmp_path / "b.xyz", io.read(p), [0, 1])
    # no header line added; each column with the fewest decimals that keep it exact
    assert (tmp_path / "b.xyz").read_text() == "1.5 2 3.00 0\n4.0 5 6.25 1\n"
    np.testing.assert_array_equal(io.read(tmp_path / "b.xyz").attributes["col3"], [0, 1])


def test_text_exact_for_las_derived_values(shared_data, tmp_path):
    src = shared_data / "lastools" / "house.laz"
    if not src.exists():
        pytest.skip("house.laz absent")
    c = next(io.iter_chunks(src, 5000))
    io.write(tmp_path / "h.csv", c)
    back = io.read(tmp_path / "h.csv")
    np.testing.assert_array_equal(back.xyz, c.xyz)  # bit-identical floats through text
    _same_attrs(c, back, exact_dtype=False)


def test_las_writer_streams_chunks(tmp_path, cloud):
    io.write(tmp_path / "src.laz", cloud)
    sp_all = np.arange(len(cloud)) // 10
    chunks = list(io.iter_chunks(tmp_path / "src.laz", 7000))
    with io.LasWriter(tmp_path / "out.laz", chunks[0]) as w:
        s = 0
        for ch in chunks:
            w.write(ch, sp_all[s : s + len(ch)])
            s += len(ch)
    assert w.count == len(cloud)
    whole = io.read(tmp_path / "src.laz")
    back = io.read(tmp_path / "out.laz")
    np.testing.assert_array_equal(back.xyz, whole.xyz)
    _same_attrs(whole, back)
    np.testing.assert_array_equal(back.attributes["superpoint"], sp_all)
    # a failing writer leaves no file behind
    with pytest.raises(InputError, match="superpoints"):
        with io.LasWriter(tmp_path / "bad.laz", chunks[0]) as w:
            w.write(chunks[0], np.zeros(3, int))
    assert not (tmp_path / "bad.laz").exists()
    assert not list(tmp_path.glob(".*partial"))
    with pytest.raises(InputError, match="las"):
        io.LasWriter(tmp_path / "x.ply", chunks[0])


def test_text_misaligned_rows_detected(tmp_path):
    p = tmp_path / "m.xyz"
    p.write_text("1 2 3\n4 5 6 7\n8 9\n")  # 9 values = 3 rows x 3, but misaligned
    with pytest.raises(InputError, match="line 2: expected 3 values, got 4"):
        io.read(p)
    q = tmp_path / "e.csv"
    q.write_text("x,y,z\n1,,3\n")
    with pytest.raises(InputError, match="line 2"):
        io.read(q)


@pytest.mark.parametrize("ext", FORMATS)
def test_empty_cloud_round_trip(tmp_path, ext):
    c = synthetic.generate_scene("urban", 0)
    io.write(tmp_path / f"e.{ext}", c, np.zeros(0, int))
    d = io.read(tmp_path / f"e.{ext}")
    assert len(d) == 0
    if ext != "npy":
        assert "superpoint" in d.attributes and "intensity" in d.attributes


def test_text_columns_named_like_las_bit_fields_round_trip_to_las(tmp_path):
    # every column of a CSV reads back as float64; whole values that fit a sub-byte LAS field
    # go into it, others are kept as a float extra dimension (no value is lost or wrapped)
    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 10, (200, 3))
    attrs = {
        "return_number": np.ones(200),
        "classification": np.full(200, 2.0),
        "number_of_returns": np.full(200, 40.0),
        "intensity": np.arange(200.0),
    }
    io.write(tmp_path / "a.csv", io.PointCloud(xyz, attributes=attrs))
    txt = io.read(tmp_path / "a.csv")
    io.write(tmp_path / "a.las", txt)
    back = io.read(tmp_path / "a.las")
    np.testing.assert_array_equal(back.attributes["return_number"], 1)
    np.testing.assert_array_equal(back.attributes["classification"], 2)
    np.testing.assert_array_equal(back.attributes["intensity"], np.arange(200))
    np.testing.assert_array_equal(back.attributes["number_of_returns_value"], 40.0)
