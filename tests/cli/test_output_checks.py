"""Issue 23 item 20 (CLI wiring of io.check_writable); item 15 on the streamed path is the
``laz-streamed`` case of test_cli_defects.py."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import cli, io, synthetic
from overseg.cli import segment as seg_cli
from overseg.errors import InputError


def _scene(path, n, seed=0, **attrs):
    cloud = synthetic.generate_scene("urban", n_points=n, seed=seed)
    cloud = io.PointCloud(cloud.xyz, {**cloud.attributes, **{
        k: np.full(len(cloud.xyz), 1.5, np.float32) for k in attrs}}, cloud.labels)
    io.write(path, cloud)
    return path


@pytest.fixture
def no_segmentation(monkeypatch):
    """The segmentation must not be reached: the output check comes first."""
    def reached(*a, **k):
        raise AssertionError("the segmentation ran before the output was checked")

    monkeypatch.setattr(seg_cli, "segment", reached)
    monkeypatch.setattr(seg_cli, "choose_voxel_size", reached)


def _one_error_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    assert "error:" in err[0] and "Traceback" not in err[0]
    return err[0]


def test_a_ply_output_with_a_non_ascii_field_fails_before_the_segmentation(
        tmp_path, capsys, no_segmentation):
    src = _scene(tmp_path / "scan.npz", 2000, **{"höhe": 1})
    out = tmp_path / "o.ply"
    assert cli.main(["segment", str(src), "-o", str(out), "--model", "none", "-q"]) == 2
    assert "non-ASCII" in _one_error_line(capsys)
    assert not out.exists()


def test_a_las_output_with_a_long_field_name_fails_before_the_segmentation(
        tmp_path, capsys, no_segmentation):
    pytest.importorskip("laspy")
    src = _scene(tmp_path / "scan.npz", 2000, **{"a_field_name_longer_than_32_characters": 1})
    out = tmp_path / "o.laz"
    assert cli.main(["segment", str(src), "-o", str(out), "--model", "none", "-q"]) == 2
    assert "32 characters" in _one_error_line(capsys)
    assert not out.exists()


def test_the_nested_level_fields_are_checked_too(tmp_path, capsys, monkeypatch,
                                                 no_segmentation):
    src = _scene(tmp_path / "scan.npz", 2000)
    seen = []
    real = io.check_writable

    def spy(path, cloud, **kw):
        seen.append(list(kw.get("extra_fields", ())))
        return real(path, cloud, **kw)

    monkeypatch.setattr(seg_cli.io, "check_writable", spy)
    with pytest.raises(AssertionError, match="segmentation ran"):
        cli.main(["segment", str(src), "-o", str(tmp_path / "o.ply"), "--model", "none",
                  "-q", "--n-superpoints", "60,20", "--colorize"])
    assert seen == [["superpoint_0", "superpoint_1", "red", "green", "blue"]]


def test_a_streamed_run_checks_every_output_before_any_tile(tmp_path, capsys, monkeypatch):
    pytest.importorskip("laspy")
    src = _scene(tmp_path / "scan.laz", 2000)
    import overseg.tiles as tiles

    def refuse(path, cloud, **kw):
        raise InputError(f"{path}: refused by the check")

    def reached(*a, **k):
        raise AssertionError("segment_files ran before the outputs were checked")

    monkeypatch.setattr(seg_cli.io, "check_writable", refuse)
    monkeypatch.setattr(tiles, "segment_files", reached)
    out = tmp_path / "out"
    out.mkdir()
    rc = cli.main(["segment", str(src), "-o", str(out), "--tile-size", "50", "--model",
                   "none", "-q", "--scheduler", "serial"])
    assert rc == 2
    line = _one_error_line(capsys)
    assert "refused by the check" in line and str(out / "scan.laz") in line


# ------------------------------------------------ --wait: another run holds the output folder


def test_wait_waits_for_another_run_into_the_same_folder(tmp_path, capsys):
    pytest.importorskip("laspy")
    import fcntl
    import os
    import threading

    from overseg.tiles import STATE_DIR

    src = _scene(tmp_path / "scan.laz", 3000)
    out = tmp_path / "out"
    (out / STATE_DIR).mkdir(parents=True)
    fd = os.open(out / STATE_DIR / "scan.lock", os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # "another run" holds the folder
    argv = ["segment", str(src), "-o", str(out), "--tile-size", "50", "--model", "none",
            "-q", "--scheduler", "serial", "--n-superpoints", "30"]
    released = threading.Timer(1.0, os.close, [fd])
    try:
        assert cli.main(argv) == 2
        assert "another overseg run" in _one_error_line(capsys)
        released.start()
        assert cli.main([*argv, "--wait"]) == 0
    finally:
        if released.ident is None:
            os.close(fd)  # the timer never started: release the lock here
        else:
            released.join()
    assert (out / "scan.laz").exists()


def test_wait_needs_a_streamed_run(tmp_path, capsys):
    src = _scene(tmp_path / "scan.npz", 500)
    assert cli.main(["segment", str(src), "-o", str(tmp_path / "o.npz"), "--wait"]) == 2
    assert "--wait needs a streamed" in _one_error_line(capsys)
