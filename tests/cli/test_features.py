"""``overseg segment --features``: the rule of segment(PointCloud, attributes=...), so the same
file gives the same superpoints through the CLI and the API; the default follows
DEFAULT_ATTRIBUTES; the summary line names the columns; bad fields are one-line errors."""

from __future__ import annotations

import numpy as np
import overseg
import pytest
from overseg import cli, io, synthetic
from overseg.cli.common import features_from
from overseg.pipeline import DEFAULT_ATTRIBUTES

pytest.importorskip("laspy")
N_SP = 150


@pytest.fixture(scope="module")
def scan_file(tmp_path_factory):
    cloud = synthetic.generate_scene("urban", n_points=15_000, seed=7, rgb=True, attributes=True,
                                     utm_offset=True)  # fmt: skip
    path = tmp_path_factory.mktemp("features") / "scan.laz"
    overseg.save(path, cloud)
    return path


def _cli(tmp_path, src, *extra, capsys=None):
    out = tmp_path / "out.laz"
    rc = cli.main(["segment", str(src), "-o", str(out), "-q", "--model", "none",
                   "--n-superpoints", str(N_SP), *extra])  # fmt: skip
    captured = capsys.readouterr() if capsys is not None else None
    assert rc == 0, captured.err if captured else rc
    ids = np.asarray(io.read(out).attributes["superpoint"], np.int64)
    return ids, captured


@pytest.mark.parametrize("spec", ["auto", "intensity,rgb", "none", None])
def test_cli_and_api_give_identical_superpoints(tmp_path, scan_file, capsys, spec):
    extra = [] if spec is None else ["--features", spec]
    ids, cap = _cli(tmp_path, scan_file, *extra, capsys=capsys)
    cloud = overseg.load(scan_file)
    kw = {} if spec is None else {"attributes": spec}
    seg = overseg.segment(cloud, N_SP, model=None, return_details=True, **kw)
    assert np.array_equal(ids, seg.labels)
    note = f"attributes: {', '.join(seg.attributes)}" if seg.attributes else "geometry only"
    assert note in cap.out, cap.out
    if spec == "auto":
        assert seg.attributes[:4] == ("intensity", "red", "green", "blue")
        assert "return_ratio" in seg.attributes


def test_the_default_is_the_measured_default(tmp_path, scan_file, capsys):
    from overseg.cli.app import build_parser

    args = build_parser().parse_args(["segment", str(scan_file), "-o", str(tmp_path / "o.laz")])
    assert args.features == DEFAULT_ATTRIBUTES
    ids, _ = _cli(tmp_path, scan_file, capsys=capsys)
    named, _ = _cli(tmp_path, scan_file, "--features", DEFAULT_ATTRIBUTES, capsys=capsys)
    assert np.array_equal(ids, named)


def test_tiled_in_memory_runs_use_the_same_columns(tmp_path, scan_file, capsys):
    # an npz is tiled in memory (a LAS/LAZ input with --tile-size is streamed, tile by tile)
    cloud = overseg.load(scan_file)
    src = tmp_path / "scan.npz"
    overseg.save(src, cloud)
    ids, cap = _cli(tmp_path, src, "--features", "auto", "--tile-size", "60",
                    "--scheduler", "serial", capsys=capsys)  # fmt: skip
    from overseg.tiles import segment_tiles

    feats, _ = features_from(cloud, "auto")
    ref = segment_tiles(cloud.xyz, N_SP, tile_size=60.0, scheduler="serial", features=feats,
                        model=None, threads=1, progress=False)  # fmt: skip
    assert np.array_equal(ids, ref)
    assert "attributes: intensity, red, green, blue" in cap.out


@pytest.mark.parametrize(
    ("fields", "spec", "message"),
    [
        ({}, "reflectance", "--features: the cloud has no field 'reflectance'"),
        ({"intensity": "nan"}, "intensity", "NaN or inf in 1 point(s)"),
    ],
)
def test_bad_fields_are_one_line_errors(tmp_path, capsys, fields, spec, message):
    rng = np.random.default_rng(0)
    attrs = {"intensity": rng.random(500)}
    if fields.get("intensity") == "nan":
        attrs["intensity"][17] = np.nan
    src = tmp_path / "in.npz"
    np.savez(src, xyz=rng.random((500, 3)) * 10, **attrs)
    out = tmp_path / "out.npz"
    rc = cli.main(["segment", str(src), "-o", str(out), "-q", "--features", spec])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == cli.EXIT_USAGE and len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_empty_file_with_auto_features(tmp_path, capsys):
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(version="1.2", point_format=3))
    las.write(str(tmp_path / "empty.las"))
    rc = cli.main(["segment", str(tmp_path / "empty.las"), "-o", str(tmp_path / "out.laz"),
                   "-q", "--model", "none", "--features", "auto"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert "0 points -> 0 superpoints" in capsys.readouterr().out
