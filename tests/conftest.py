"""Shared fixtures. Real scans live in ../shared/data (never copied here); tests that
need them skip cleanly when that folder is absent."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "overseg", deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "overseg"))

# kernel tests check identical results for more threads than this machine may have cores;
# the cap of overseg.validation.check_threads would otherwise reduce them to the core count
os.environ.setdefault("OVERSEG_MAX_THREADS", "64")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("OVERSEG_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real scans not available ({SHARED_DATA} absent)")
    return SHARED_DATA


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def subprocess_env(**extra: str) -> dict:
    """Environment for `python -m overseg` subprocesses: they import the same overseg as the
    tests (the installed package in CI, python/ in a dev checkout with PYTHONPATH=python)."""
    import overseg

    env = dict(os.environ)
    pkg_root = str(Path(overseg.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([pkg_root, env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


def run_python(*args: Any, timeout: float | None = None, **extra_env: str):
    """``python ARGS`` in a subprocess with :func:`subprocess_env` (plus ``extra_env``), its
    output captured as text; returns the ``subprocess.CompletedProcess``."""
    return subprocess.run(
        [sys.executable, *map(str, args)],
        capture_output=True,
        text=True,
        env=subprocess_env(**extra_env),
        timeout=timeout,
    )


def cli_argv(command: str, *positional: Any, **options: Any) -> list[str]:
    """An ``overseg`` command line, the options in the order given: a one-letter name takes
    one dash, a longer one two with ``_`` as ``-``, ``True`` stands for a bare flag::

        cli_argv("segment", src, o=out, tile_size=20, q=True)
        == ["segment", str(src), "-o", str(out), "--tile-size", "20", "-q"]
    """
    argv = [command, *map(str, positional)]
    for name, value in options.items():
        argv.append(f"-{name}" if len(name) == 1 else "--" + name.replace("_", "-"))
        if value is not True:
            argv.append(str(value))
    return argv


def segment_argv(src: Any, out: Any, **options: Any) -> list[str]:
    """``overseg segment SRC -o OUT --model none ... -q``: a quiet geometric run, ``options``
    in between as for :func:`cli_argv`."""
    return cli_argv("segment", src, o=out, model="none", **options, q=True)
