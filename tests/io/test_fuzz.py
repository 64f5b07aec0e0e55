"""Fuzzing every reader and the `ops` validation layer: corrupted small files (truncated at
every section boundary, flipped header bytes, wrong point counts, huge declared sizes) and
hypothesis-generated arrays must give `InputError` or a valid result, never another
exception, a hang, a crash, or an allocation of the declared size (traced with tracemalloc:
numpy's allocations are traced, so an array allocated from a corrupt count shows up).

The default run keeps hypothesis at a few dozen examples per test; `-m slow` runs the
same properties with thousands.
"""

from __future__ import annotations

import re
import struct
import zipfile
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from conftest import guarded
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from overseg import io, ops, segment, synthetic
from overseg.errors import InputError

N = 120
PEAK_LIMIT = 64 << 20  # bytes a read of a corrupt file of a few kB may allocate
HANG_LIMIT = 30  # seconds before a read counts as hung
# no "explain" phase: on a failure it re-parses the sources for minutes
PHASES = [Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink]
FAST = settings(
    max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), phases=PHASES
)
LONG = settings(
    max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck), phases=PHASES
)


# ------------------------------------------------------------------ the files


def _las(version: str, point_format: int, cloud) -> bytes:
    import laspy

    header = laspy.LasHeader(version=version, point_format=point_format)
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(cloud.xyz.min(0))
    if version == "1.4":
        header.add_extra_dims([laspy.ExtraBytesParams(name="score", type="f4")])
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    las.intensity = cloud.attributes["intensity"]
    if version == "1.4":
        las.score = np.arange(len(cloud), dtype=np.float32)
    buf = BytesIO()
    las.write(buf)
    return buf.getvalue()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("fuzz-src")
    cloud = synthetic.generate_scene("urban", n_points=N, seed=5)
    out = {"a12.las": _las("1.2", 3, cloud), "a14.las": _las("1.4", 6, cloud)}
    for name, kw in [
        ("a.laz", {}),
        ("a.ply", {}),
        ("a_text.ply", {"ascii": True}),
        ("a.csv", {}),
        ("a.txt", {}),
        ("a.npz", {}),
    ]:
        out[name] = io.write(folder / name, cloud, superpoints=np.arange(N) % 7, **kw).read_bytes()
    buf = BytesIO()
    np.save(buf, np.c_[cloud.xyz, cloud.attributes["intensity"]])
    out["a.npy"] = buf.getvalue()
    out["a.bin"] = np.c_[cloud.xyz, cloud.attributes["intensity"]].astype("<f4").tobytes()
    return out


def read_bytes(tmp: Path, name: str, data: bytes):
    """io.read of ``data`` saved as ``name``: a PointCloud or InputError; fails the test on
    any other exception, a hang or a large allocation."""
    p = tmp / name
    p.write_bytes(data)
    return guarded(lambda: io.read(p), f"{name} ({len(data)} bytes)",
                   peak_limit=max(PEAK_LIMIT, 40 * len(data)), hang_limit=HANG_LIMIT)


# ------------------------------------------------------------------ section boundaries


def _las_sections(data: bytes) -> list[int]:
    header_size, offset_points, n_vlrs = struct.unpack_from("<HII", data, 94)
    rec_len = struct.unpack_from("<H", data, 105)[0]
    cuts = [4, 24, 94, 104, 107, 131, 179, 227, 235, 247, header_size]
    pos = header_size
    for _ in range(n_vlrs):
        cuts += [pos, pos + 54]
        pos += 54 + struct.unpack_from("<H", data, pos + 20)[0]
    cuts += [offset_points, offset_points + 8]
    if not (data[104] & 0xC0):
        cuts += [offset_points + k * rec_len for k in (1, 2, N // 2, N - 1)]
    return cuts


def _ply_sections(data: bytes) -> list[int]:
    end = data.index(b"end_header") + len(b"end_header\n")
    cuts = [m.end() for m in re.finditer(rb"\n", data[:end])]
    return cuts + [end + 1, end + 17, (end + len(data)) // 2]


def _npy_sections(data: bytes) -> list[int]:
    header_len = struct.unpack_from("<H", data, 8)[0]
    return [
        6,
        8,
        10,
        10 + header_len // 2,
        10 + header_len,
        10 + header_len + 8,
        10 + header_len + 32,
    ]


def _zip_sections(data: bytes) -> list[int]:
    return [m.start() for m in re.finditer(rb"PK\x03\x04|PK\x01\x02|PK\x05\x06", data)]


def _text_sections(data: bytes) -> list[int]:
    return [m.end() for m in re.finditer(rb"\n", data)][:8] + [data.index(b"\n") // 2]


SECTIONS = {
    ".las": _las_sections,
    ".laz": _las_sections,
    ".ply": _ply_sections,
    ".npy": _npy_sections,
    ".npz": _zip_sections,
    ".csv": _text_sections,
    ".txt": _text_sections,
    ".bin": lambda d: [4, 15, 16, 17, 16 * 3 + 5],
}


@pytest.mark.parametrize(
    "name",
    [
        "a12.las",
        "a14.las",
        "a.laz",
        "a.ply",
        "a_text.ply",
        "a.csv",
        "a.txt",
        "a.npy",
        "a.npz",
        "a.bin",
    ],
)
def test_truncation_at_every_section_boundary(files, tmp_path, name):
    data = files[name]
    cuts = {0, 1, len(data) - 1, len(data) // 2}
    for c in SECTIONS[Path(name).suffix](data):
        cuts |= {c - 1, c, c + 1}
    for cut in sorted(c for c in cuts if 0 <= c < len(data)):
        got = read_bytes(tmp_path, name, data[:cut])
        if isinstance(
            got, io.PointCloud
        ):  # a cut between text rows or KITTI records: a smaller valid file
            assert name in ("a.csv", "a.txt", "a_text.ply") or (
                name == "a.bin" and cut % 16 == 0
            ), (name, cut)
            assert len(got) <= N


# ------------------------------------------------------------------ flipped header bytes


def _header_span(name: str, data: bytes) -> int:
    suffix = Path(name).suffix
    if suffix in (".las", ".laz"):
        return struct.unpack_from("<I", data, 96)[0] + 8  # header, VLRs and the chunk table offset
    if suffix == ".ply":
        return data.index(b"end_header") + 11
    if suffix == ".npy":
        return 10 + struct.unpack_from("<H", data, 8)[0]
    return min(len(data), 256)


FLIPPED = ["a12.las", "a14.las", "a.laz", "a.ply", "a_text.ply", "a.npy", "a.npz", "a.csv", "a.bin"]


def _flip_and_read(files, tmp_path_factory, name, data) -> None:
    raw = bytearray(files[name])
    span = _header_span(name, bytes(raw))
    for _ in range(data.draw(st.integers(1, 4), label="flips")):
        pos = data.draw(st.integers(0, span - 1), label="position")
        raw[pos] = data.draw(st.integers(0, 255), label="byte")
    read_bytes(tmp_path_factory.mktemp("flip"), name, bytes(raw))


@pytest.mark.parametrize("name", FLIPPED)
@FAST
@given(data=st.data())
def test_flipped_header_bytes(files, tmp_path_factory, name, data):
    _flip_and_read(files, tmp_path_factory, name, data)


@pytest.mark.slow
@pytest.mark.parametrize("name", FLIPPED)
@LONG
@given(data=st.data())
def test_flipped_header_bytes_long(files, tmp_path_factory, name, data):
    _flip_and_read(files, tmp_path_factory, name, data)


# ------------------------------------------------------------------ wrong counts, huge sizes


def _set(data: bytes, offset: int, fmt: str, value) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


COUNTS = [0, 1, N - 1, N + 1, 2**31, 2**32 - 1]
HUGE_U64 = [2**40, 2**63 - 1, 2**64 - 1]


@pytest.mark.parametrize("name", ["a12.las", "a14.las", "a.laz"])
def test_las_wrong_point_counts_and_huge_sizes(files, tmp_path, name):
    data = files[name]
    variants = [_set(data, 107, "<I", c) for c in COUNTS]
    if data[25] >= 4:
        variants += [_set(_set(data, 107, "<I", 0), 247, "<Q", c) for c in COUNTS + HUGE_U64]
        variants += [_set(data, 243, "<I", c) for c in (1, 2**32 - 1)]  # EVLR count
        variants += [_set(data, 235, "<Q", c) for c in (0, 10, 2**63)]  # EVLR start
    variants += [_set(data, 105, "<H", c) for c in (0, 1, 65535)]  # record length
    variants += [_set(data, 94, "<H", c) for c in (0, 100, 65535)]  # header size
    variants += [_set(data, 96, "<I", c) for c in (0, 2**32 - 1)]  # point data offset
    variants += [_set(data, 100, "<I", c) for c in (2**16, 2**32 - 1)]  # VLR count
    variants += [_set(data, 131, "<d", v) for v in (0.0, float("nan"), 1e308)]  # x scale
    header_size = struct.unpack_from("<H", data, 94)[0]
    variants += [_set(data, header_size + 20, "<H", c) for c in (0, 65535)]  # first VLR length
    for v in variants:
        got = read_bytes(tmp_path, name, v)
        if isinstance(got, io.PointCloud):
            assert len(got) <= N and np.isfinite(got.xyz).all()


def test_ply_wrong_counts_and_huge_sizes(files, tmp_path):
    for name in ("a.ply", "a_text.ply"):
        data = files[name]
        for count in (0, N - 1, N + 1, 10**9, 10**15, 2**63, -1):
            v = re.sub(rb"element vertex \d+", b"element vertex %d" % count, data)
            got = read_bytes(tmp_path, name, v)
            if isinstance(got, io.PointCloud):
                assert len(got) <= N
        extra = data.replace(
            b"end_header",
            b"element face 1000000000\nproperty list uchar int vertex_indices\nend_header",
        )
        assert isinstance(read_bytes(tmp_path, name, extra), InputError)
        as_list = re.sub(rb"property (\w+) x\n", rb"property list uint \1 x\n", data)
        assert isinstance(read_bytes(tmp_path, name, as_list), InputError)


def _npy_with_shape(data: bytes, shape: str) -> bytes:
    header_len = struct.unpack_from("<H", data, 8)[0]
    header = re.sub(
        rb"'shape': \([^)]*\)", b"'shape': " + shape.encode(), data[10 : 10 + header_len]
    )
    header = header.rstrip(b"\n ").ljust(header_len - 1)[: header_len - 1] + b"\n"
    return data[:10] + header + data[10 + header_len :]


def test_npy_npz_wrong_shapes_and_huge_sizes(files, tmp_path):
    data = files["a.npy"]
    for shape in (
        f"({N - 1}, 4)",
        f"({N + 1}, 4)",
        "(10000000000, 4)",
        f"({N}, 4000000000)",
        "(-1, 4)",
        f"({N},)",
        "()",
        f"({N}, 2)",
    ):
        got = read_bytes(tmp_path, "a.npy", _npy_with_shape(data, shape))
        if isinstance(got, io.PointCloud):
            assert len(got) < N
    for version in (0, 2, 3, 255):
        read_bytes(tmp_path, "a.npy", data[:6] + bytes([version]) + data[7:])
    src = zipfile.ZipFile(BytesIO(files["a.npz"]))
    for shape in (b"(99999999999, 3)", b"(5, 3)", b"(-3, 3)"):
        buf = BytesIO()
        with zipfile.ZipFile(buf, "w") as dst:
            for info in src.infolist():
                member = src.read(info.filename)
                if info.filename == "xyz.npy":
                    member = re.sub(rb"'shape': \([^)]*\)", b"'shape': " + shape, member)
                dst.writestr(zipfile.ZipInfo(info.filename, info.date_time), member)
        assert isinstance(read_bytes(tmp_path, "a.npz", buf.getvalue()), InputError)


def test_text_and_kitti_corruptions(files, tmp_path):
    text = files["a.csv"]
    cases = [
        text + b"1,2\n",
        text + "1,2,\u00e4\n".encode(),
        text.replace(b",", b";", 5),
        b"\x00\x01" * 50,
        b"# only a comment\n",
        b"1,2,3" + b",4" * 20000 + b"\n",
        text.replace(b"\n", b"\r\n"),
        text.split(b"\n")[0]
        + b"\n"
        + b"nan,1,2"
        + b",0" * (text.split(b"\n")[0].count(b",") - 2)
        + b"\n",
    ]
    for v in cases:
        got = read_bytes(tmp_path, "a.csv", v)
        if isinstance(got, io.PointCloud):
            assert np.isfinite(got.xyz).all()
    kitti = files["a.bin"]
    for v in (kitti[:-1], np.full(8, np.nan, "<f4").tobytes(), np.full(8, np.inf, "<f4").tobytes()):
        assert isinstance(read_bytes(tmp_path, "a.bin", v), InputError)


SUFFIXES = st.sampled_from([".las", ".laz", ".ply", ".npy", ".npz", ".csv", ".txt", ".bin", ".xyz"])


@FAST
@given(blob=st.binary(min_size=1, max_size=600), suffix=SUFFIXES)
def test_random_bytes_under_every_extension(tmp_path_factory, blob, suffix):
    read_bytes(tmp_path_factory.mktemp("blob"), "r" + suffix, blob)


@pytest.mark.slow
@LONG
@given(blob=st.binary(min_size=1, max_size=2000), suffix=SUFFIXES)
def test_random_bytes_under_every_extension_long(tmp_path_factory, blob, suffix):
    read_bytes(tmp_path_factory.mktemp("blob"), "r" + suffix, blob)


# ------------------------------------------------------------------ the ops validation layer

DTYPES = [
    "bool",
    "int8",
    "uint16",
    "int32",
    "int64",
    "uint64",
    "float16",
    "float32",
    "float64",
    "complex64",
]


@st.composite
def arrays(draw, max_rows: int = 40):
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    ndim = draw(st.integers(0, 3))
    shape = tuple(draw(st.integers(0, max_rows if axis == 0 else 4)) for axis in range(ndim))
    size = int(np.prod(shape)) if shape else 1
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    vals = rng.normal(0, draw(st.sampled_from([1e-6, 1.0, 1e3, 1e9])), size)
    if dtype.kind == "f" and size and draw(st.booleans()):
        vals[rng.integers(0, size)] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    with np.errstate(all="ignore"):
        arr = vals.astype(dtype).reshape(shape)
    if draw(st.booleans()) and arr.ndim >= 1 and arr.shape[0] > 1:
        arr = arr[::2]  # non-contiguous
    return arr


def _expect_result_or_input_error(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except InputError as exc:
        assert str(exc).strip()
        return exc


def _ops_calls(x, y, k, size, n_sp):
    n = len(x) if x.ndim else 0
    calls = [
        (ops.voxelize, (x, size), {}),
        (ops.occupied_cells, (x, size), {}),
        (ops.knn, (x, k), {}),
        (ops.knn_edges, (x, k), {}),
        (ops.knn_graph, (x, k, k), {}),
        (ops.symmetric_edges, (x,), {}),
        (ops.cluster_superpoints, (y, x), {"n_superpoints": n_sp}),
        (ops.boundary_metrics, (x, y, np.zeros((0, 2), np.int64)), {}),
        (ops.oracle_accuracy, (x, y), {}),
        (ops.geometric_features, (x, y), {}),
        (ops.smooth_rows, (x, y), {}),
        (ops.voxel_adjacency, (x,), {}),
        (segment, (x, n_sp), {"model": None}),
    ]
    if n and x.ndim == 2 and x.shape[1] == 3 and x.dtype.kind in "fiu":
        grid = _expect_result_or_input_error(ops.voxelize, x, size)
        if isinstance(grid, ops.VoxelGrid):
            calls += [(ops.voxel_mean, (y, grid), {}), (ops.voxel_majority, (y, grid), {})]
    return calls


OPS_ARGUMENTS = {
    "x": arrays(),
    "y": arrays(),
    "k": st.sampled_from([-1, 0, 1, 3, 10**6, 2.5, "3", None]),
    "size": st.sampled_from([0.0, -1.0, 1e-300, 0.1, 1.0, 1e300, float("nan"), float("inf"), "1"]),
    "n_sp": st.sampled_from([None, -1, 0, 1, 5, 10**12, True, 2.0]),
}


def _check_ops(x, y, k, size, n_sp):
    for fn, args, kwargs in _ops_calls(x, y, k, size, n_sp):
        _expect_result_or_input_error(fn, *args, **kwargs)


@FAST
@given(**OPS_ARGUMENTS)
def test_ops_validation_layer_never_raises_anything_but_input_error(x, y, k, size, n_sp):
    _check_ops(x, y, k, size, n_sp)


@pytest.mark.slow
@LONG
@given(**OPS_ARGUMENTS)
def test_ops_validation_layer_long(x, y, k, size, n_sp):
    _check_ops(x, y, k, size, n_sp)


def test_empty_two_dimensional_values_are_an_input_error_or_a_result():
    """Found by the fuzz run: smooth_rows reshaped a (0, 0) array and raised ValueError."""
    empty = np.zeros((0, 0), np.int8)
    _check_ops(empty, np.array(True), -1, 0.0, None)
    out = ops.smooth_rows(np.zeros((0, 2), np.float32), np.zeros((0, 3), np.int64))
    assert out.shape == (0, 2)


def test_dtype_rules_of_coordinates():
    xyz = np.random.default_rng(0).random((50, 3)) * 10
    ref = segment(xyz.round(), 5, model=None)
    np.testing.assert_array_equal(segment(xyz.round().astype(np.int32), 5, model=None), ref)
    np.testing.assert_array_equal(segment(xyz.round().astype(np.uint16), 5, model=None), ref)
    half = xyz.astype(np.float16)
    np.testing.assert_array_equal(
        segment(half, 5, model=None), segment(half.astype(np.float32), 5, model=None)
    )
    for bad, match in [
        (xyz > 5, "booleans are not accepted"),
        (xyz.astype(np.complex64), "complex64"),
        (np.full((4, 3), 2**60, np.int64), "beyond"),
        (xyz.astype(object), "object"),
    ]:
        with pytest.raises(InputError, match=match):
            segment(bad, 5, model=None)


@pytest.mark.slow
def test_atheris_native_boundary_target(tmp_path):
    """A short coverage-guided run of tests/fuzz_native.py (skipped when atheris is absent)."""
    pytest.importorskip("atheris")
    import subprocess
    import sys

    from conftest import subprocess_env

    target = Path(__file__).parents[1] / "fuzz_native.py"
    res = subprocess.run(
        [
            sys.executable,
            str(target),
            "-atheris_runs=4000",
            "-max_len=4096",
            f"-artifact_prefix={tmp_path}/",
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env=subprocess_env(),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Done 4000" in res.stderr
