"""The committed python/overseg/_core.pyi is what nanobind's stub generator writes for the
importable extension (regenerate with tools/gen_stubs.sh)."""

from __future__ import annotations

import difflib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

STUB = Path(__file__).resolve().parents[2] / "python" / "overseg" / "_core.pyi"


def _stubgen_available() -> bool:
    try:
        return importlib.util.find_spec("nanobind.stubgen") is not None
    except ModuleNotFoundError:
        return False


@pytest.mark.skipif(not _stubgen_available(), reason="nanobind.stubgen is not installed")
def test_committed_stub_matches_the_built_module(tmp_path):
    import nanobind
    from overseg import _core

    # the subprocess imports the same extension as this process
    package_root = str(Path(_core.__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([package_root] + [p for p in sys.path if p])
    out = tmp_path / "_core.pyi"
    run = subprocess.run(
        [sys.executable, "-m", "nanobind.stubgen", "-q", "-m", "overseg._core", "-o", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, f"nanobind.stubgen failed:\n{run.stdout}\n{run.stderr}"
    generated = out.read_text()
    committed = STUB.read_text()
    if generated != committed:
        diff = "".join(
            list(
                difflib.unified_diff(
                    committed.splitlines(True),
                    generated.splitlines(True),
                    "committed python/overseg/_core.pyi",
                    f"generated from {_core.__file__}",
                )
            )[:80]
        )
        pytest.fail(
            "python/overseg/_core.pyi is stale: the bindings changed without regenerating it. "
            f"Run tools/gen_stubs.sh (nanobind {nanobind.__version__}) and commit the "
            f"result.\n{diff}"
        )
