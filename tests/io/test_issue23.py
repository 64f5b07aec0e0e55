"""Regression tests of issue 23's io defects: exact 64-bit integers, every LAS point format
in LAS and LAZ, huge LAS offsets, corrupt EVLR lengths, exact property names, CSV names with
delimiters, full disks and the pre-flight check of outputs."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from conftest import LAS_WAVEFORM_FIELDS, random_las
from overseg import io
from overseg.errors import InputError

laspy = pytest.importorskip("laspy")
plyfile = pytest.importorskip("plyfile")


def _las14_with_evlr(path, n=50):
    h = laspy.LasHeader(version="1.4", point_format=6)
    h.scales = [0.01] * 3
    h.offsets = [0, 0, 0]
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    las.X = np.arange(n)
    from laspy.vlrs.vlrlist import VLRList

    vlr = laspy.VLR(user_id="overseg_test", record_id=7, record_data=b"payload" * 4)
    las.evlrs = VLRList([vlr])
    las.write(str(path))
    return path


# ------------------------------------------------------------------ 7: EVLR length beyond the file


@pytest.mark.parametrize("length", [2**62, 2**64 - 1, 10**6])
def test_evlr_length_beyond_the_file_is_an_input_error(tmp_path, length):
    path = _las14_with_evlr(tmp_path / "evlr.las")
    assert len(io.read(path)) == 50
    data = bytearray(path.read_bytes())
    (start,) = struct.unpack_from("<Q", data, 235)
    struct.pack_into("<Q", data, start + 20, length)
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"evlr\.las: corrupt or truncated LAS file: extended VLR"):
        io.read(path)
    with pytest.raises(InputError, match="extended VLR 1"):
        next(io.iter_chunks(path, 10))


def test_cli_reports_a_corrupt_evlr_as_bad_input(tmp_path):
    import subprocess
    import sys

    from conftest import subprocess_env

    path = _las14_with_evlr(tmp_path / "evlr.las")
    data = bytearray(path.read_bytes())
    (start,) = struct.unpack_from("<Q", data, 235)
    struct.pack_into("<Q", data, start + 20, 2**62)
    path.write_bytes(bytes(data))
    r = subprocess.run([sys.executable, "-m", "overseg", "segment", str(path), "-o",
                        str(tmp_path / "out.laz")], capture_output=True, text=True,
                       env=subprocess_env(), timeout=300)
    assert r.returncode == 2, r.stderr
    assert "extended VLR 1 of 1 announces" in r.stderr and "memory" not in r.stderr


# ------------------------------------------------------------------ 11: exact names first


def _ply_with(path, names):
    n = 20
    arr = np.empty(n, dtype=[(nm, "f8") for nm in names])
    for j, nm in enumerate(names):
        arr[nm] = np.arange(n) + 100.0 * j
    plyfile.PlyData([plyfile.PlyElement.describe(arr, "vertex")]).write(str(path))
    return arr


def test_ply_exact_coordinate_names_win_over_other_cases(tmp_path):
    arr = _ply_with(tmp_path / "a.ply", ["x", "y", "z", "X"])
    c = io.read(tmp_path / "a.ply")
    np.testing.assert_array_equal(c.xyz[:, 0], arr["x"])
    np.testing.assert_array_equal(c.attributes["X"], arr["X"])
    io.write(tmp_path / "b.ply", c, ply_names="plain")
    back = plyfile.PlyData.read(str(tmp_path / "b.ply"))["vertex"]
    assert [p.name for p in back.properties] == ["x", "y", "z", "X"]
    np.testing.assert_array_equal(back.data["X"], arr["X"])
    arr = _ply_with(tmp_path / "c.ply", ["X", "Y", "Z"])  # upper case only: still coordinates
    np.testing.assert_array_equal(io.read(tmp_path / "c.ply").xyz[:, 2], arr["Z"])


def test_npz_exact_keys_first_and_ambiguity_refused(tmp_path):
    n = 10
    xyz, other = np.arange(3 * n, dtype=float).reshape(n, 3), -np.ones((n, 3))
    np.savez(tmp_path / "a.npz", xyz=xyz, XYZ=other)
    c = io.read(tmp_path / "a.npz")
    np.testing.assert_array_equal(c.xyz, xyz)
    np.testing.assert_array_equal(c.attributes["XYZ"], other)
    np.savez(tmp_path / "b.npz", XYZ=xyz, Xyz=other)
    with pytest.raises(InputError, match="ambiguous.*'XYZ'.*'Xyz'"):
        io.read(tmp_path / "b.npz")
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "X": other[:, 0]}
    np.savez(tmp_path / "c.npz", **cols)
    c = io.read(tmp_path / "c.npz")
    np.testing.assert_array_equal(c.xyz, xyz)
    np.testing.assert_array_equal(c.attributes["X"], other[:, 0])


def test_text_exact_coordinate_names_first(tmp_path):
    (tmp_path / "a.csv").write_text("X,y,z,x\n1,2,3,4\n5,6,7,8\n")
    c = io.read(tmp_path / "a.csv")
    np.testing.assert_array_equal(c.xyz[:, 0], [4, 8])
    np.testing.assert_array_equal(c.attributes["X"], [1, 5])


def test_labels_field_exact_name_first_and_ambiguity_refused(tmp_path):
    n = 6
    xyz = np.zeros((n, 3))
    np.savez(tmp_path / "a.npz", xyz=xyz, Label=np.full(n, 2), label=np.full(n, 3))
    assert io.read(tmp_path / "a.npz", labels="label").labels.tolist() == [3] * n
    np.savez(tmp_path / "b.npz", xyz=xyz, Label=np.full(n, 2), LABEL=np.full(n, 3))
    with pytest.raises(InputError, match="ambiguous"):
        io.read(tmp_path / "b.npz", labels="label")
    assert io.read(tmp_path / "b.npz", labels="LABEL").labels.tolist() == [3] * n


# ------------------------------------------------------------------ 14: CSV names with delimiters


@pytest.mark.parametrize("ext", ["csv", "xyz"])
@pytest.mark.parametrize("name", ['a,b', 'line\nbreak', 'say "hi"', "two words", "semi;colon"])
def test_text_names_with_delimiters_quotes_or_newlines_round_trip(tmp_path, ext, name):
    n = 5
    cloud = io.PointCloud(np.arange(3 * n, dtype=float).reshape(n, 3),
                          {name: np.arange(n) * 2, "plain": np.arange(n) + 0.5})
    path = io.write(tmp_path / f"a.{ext}", cloud, np.arange(n))
    back = io.read(path)
    assert list(back.attributes) == [name, "plain", "superpoint"]
    np.testing.assert_array_equal(back.attributes[name], cloud.attributes[name])
    np.testing.assert_array_equal(back.attributes["superpoint"], np.arange(n))
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    again = io.read(io.write(tmp_path / f"b.{ext}", back))
    assert list(again.attributes) == list(back.attributes)


# ------------------------------------------------------------------ 1: 64-bit integers


def _stamps(n=2000):
    rng = np.random.default_rng(1)
    t = np.uint64(1_700_000_000) * np.uint64(10**9) + rng.integers(0, 10**9, n).astype(np.uint64)
    return t, -t.astype(np.int64)


def test_npy_keeps_64_bit_integers_exactly(tmp_path):
    t, neg = _stamps()
    cloud = io.PointCloud(np.zeros((len(t), 3)), {"t_ns": t, "neg": neg, "f": np.ones(len(t))})
    back = io.read(io.write(tmp_path / "a.npy", cloud, np.arange(len(t))))
    np.testing.assert_array_equal(back.attributes["t_ns"], t)
    np.testing.assert_array_equal(back.attributes["neg"], neg)
    assert back.attributes["t_ns"].dtype == np.uint64
    np.testing.assert_array_equal(back.attributes["superpoint"], np.arange(len(t)))
    small = io.PointCloud(np.zeros((4, 3)), {"i": np.arange(4, dtype=np.int64)})
    assert np.load(io.write(tmp_path / "b.npy", small)).shape == (4, 4)  # still a plain array


def test_ply_refuses_64_bit_integers_it_cannot_hold_and_names_them(tmp_path):
    t, _ = _stamps()
    cloud = io.PointCloud(np.zeros((len(t), 3)), {"t_ns": t})
    with pytest.raises(InputError, match=r"\['t_ns'\].*cannot be stored exactly in PLY"):
        io.check_writable(tmp_path / "a.ply", cloud)
    with pytest.raises(InputError, match=r"\['t_ns'\].*cannot be stored exactly in PLY"):
        io.write(tmp_path / "a.ply", cloud)
    assert not list(tmp_path.iterdir())
    exact = io.PointCloud(np.zeros((3, 3)), {"big": np.array([2**40, 2**53, -(2**50)], np.int64)})
    back = io.read(io.write(tmp_path / "b.ply", exact))
    np.testing.assert_array_equal(back.attributes["big"], exact.attributes["big"])


def test_text_names_the_64_bit_field_it_refuses(tmp_path):
    cloud = io.PointCloud(np.zeros((2, 3)), {"wavepacket_offset": np.array([1, 2**53 + 1])})
    with pytest.raises(InputError, match=r"\['wavepacket_offset'\]"):
        io.check_writable(tmp_path / "a.csv", cloud)


# ------------------------------------------------------------------ 2: every point format


def _las_of_format(path, pf, n=3000, waveform=True, seed=0):
    random_las(path, pf, n, seed=seed, waveform=waveform)
    return laspy.read(str(path)).points.array.copy()


def _assert_same_points(path, ref, ids):
    back = laspy.read(str(path))
    arr = back.points.array
    for name in ref.dtype.names:
        np.testing.assert_array_equal(arr[name], ref[name], err_msg=f"{path.name}: {name}")
    np.testing.assert_array_equal(np.asarray(back["superpoint"]), ids)


@pytest.mark.parametrize("ext", ["las", "laz"])
@pytest.mark.parametrize("pf", range(11))
def test_every_point_format_round_trips_exactly(tmp_path, pf, ext):
    src = tmp_path / f"src.{ext}"
    ref = _las_of_format(src, pf, waveform=not (ext == "laz" and pf in (9, 10)))
    cloud = io.read(src)
    ids = np.arange(len(cloud)) % 97
    io.check_writable(tmp_path / f"out.{ext}", cloud)
    _assert_same_points(io.write(tmp_path / f"out.{ext}", cloud, ids), ref, ids)
    streamed = tmp_path / f"streamed.{ext}"
    with io.LasWriter(streamed, next(io.iter_chunks(src, 1000))) as w:
        for chunk in io.iter_chunks(src, 1000):
            w.write(chunk, ids[w.count : w.count + len(chunk)])
    _assert_same_points(streamed, ref, ids)


@pytest.mark.parametrize("pf", [9, 10])
def test_laz_waveform_fields_are_refused_before_the_work_and_las_keeps_them(tmp_path, pf):
    src = tmp_path / "src.las"
    ref = _las_of_format(src, pf)
    cloud = io.read(src)
    ids = np.zeros(len(cloud), np.uint32)
    with pytest.raises(InputError, match=f"out.laz: LAZ cannot hold the waveform fields of "
                                         f"point format {pf} exactly.*wavepacket_offset"):
        io.check_writable(tmp_path / "out.laz", cloud)
    with pytest.raises(InputError, match="write a .las file instead"):
        io.write(tmp_path / "out.laz", cloud, ids)
    with pytest.raises(InputError, match="LAZ cannot hold the waveform fields"):
        io.LasWriter(tmp_path / "streamed.laz", cloud)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src.las"]
    _assert_same_points(io.write(tmp_path / "out.las", cloud, ids), ref, ids)
    # a streamed file whose waveforms start after the first chunk: refused at that chunk
    later = cloud.copy()
    for name in LAS_WAVEFORM_FIELDS:
        later.attributes[name][:1000] = 0
    with pytest.raises(InputError, match="LAZ cannot hold"):
        with io.LasWriter(tmp_path / "streamed.laz", later.subset(slice(0, 1000))) as w:
            for s in range(0, len(later), 1000):
                w.write(later.subset(slice(s, s + 1000)), ids[s : s + 1000])
    assert not (tmp_path / "streamed.laz").exists()


# ------------------------------------------------------------------ 3: huge offsets


def _huge_offset_las(path, n=5000):
    h = laspy.LasHeader(version="1.4", point_format=6)
    h.scales = [0.01, 0.01, 0.01]
    h.offsets = [1e16, -1e16, 1e16]
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    rng = np.random.default_rng(3)
    for c in "XYZ":
        las.points.array[c] = rng.integers(-(2**31), 2**31 - 1, n)
    las.write(str(path))
    return laspy.read(str(path)).points.array.copy()


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_huge_offsets_keep_the_stored_integers(tmp_path, ext):
    src = tmp_path / f"src.{ext}"
    ref = _huge_offset_las(src)
    cloud = io.read(src)
    assert cloud.las_xyz is not None
    ids = np.arange(len(cloud)) % 11
    _assert_same_points(io.write(tmp_path / f"out.{ext}", cloud, ids), ref[["X", "Y", "Z"]], ids)
    sub = cloud.subset(np.arange(0, len(cloud), 2))
    back = laspy.read(str(io.write(tmp_path / f"half.{ext}", sub)))
    np.testing.assert_array_equal(back.points.array["X"], ref["X"][::2])
    streamed = tmp_path / f"streamed.{ext}"
    with io.LasWriter(streamed, next(io.iter_chunks(src, 1500))) as w:
        for chunk in io.iter_chunks(src, 1500):
            w.write(chunk, ids[w.count : w.count + len(chunk)])
    _assert_same_points(streamed, ref[["X", "Y", "Z"]], ids)
    moved = cloud.copy()  # coordinates changed after reading: recomputed from xyz
    moved.xyz[:, 2] = 1e16
    back = laspy.read(str(io.write(tmp_path / f"moved.{ext}", moved)))
    np.testing.assert_array_equal(back.points.array["Z"], 0)
    np.testing.assert_array_equal(back.points.array["X"], ref["X"])


def test_ordinary_offsets_keep_no_integer_copy(tmp_path):
    src = tmp_path / "src.las"
    _las_of_format(src, 6)
    assert io.read(src).las_xyz is None
    assert next(io.iter_chunks(src, 100)).las_xyz is None


# ------------------------------------------------------------------ 20: pre-flight check


def test_check_writable_refuses_what_the_writers_would_refuse(tmp_path):
    n = 10
    cloud = io.PointCloud(np.zeros((n, 3)), {"intensity": np.ones(n, np.uint16)})
    assert io.check_writable(tmp_path / "a.laz", cloud) == tmp_path / "a.laz"
    long_name = "a_field_name_of_more_than_32_chars"
    bad = [
        ("a.laz", {long_name: np.ones(n)}, {}, "at most 32 characters"),
        ("a.ply", {"h\u00f6he": np.ones(n)}, {}, "non-ASCII"),
        ("a.ply", {}, {"crs_wkt": 'PROJCS["R\u00e9seau"]'}, r"crs_wkt.*non-ASCII"),
        ("a.ply", {"two words": np.ones(n)}, {}, "no blanks"),
        ("a.bin", {}, {}, "KITTI .bin holds only"),
        ("a.npz", {"xyz": np.ones(n)}, {}, "clashes with the coordinate array name"),
        ("a.xyzw", {}, {}, "unknown point cloud format"),
        ("missing/a.las", {}, {}, "does not exist"),
        ("a.csv", {"s": np.array(["a"] * n)}, {}, "cannot be written as a column"),
    ]
    for name, attrs, meta, message in bad:
        c = io.PointCloud(np.zeros((n, 3)), attrs, meta=meta)
        with pytest.raises(InputError, match=message):
            io.check_writable(tmp_path / name, c)
        with pytest.raises(InputError, match=message):
            io.write(tmp_path / name, c, np.zeros(n, np.uint32))
    with pytest.raises(InputError, match="at most 32 characters"):
        io.check_writable(tmp_path / "a.las", cloud, extra_fields=["superpoint_" + "9" * 30])
    with pytest.raises(InputError, match="clashes"):
        io.check_writable(tmp_path / "a.las", io.PointCloud(np.zeros((n, 3)),
                                                            {"Superpoint": np.ones(n)}))
    io.check_writable(tmp_path / "a.las", io.PointCloud(np.zeros((n, 3)),
                                                        {"Superpoint": np.ones(n)}),
                      superpoints=False)
    assert sorted(tmp_path.iterdir()) == []
    _las_of_format(tmp_path / "src.las", 6)
    far = io.read(tmp_path / "src.las")
    far.xyz[0, 0] += 1e11  # beyond the int32 range of the kept 1 cm scale
    with pytest.raises(InputError, match="span too far"):
        io.check_writable(tmp_path / "a.las", far)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src.las"]
