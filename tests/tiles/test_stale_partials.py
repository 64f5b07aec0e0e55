"""remove_stale_partials lives once, in overseg.io.atomic (tiles and the CLI import it)."""

from __future__ import annotations

import subprocess
import sys

from overseg import cli
from overseg.io import atomic
from overseg.tiles import outdir


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_one_remove_stale_partials_in_io_atomic():
    assert outdir.remove_stale_partials is atomic.remove_stale_partials
    assert "remove_stale_partials" in atomic.__all__


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".a.laz.{dead}.partial"
    other = tmp_path / f".b.laz.{dead}.partial"
    live = atomic.partial_path(tmp_path / "a.laz")  # this process: alive
    for p in (stale, other, live):
        p.write_bytes(b"x")
    assert atomic.remove_stale_partials(tmp_path, "a.laz") == [stale]
    assert other.exists() and live.exists()
    assert atomic.remove_stale_partials(tmp_path) == [other]
    assert live.exists()
    stale.write_bytes(b"x")
    assert cli.remove_stale_partials(tmp_path / "a.laz") == [stale]  # the CLI's form: a path
    assert atomic.remove_stale_partials(tmp_path / "missing") == []
