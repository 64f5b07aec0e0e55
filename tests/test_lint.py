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
_TEXT_EXT = {
    ".py",
    ".md",
    ".toml",
    ".txt",
    ".cpp",
    ".hpp",
    ".h",
    ".pyi",
    ".html",
    ".cfg",
    ".sh",
    "",
}


def _checked_files(root: Path) -> list[Path]:
    """The text files git tracks under ``root``: a virtual environment (or any other
    untracked folder) made inside the checkout under whatever name is never read."""
    r = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, timeout=60)
    if r.returncode != 0:
        pytest.skip(f"not a git checkout ({root}): {r.stderr.decode(errors='replace').strip()}")
    out = []
    for name in r.stdout.decode().split("\0"):
        p = root / name
        if not name or not p.is_file() or p.suffix not in _TEXT_EXT:
            continue
        if p.suffix == "" and p.parent.name != ".ci":
            continue
        out.append(p)
    return out


def _conflict_markers(files: list[Path], root: Path) -> list[str]:
    bad = []
    for p in files:
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if line.rstrip() == _MARKERS[1] or line.startswith((_MARKERS[0], _MARKERS[2])):
                bad.append(f"{p.relative_to(root)}:{i}")
    return bad


def test_no_merge_conflict_markers():
    """A merge that left its markers in a text file (it happened once, in RESULTS.md)."""
    bad = _conflict_markers(_checked_files(REPO), REPO)
    assert not bad, "merge-conflict markers: " + ", ".join(bad[:20])


def test_marker_check_reads_only_tracked_files(tmp_path):
    """A venv inside the clone under any name (venv, env, .v) holds third-party files that
    may contain such lines; only what git tracks is checked."""
    if shutil.which("git") is None:
        pytest.skip("git not installed")
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True, timeout=60)
    (tmp_path / "mod.py").write_text("x = 1\n")
    subprocess.run(["git", "-C", str(tmp_path), "add", "mod.py"], check=True, timeout=60)
    for venv in ("venv", "env", ".v"):
        lib = tmp_path / venv / "lib"
        lib.mkdir(parents=True)
        (lib / "third_party.py").write_text(_MARKERS[0] + "HEAD\n" + _MARKERS[1] + "\n")
    files = _checked_files(tmp_path)
    assert [p.name for p in files] == ["mod.py"]
    assert _conflict_markers(files, tmp_path) == []
    (tmp_path / "mod.py").write_text(_MARKERS[1] + "\n")
    assert _conflict_markers(files, tmp_path) == ["mod.py:1"]
