"""Command line defects of issue 23 (items 10, 15, 18, 21, 22), each run in process through
``overseg.cli.main``."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from conftest import segment_argv
from overseg import cli, io, synthetic


def _scene(path, n, seed=0):
    cloud = synthetic.generate_scene("urban", n_points=n, seed=seed)
    io.write(path, cloud)
    return path


def _one_error_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    assert "error:" in err[0] and "Traceback" not in err[0]
    return err[0]


# ---------------------------------------------------------------- 10: an existing path is a path


def test_existing_file_with_glob_characters_is_that_file(tmp_path, capsys):
    pytest.importorskip("laspy")
    literal = _scene(tmp_path / "a[1].laz", 3000, seed=1)
    _scene(tmp_path / "a1.laz", 5000, seed=2)  # what the glob a[1].laz matches
    out = tmp_path / "o.laz"
    rc = cli.main(["segment", str(literal), "-o", str(out), "--model", "none", "-q",
                   "--n-superpoints", "30"])
    assert rc == 0, capsys.readouterr().err
    assert len(io.read(out)) == 3000


def test_existing_file_with_glob_characters_is_that_file_when_tiled(tmp_path, capsys):
    pytest.importorskip("laspy")
    literal = _scene(tmp_path / "a[1].laz", 3000, seed=1)
    _scene(tmp_path / "a1.laz", 5000, seed=2)
    out = tmp_path / "o.laz"
    rc = cli.main(["segment", str(literal), "-o", str(out), "--model", "none", "-q",
                   "--n-superpoints", "30", "--tile-size", "50", "--scheduler", "serial"])
    assert rc == 0, capsys.readouterr().err
    assert len(io.read(out)) == 3000


def test_a_glob_that_names_no_file_is_still_expanded(tmp_path, capsys):
    pytest.importorskip("laspy")
    _scene(tmp_path / "t1.laz", 2000, seed=1)
    _scene(tmp_path / "t2.laz", 2000, seed=2)
    out = tmp_path / "out"
    rc = cli.main(["segment", str(tmp_path / "t[12].laz"), "-o", str(out), "--model", "none",
                   "-q", "--tile-size", "50", "--scheduler", "serial", "--n-superpoints", "20"])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.glob("*.laz")) == ["t1.laz", "t2.laz"]


def test_segment_help_says_when_a_name_is_a_glob(capsys):
    with pytest.raises(SystemExit):
        cli.main(["segment", "--help"])
    assert "an existing file is never a pattern" in " ".join(capsys.readouterr().out.split())


# ------------------------------------------- 15: re-segmenting replaces the old superpoint fields


def _fields(path) -> set:
    return {n for n in io.read(path).attributes if n.startswith("superpoint")}


# the streamed path (issue 23 item 15 there): the re-segmentations run tiled
STREAMED = ["--tile-size", "50", "--scheduler", "serial"]


@pytest.mark.parametrize(
    "suffix, rerun",
    [("laz", []), ("ply", []), ("npz", []), pytest.param("laz", STREAMED, id="laz-streamed")],
)
def test_resegmenting_an_output_with_levels_replaces_them(tmp_path, capsys, suffix, rerun):
    pytest.importorskip("laspy")
    src = _scene(tmp_path / f"scan.{suffix}", 6000)
    first = tmp_path / f"first.{suffix}"
    assert cli.main(segment_argv(src, first, n_superpoints="120,40,10")) == 0
    assert _fields(first) == {"superpoint", "superpoint_0", "superpoint_1", "superpoint_2"}
    capsys.readouterr()

    again = tmp_path / f"again.{suffix}"
    assert cli.main(segment_argv(first, again, n_superpoints=50) + rerun) == 0
    assert _fields(again) == {"superpoint"}
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "superpoint" in ln]
    assert len(notes) == 1 and "replaced" in notes[0], notes
    assert "superpoint_0" in notes[0] and "superpoint_2" in notes[0]

    two = tmp_path / f"two.{suffix}"
    assert cli.main(segment_argv(first, two, n_superpoints="60,20") + rerun) == 0
    assert _fields(two) == {"superpoint", "superpoint_0", "superpoint_1"}
    sp = io.read(two).attributes
    assert np.array_equal(np.asarray(sp["superpoint"]), np.asarray(sp["superpoint_0"]))


def test_a_first_segmentation_says_nothing_about_old_fields(tmp_path, capsys):
    pytest.importorskip("laspy")
    src = _scene(tmp_path / "scan.laz", 3000)
    assert cli.main(["segment", str(src), "-o", str(tmp_path / "o.laz"), "--model", "none",
                     "-q", "--n-superpoints", "30"]) == 0
    assert "replaced" not in capsys.readouterr().err


# ------------------------------------------------------- 18: two outputs on one path collide


def test_graph_and_output_on_one_path_collide(tmp_path, capsys):
    pytest.importorskip("laspy")
    src = _scene(tmp_path / "scan.laz", 2000)
    both = tmp_path / "x.npz"
    rc = cli.main(["segment", str(src), "-o", str(both), "--graph", str(both), "--model", "none"])
    assert rc == cli.EXIT_USAGE
    line = _one_error_line(capsys)
    assert "collide" in line and "input" not in line, line
    assert "--graph" in line and "-o" in line
    assert not both.exists()


# ------------------------------- 21: several inputs and an output named like a point cloud file


def test_several_inputs_refuse_an_output_with_a_point_cloud_suffix(tmp_path, capsys):
    pytest.importorskip("laspy")
    _scene(tmp_path / "t1.laz", 1500, seed=1)
    _scene(tmp_path / "t2.laz", 1500, seed=2)
    out = tmp_path / "x.laz"
    rc = cli.main(["segment", str(tmp_path / "t*.laz"), "-o", str(out), "--model", "none", "-q"])
    assert rc == cli.EXIT_USAGE
    line = _one_error_line(capsys)
    assert "x.laz" in line and "2 inputs" in line and "folder" in line, line
    assert not out.exists()


def test_one_input_with_a_point_cloud_output_is_still_a_file(tmp_path, capsys):
    pytest.importorskip("laspy")
    _scene(tmp_path / "t1.laz", 1500, seed=1)
    out = tmp_path / "x.laz"
    rc = cli.main(["segment", str(tmp_path / "t*.laz"), "-o", str(out), "--model", "none", "-q",
                   "--tile-size", "50", "--scheduler", "serial", "--n-superpoints", "20"])
    assert rc == 0, capsys.readouterr().err
    assert out.is_file()


# ------------------------------------------ 22: an unreachable Dask scheduler, before any work


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("form", ["tcp://127.0.0.1:{port}", "127.0.0.1:{port}"])
def test_unreachable_scheduler_fails_in_one_line_before_any_work(tmp_path, capsys, form):
    pytest.importorskip("laspy")
    _scene(tmp_path / "t1.laz", 1500, seed=1)
    _scene(tmp_path / "t2.laz", 1500, seed=2)
    out = tmp_path / "out"
    address = form.format(port=_closed_port())
    t0 = time.perf_counter()
    rc = cli.main(["segment", str(tmp_path / "t*.laz"), "-o", str(out), "--model", "none", "-q",
                   "--tile-size", "20", "--scheduler", address])
    took = time.perf_counter() - t0
    assert rc == cli.EXIT_USAGE
    line = _one_error_line(capsys)
    assert "--scheduler: no Dask scheduler answers" in line and address in line, line
    assert took < 10, took
    assert not out.exists()  # no spill, no state folder


def test_unreachable_scheduler_of_build_dataset_fails_before_any_work(tmp_path, capsys):
    out = tmp_path / "ds"
    address = f"tcp://127.0.0.1:{_closed_port()}"
    rc = cli.main(["build-dataset", "synthetic:urban:2000", "-o", str(out), "--scheduler",
                   address, "-q"])
    assert rc == cli.EXIT_USAGE
    assert "no Dask scheduler answers" in _one_error_line(capsys)
    assert not out.exists()
