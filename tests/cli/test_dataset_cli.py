"""overseg build-dataset / show-sample."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cli_argv
from overseg.cli import main
from overseg.dataset import load_manifest


def _build_argv(out, **options) -> list[str]:
    """``overseg build-dataset`` of one small synthetic scene in 30 m blocks, quiet."""
    return cli_argv(
        "build-dataset", "synthetic:urban:40000:2", o=out, block_size=30, min_points=300, **options,
        q=True
    )


def test_build_dataset_and_show_sample(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(_build_argv(out))
    assert rc == 0, capsys.readouterr().err
    msg = capsys.readouterr().out
    assert "blocks" in msg and str(out) in msg
    man = load_manifest(out)
    assert man["counts"]["samples"] >= 2 and man["settings"]["block_size"] == 30.0
    # resumable: the second run skips the scene and gives the same dataset
    assert main(_build_argv(out)) == 0
    assert load_manifest(out).content_hash == man.content_hash
    st = man["settings"]
    assert st["spacing_factor"] == 3.0 and st["drop_small"] is True and st["group_radius"] is None
    other = tmp_path / "ds2"
    assert main(_build_argv(other, spacing_factor=0, keep_small=True, group_radius=0.5)) == 0
    st2 = load_manifest(other)["settings"]
    assert (
        st2["spacing_factor"] == 0.0 and st2["drop_small"] is False and st2["group_radius"] == 0.5
    )
    png = tmp_path / "s.png"
    assert main(["show-sample", str(out), "1", "-o", str(png)]) == 0
    from PIL import Image

    im = Image.open(png)
    assert im.width > 3 * 300 and im.mode == "RGB"
    arr = np.asarray(im)
    assert len(np.unique(arr.reshape(-1, 3), axis=0)) > 20  # three coloured panels, not blank


def test_cli_errors(tmp_path, capsys):
    assert (
        main(["build-dataset", str(tmp_path / "missing.laz"), "-o", str(tmp_path / "x"), "-q"]) == 2
    )
    assert "file not found" in capsys.readouterr().err
    assert (
        main(
            [
                "build-dataset",
                "synthetic:urban:1000",
                "-o",
                str(tmp_path / "x"),
                "--teacher",
                "sam",
                "-q",
            ]
        )
        == 2
    )
    assert "--sam-checkpoint" in capsys.readouterr().err
    assert main(["show-sample", str(tmp_path), "0", "-o", str(tmp_path / "a.png")]) == 2
    assert "manifest.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["build-dataset", "a.laz", "-o", "x", "--workers", "2", "--scheduler", "tcp://h:1"])
