"""``ruff check`` is part of the test run (ruff comes with the ``test`` extra)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _ruff() -> list[str]:
    try:
        import ruff  # noqa: F401
    except ImportError:
        exe = shutil.which("ruff")
        if exe is None:
            pytest.skip("ruff is not installed (pip install '.[test]')")
        return [exe]
    return [sys.executable, "-m", "ruff"]


def test_ruff_check_is_clean():
    r = subprocess.run([*_ruff(), "check", "--no-cache", "python", "tests", "benchmarks"], cwd=REPO,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr


_MARKERS = ("<" * 7 + " ", "=" * 7, ">" * 7 + " ")


def test_no_merge_conflict_markers():
    """A merge that left its markers in a text file (it happened once, in RESULTS.md)."""
    text_ext = {".py", ".md", ".toml", ".txt", ".cpp", ".hpp", ".h", ".pyi", ".html", ".cfg", ".sh", ""}
    bad = []
    for p in REPO.rglob("*"):
        rel = p.relative_to(REPO)
        if not p.is_file() or rel.parts[0] in {"build", ".git", "dist", ".venv"} or p.suffix not in text_ext:
            continue
        if p.suffix == "" and p.parent.name != ".ci":
            continue
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if line.rstrip() == _MARKERS[1] or line.startswith((_MARKERS[0], _MARKERS[2])):
                bad.append(f"{rel}:{i}")
    assert not bad, "merge-conflict markers: " + ", ".join(bad[:20])
