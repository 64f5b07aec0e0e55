"""Shared fixtures. Real scans live in ../shared/data (never copied here); tests that
need them skip cleanly when that folder is absent."""

from __future__ import annotations

import os
from pathlib import Path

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
