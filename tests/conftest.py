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


def modules_after(code: str, timeout: float = 120) -> set[str]:
    """The names in ``sys.modules`` once ``code`` has run in a fresh interpreter (an error
    in ``code`` fails the calling test with its traceback)."""
    r = run_python("-c", code + "\nimport sys\nprint('\\n'.join(sys.modules))", timeout=timeout)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.split())


def run_overseg(*argv: Any, timeout: float | None = None, **extra_env: str):
    """``python -m overseg ARGV`` as :func:`run_python` runs it."""
    return run_python("-m", "overseg", *argv, timeout=timeout, **extra_env)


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


# the LAS 1.3+ waveform fields
LAS_WAVEFORM_FIELDS = ("wavepacket_offset", "wavepacket_size", "return_point_wave_location",
                       "x_t", "y_t", "z_t")


def random_las(path: Any, pf: int, n: int, *, seed: int = 0, waveform: bool = True,
               extra: bool = False) -> None:
    """Write a LAS file of point format ``pf`` (version 1.2, 1.3 or 1.4 as the format needs)
    with ``n`` points of random values in every field, the waveform fields left zero unless
    ``waveform``, with the extra-byte fields ``height`` (f4) and ``count3`` (3u2) when
    ``extra``."""
    import laspy

    rng = np.random.default_rng(seed + pf)
    version = "1.4" if pf >= 6 else ("1.3" if pf >= 4 else "1.2")
    h = laspy.LasHeader(version=version, point_format=pf)
    h.scales = [0.01, 0.01, 0.001]
    h.offsets = [500_000.0, 6_000_000.0, 0.0]
    if extra:
        h.add_extra_dims([laspy.ExtraBytesParams("height", "f4"),
                          laspy.ExtraBytesParams("count3", "3u2")])
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    a = las.points.array
    for name in a.dtype.names:
        dt = a.dtype[name].base
        shape = (n,) + a.dtype[name].shape
        if name in LAS_WAVEFORM_FIELDS and not waveform:
            continue
        if dt.kind in "iu":
            info = np.iinfo(dt)
            lo, hi = max(int(info.min), -(2**31)), min(int(info.max), 2**31 - 1)
            a[name] = rng.integers(lo, hi, shape, endpoint=True).astype(dt)
        else:
            a[name] = rng.normal(size=shape).astype(dt)
    las.write(str(path))


def guarded(fn, what: str, *, peak_limit: int, hang_limit: int = 30):
    """``fn()``, its InputError returned instead of raised; fails the test on any other
    exception, a run over ``hang_limit`` seconds, an empty error message or more than
    ``peak_limit`` bytes allocated (numpy's allocations are traced by tracemalloc)."""
    import signal
    import tracemalloc

    from overseg.errors import InputError

    def alarm(signum, frame):
        raise TimeoutError(f"{what} did not finish in {hang_limit} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(hang_limit)
    tracemalloc.start()
    try:
        return fn()
    except InputError as exc:
        assert str(exc).strip(), "empty error message"
        return exc
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        assert peak < peak_limit, f"{what}: {peak} bytes allocated"
