"""Issue 22 item 6: new fields added to a LAZ 1.4 file layer by layer (io.add_fields, and
``overseg segment IN.laz -o OUT.laz``): the same points and fields as the whole-file writer,
the very point-data bytes lazrs writes, every other file kept by the whole-file path."""

from __future__ import annotations

import struct
from pathlib import Path

import laspy
import numpy as np
import pytest
from conftest import guarded, random_las, segment_argv
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import cli, io
from overseg.errors import InputError
from overseg.io import laz_append

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _las(path, pf=6, n=1000, *, seed=0, channels=None, extra=False, evlr=False):
    rng = np.random.default_rng(seed)
    h = laspy.LasHeader(version="1.4", point_format=pf)
    h.scales, h.offsets = [0.01, 0.01, 0.001], [500_000.0, 6_000_000.0, 0.0]
    if extra:
        h.add_extra_dims([laspy.ExtraBytesParams("height", "f4"),
                          laspy.ExtraBytesParams("count3", "3u2")])
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    las.x = 500_000 + rng.uniform(0, 100, n)
    las.y = 6_000_000 + rng.uniform(0, 100, n)
    las.z = rng.uniform(0, 30, n)
    las.intensity = rng.integers(0, 4000, n)
    las.classification = rng.integers(1, 7, n)
    las.return_number = rng.integers(1, 3, n)
    las.number_of_returns = np.maximum(las.return_number, 2)
    las.gps_time = np.sort(rng.uniform(0, 1e5, n))
    if channels is not None:
        las.scanner_channel = channels
    if pf in (7, 8):
        las.red, las.green, las.blue = (rng.integers(0, 65535, n) for _ in range(3))
    if pf == 8:
        las.nir = rng.integers(0, 65535, n)
    if extra:
        las.height = rng.normal(size=n).astype(np.float32)
        las.count3 = rng.integers(0, 9, (n, 3))
    if evlr:
        evlr = laspy.VLR("overseg_test", 7, "an EVLR", b"kept bytes " * 30)
        las.evlrs = laspy.vlrs.vlrlist.VLRList([evlr])
    las.write(str(path))
    return las


def _whole_file(src, dst, fields):
    cloud = io.read(src)
    cloud.attributes.update(fields)
    return io.write(dst, cloud)


def _point_bytes(path):
    b = Path(path).read_bytes()
    return b[struct.unpack_from("<I", b, 96)[0]:]


def _same_as_whole_file(tmp_path, src, fields):
    fast = io.add_fields(src, tmp_path / "fast.laz", fields)
    slow = _whole_file(src, tmp_path / "slow.laz", fields)
    a, b = laspy.read(str(fast)), laspy.read(str(slow))
    assert a.points.array.dtype == b.points.array.dtype
    assert a.points.array.tobytes() == b.points.array.tobytes()
    assert list(a.point_format.dimension_names) == list(b.point_format.dimension_names)
    for k in ("point_count", "scales", "offsets", "mins", "maxs", "number_of_points_by_return"):
        np.testing.assert_array_equal(getattr(a.header, k), getattr(b.header, k), err_msg=k)
    return fast, slow


@pytest.mark.parametrize("pf", [6, 7, 8])
@pytest.mark.parametrize("n", [1, 50_000, 50_001, 120_000])
def test_same_points_and_bytes_as_the_whole_file_writer(tmp_path, pf, n):
    src = tmp_path / "src.laz"
    _las(src, pf, n, extra=(n != 50_000))
    ids = ((np.arange(n) * 7919) % 70_001).astype(np.uint32)
    fields = {"superpoint_0": ids // 9, "superpoint": ids}
    assert laz_append.layered_laz(src) is not None
    fast, slow = _same_as_whole_file(tmp_path, src, fields)
    # lazrs's own compression of the same records, byte for byte (layers and chunk table)
    assert _point_bytes(fast) == _point_bytes(slow)
    back = io.read(fast)
    np.testing.assert_array_equal(back.attributes["superpoint"], ids)
    np.testing.assert_array_equal(back.attributes["superpoint_0"], ids // 9)


def test_extra_bytes_declared_with_their_range(tmp_path):
    src = tmp_path / "src.laz"
    _las(src, 6, 3000, extra=True)
    ids = np.arange(3000, dtype=np.uint32) + 5
    out = io.add_fields(src, tmp_path / "o.laz", {"superpoint": ids,
                                                   "score": np.linspace(-1, 2, 3000)})
    h = laspy.read(str(out)).header
    eb = h.vlrs.get("ExtraBytesVlr")[0]
    names = [s.name.rstrip(b"\0").decode() for s in eb.extra_bytes_structs]
    assert names == ["height", "count3", "superpoint", "score"]
    sp = eb.extra_bytes_structs[2]
    assert sp.data_type == 5 and int(sp.min[0]) == 5 and int(sp.max[0]) == 3004
    assert laspy.read(str(out)).score.dtype == np.float64


def test_evlrs_and_vlrs_survive(tmp_path):
    src = tmp_path / "src.laz"
    _las(src, 7, 60_000, evlr=True)
    out = io.add_fields(src, tmp_path / "o.laz", {"superpoint": np.zeros(60_000, np.uint32)})
    a, s = laspy.read(str(out)), laspy.read(str(src))
    assert [(v.user_id, v.record_id, v.record_data) for v in a.evlrs] == [
        (v.user_id, v.record_id, v.record_data) for v in s.evlrs]
    for k in s.points.array.dtype.names:
        np.testing.assert_array_equal(a.points.array[k], s.points.array[k], err_msg=k)


def test_multi_channel_files_take_the_whole_file_path(tmp_path, monkeypatch):
    src = tmp_path / "src.laz"
    _las(src, 6, 2000, channels=np.arange(2000) % 2)
    called = []
    monkeypatch.setattr(laz_append, "append_fields", lambda *a, **k: called.append(1))
    ids = np.arange(2000, dtype=np.uint32)
    out = io.add_fields(src, tmp_path / "o.laz", {"superpoint": ids})
    assert not called
    np.testing.assert_array_equal(io.read(out).attributes["superpoint"], ids)


@pytest.mark.parametrize("pf,ext", [(3, "laz"), (1, "las"), (6, "las")])
def test_other_files_are_read_and_written_whole(tmp_path, pf, ext):
    src = tmp_path / f"src.{ext}"
    random_las(src, pf, 500)
    assert laz_append.layered_laz(src) is None
    ids = np.arange(500, dtype=np.uint32)
    out = io.add_fields(src, tmp_path / f"o.{ext}", {"superpoint": ids})
    back = io.read(out)
    np.testing.assert_array_equal(back.attributes["superpoint"], ids)
    ref = io.read(src)
    for k, v in ref.attributes.items():
        np.testing.assert_array_equal(back.attributes[k], v, err_msg=k)


def test_bad_calls_are_named(tmp_path):
    src = tmp_path / "src.laz"
    _las(src, 6, 100)
    ok = np.zeros(100, np.uint32)
    with pytest.raises(InputError, match="one value per point"):
        io.add_fields(src, tmp_path / "o.laz", {"superpoint": np.zeros(99, np.uint32)})
    with pytest.raises(InputError, match="already in"):
        io.add_fields(src, tmp_path / "o.laz", {"Intensity": ok})
    with pytest.raises(InputError, match="like its source"):
        io.add_fields(src, tmp_path / "o.las", {"superpoint": ok})
    with pytest.raises(InputError, match="does not exist"):
        io.add_fields(src, tmp_path / "no" / "o.laz", {"superpoint": ok})
    with pytest.raises(InputError, match="extra dimension"):
        io.add_fields(src, tmp_path / "o.laz", {"superpoint": np.zeros(100, "U2")})
    with pytest.raises(InputError):
        io.add_fields(src, tmp_path / "o.laz", {"bad name!": ok})
    (tmp_path / "junk.laz").write_bytes(b"LASF" + b"\0" * 100)
    with pytest.raises(InputError, match="junk.laz"):
        io.add_fields(tmp_path / "junk.laz", tmp_path / "o.laz", {"superpoint": ok})
    assert not (tmp_path / "o.laz").exists()


def test_corrupt_chunk_is_refused_and_leaves_no_file(tmp_path):
    src = tmp_path / "src.laz"
    _las(src, 6, 3000)
    layered = laz_append.layered_laz(src)
    raw = bytearray(src.read_bytes())
    at = layered.points_start + layered.record_length + 4  # the first layer length
    struct.pack_into("<I", raw, at, struct.unpack_from("<I", raw, at)[0] + 1)
    src.write_bytes(bytes(raw))
    with pytest.raises(InputError, match="corrupt LAZ chunk 0"):
        laz_append.write_appended(laz_append.layered_laz(src), tmp_path / "o.laz",
                                  {"superpoint": np.zeros(3000, np.uint32)})
    assert not list(tmp_path.glob("*o.laz*"))


# ------------------------------------------------------------------ the CLI file job
def _segment(tmp_path, src, *extra):
    out = tmp_path / "out.laz"
    rc = cli.main([*segment_argv(src, out, n_superpoints=40, overwrite=True), *extra])
    assert rc == 0
    return out


@pytest.mark.parametrize("extra", [(), ("--n-superpoints", "60,15"), ("--picture", "P"),
                                   ("--features", "auto")])
def test_cli_appends_the_layers(tmp_path, monkeypatch, extra):
    src = tmp_path / "src.laz"
    _las(src, 7, 30_000, extra=True)
    extra = tuple(str(tmp_path / "p.png") if e == "P" else e for e in extra)
    calls = []
    real = laz_append.write_appended
    monkeypatch.setattr(laz_append, "write_appended",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    out = _segment(tmp_path, src, *extra)
    assert calls == [1]
    back = io.read(out)
    fields = {k: v for k, v in back.attributes.items() if k.startswith("superpoint")}
    assert "superpoint" in fields
    _same_as_whole_file(tmp_path, src, fields)
    # the same ids as the whole-file path of the same run (colours force it: drop them)
    monkeypatch.setattr(laz_append, "layered_laz", lambda p: None)
    again = io.read(_segment(tmp_path, src, *extra))
    for k, v in fields.items():
        np.testing.assert_array_equal(again.attributes[k], v, err_msg=k)


def test_cli_rerun_on_its_output_takes_the_whole_file_path(tmp_path, monkeypatch):
    src = tmp_path / "src.laz"
    _las(src, 6, 20_000)
    first = _segment(tmp_path, src)
    second_in = tmp_path / "again.laz"
    first.rename(second_in)
    calls = []
    monkeypatch.setattr(laz_append, "write_appended", lambda *a, **k: calls.append(1))
    out = _segment(tmp_path, second_in)
    assert not calls
    assert list(io.read(out).attributes).count("superpoint") == 1


@pytest.mark.parametrize("name", [
    "formats/extra_bytes.laz", "more/lidarprod_870000_6618000.laz",
    "ign_lidarhd/pdaltools__test_data_77050_627755_LA93_IGN69.laz", "formats/lone-star.copc.laz",
])
def test_shared_scans(tmp_path, name):
    src = SHARED / name
    if not src.exists():
        pytest.skip("../shared/data is absent")
    n = int(laspy.open(str(src)).header.point_count)
    ids = (np.arange(n) % 977).astype(np.uint32)
    if "copc" in name or "extra_bytes" in name:
        # its octree records / an undocumented extra byte: the whole-file path
        assert laz_append.layered_laz(src) is None
        return
    assert laz_append.layered_laz(src) is not None
    fast, slow = _same_as_whole_file(tmp_path, src, {"superpoint": ids})
    assert _point_bytes(fast) == _point_bytes(slow)


def test_undescribed_extra_bytes_take_the_whole_file_path(tmp_path):
    src = tmp_path / "src.laz"
    _las(src, 6, 500, extra=True)
    raw = bytearray(src.read_bytes())
    at = raw.index(b"count3") - 4  # the second descriptor: its type and options bytes
    raw[at + 2], raw[at + 3] = 0, 0  # "undocumented", 0 bytes: 6 bytes left undescribed
    src.write_bytes(bytes(raw))
    assert laz_append.layered_laz(src) is None


@pytest.mark.parametrize("batch", [1, 60_000, 1 << 20])
def test_coordinates_only_read_equals_the_whole_read(tmp_path, batch):
    src = tmp_path / "src.laz"
    _las(src, 8, 130_000, channels=np.repeat([0, 1, 0], [50_000, 40_000, 40_000]))
    layered = laz_append.layered_laz(src)
    cloud, channels = laz_append.read_layered_xyz(layered, batch=batch)
    whole = io.read(src)
    assert cloud.xyz.dtype == np.float64 and cloud.attributes == {}
    np.testing.assert_array_equal(cloud.xyz, whole.xyz)
    np.testing.assert_array_equal(channels, whole.attributes["scanner_channel"])
    assert cloud.meta["point_format"] == 8 and "las_header" in cloud.meta
    assert not laz_append.single_channel(channels)


def test_coordinates_only_read_keeps_the_integers_of_huge_offsets(tmp_path):
    src = tmp_path / "src.laz"
    h = laspy.LasHeader(version="1.4", point_format=6)
    h.scales, h.offsets = [1e-9, 1e-9, 1e-9], [4e9, 4e9, 0.0]  # float64 cannot hold X*s+o
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(1000, header=h)
    las.X = np.arange(1000) * 1000
    las.write(str(src))
    cloud, _ = laz_append.read_layered_xyz(laz_append.layered_laz(src))
    whole = io.read(src)
    np.testing.assert_array_equal(cloud.las_xyz, whole.las_xyz)
    np.testing.assert_array_equal(cloud.xyz, whole.xyz)


# ------------------------------------------------------------------ corrupt sources
def _layered_job(path: Path):
    """The layered job on ``path``: None (the whole-file path takes it), an InputError or
    the output cloud; any other exception, a hang or a large allocation fails the test."""

    def job():
        src = laz_append.layered_laz(path)
        if src is None:
            return None
        laz_append.read_layered_xyz(src)
        out = laz_append.write_appended(src, path.with_name("out.laz"),
                                        {"superpoint": np.zeros(src.n_points, np.uint32)})
        return io.read(out)

    return guarded(job, f"the layered job on {path.stat().st_size} bytes", peak_limit=64 << 20)


@pytest.fixture(scope="module")
def small_laz(tmp_path_factory):
    p = tmp_path_factory.mktemp("fuzz") / "src.laz"
    _las(p, 7, 60_000, extra=True)  # laspy's chunks of 50 000 points: two chunks
    return p.read_bytes()


def _chunk_cuts(data: bytes) -> list[int]:
    offset = struct.unpack_from("<I", data, 96)[0]
    rec = struct.unpack_from("<H", data, 105)[0]
    first = offset + 8
    return [offset, offset + 4, offset + 8, first + rec, first + rec + 4, first + rec + 40,
            first + rec + 80, len(data) // 2, len(data) - 430, len(data) - 8, len(data) - 1]


def test_corrupt_sources_truncated(small_laz, tmp_path):
    for cut in sorted(set(_chunk_cuts(small_laz))):
        p = tmp_path / "cut.laz"
        p.write_bytes(small_laz[:cut])
        got = _layered_job(p)
        assert not isinstance(got, io.PointCloud) or len(got) == 60_000, cut


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_corrupt_sources_flipped(small_laz, tmp_path_factory, data):
    raw = bytearray(small_laz)
    offset = struct.unpack_from("<I", raw, 96)[0]
    rec = struct.unpack_from("<H", raw, 105)[0]
    span = offset + 8 + rec + 4 + 4 * 20  # header, VLRs, table offset, first point, lengths
    for _ in range(data.draw(st.integers(1, 4))):
        where = data.draw(st.one_of(st.integers(0, span - 1),
                                    st.integers(len(raw) - 430, len(raw) - 1)))
        raw[where] = data.draw(st.integers(0, 255))
    p = tmp_path_factory.mktemp("flip") / "f.laz"
    p.write_bytes(bytes(raw))
    _layered_job(p)


@pytest.mark.parametrize("batch", [1, 50_000, 75_000])
def test_batches_of_chunks_write_the_same_file(tmp_path, batch):
    src = tmp_path / "src.laz"
    _las(src, 6, 170_000)
    layered = laz_append.layered_laz(src)
    ids = ((np.arange(170_000) * 7919) % 300_007).astype(np.uint32)
    mm = np.lib.format.open_memmap(tmp_path / "ids.npy", "w+", np.uint32, (170_000,))
    mm[:] = ids
    laz_append.append_fields(layered, tmp_path / "one.laz", {"superpoint": ids}, batch=1 << 30)
    laz_append.append_fields(layered, tmp_path / "b.laz", {"superpoint": mm}, batch=batch)
    assert (tmp_path / "one.laz").read_bytes() == (tmp_path / "b.laz").read_bytes()
    np.testing.assert_array_equal(io.read(tmp_path / "b.laz").attributes["superpoint"], ids)
