"""Regression tests of issue 23's io defects: exact 64-bit integers, every LAS point format
in LAS and LAZ, huge LAS offsets, corrupt EVLR lengths, exact property names, CSV names with
delimiters, full disks and the pre-flight check of outputs."""

from __future__ import annotations

import struct

import numpy as np
import pytest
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
    with pytest.raises(InputError, match=r"evlr\.las: corrupt or truncated LAS file: extended VLR 1"):
        io.read(path)
    with pytest.raises(InputError, match="extended VLR 1"):
        next(io.iter_chunks(path, 10))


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
