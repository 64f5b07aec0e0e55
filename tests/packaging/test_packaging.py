"""Packaging: one version source, the licence metadata, and a working install without the
optional extras (torch, Dask)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import overseg
import pytest

REPO = Path(__file__).resolve().parents[2]
CHECK = Path(__file__).with_name("no_extras_check.py")
CORE_DEPS = {"numpy", "scipy", "laspy", "lazrs", "plyfile", "tqdm", "pillow"}


def _pyproject() -> dict:
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        tomllib = pytest.importorskip("tomli")
    with open(REPO / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)


def _name(req: str) -> str:
    return re.split(r"[\s\[<>=!~;]", req, maxsplit=1)[0].lower()


def test_version_has_one_source():
    pp = _pyproject()
    assert "version" not in pp["project"] and "version" in pp["project"]["dynamic"]
    provider = pp["tool"]["scikit-build"]["metadata"]["version"]
    assert provider == {
        "provider": "scikit_build_core.metadata.regex",
        "input": "python/overseg/__init__.py",
    }
    source = (REPO / provider["input"]).read_text()
    # the default pattern of scikit-build-core's regex provider
    found = re.findall(r"(?im)^(?:__version__|VERSION)(?: ?: ?str)? *= *(['\"])v?(.+?)\1", source)
    assert [v for _, v in found] == [overseg.__version__]
    assert re.fullmatch(r"\d+\.\d+\.\d+([ab]\d+|rc\d+|\.post\d+|\.dev\d+)?", overseg.__version__)


def test_installed_metadata_matches_the_imported_package():
    try:
        dist = metadata.distribution("overseg")
    except metadata.PackageNotFoundError:
        pytest.skip("overseg is not installed (only imported from the source tree)")
    installed = Path(dist.locate_file("overseg")).resolve()
    if installed != Path(overseg.__file__).resolve().parent:
        pytest.skip(
            f"the imported overseg ({overseg.__file__}) is not the installed one ({installed})"
        )
    assert dist.version == overseg.__version__
    assert dist.metadata["License-Expression"] == "BSD-3-Clause"


def test_license_and_classifiers():
    pp = _pyproject()["project"]
    assert pp["license"] == "BSD-3-Clause" and pp["license-files"] == ["LICENSE"]
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License") and "overseg developers" in text
    # PEP 639: a licence expression replaces the License :: classifiers
    assert not [c for c in pp["classifiers"] if c.startswith("License ::")]


def test_torch_and_dask_are_extras():
    pp = _pyproject()["project"]
    assert {_name(r) for r in pp["dependencies"]} == CORE_DEPS
    extras = pp["optional-dependencies"]
    assert [_name(r) for r in extras["learned"]] == ["torch"]
    assert [_name(r) for r in extras["dask"]] == ["dask"] and "distributed" in extras["dask"][0]
    assert "ruff" in {_name(r) for r in extras["test"]}


_BLOCKER = textwrap.dedent(
    """
    import sys

    class _NotInstalled:
        # behave as if these packages were absent from this interpreter
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "dask", "distributed"):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, _NotInstalled())
    """
)


def test_works_without_torch_and_dask(tmp_path):
    """Geometric mode, I/O, tiles, evaluation and the CLI in a Python where torch and Dask
    cannot be imported (a sitecustomize blocks them, also in child processes)."""
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "sitecustomize.py").write_text(_BLOCKER)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    pkg_root = str(Path(overseg.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([str(shim), pkg_root, env.get("PYTHONPATH", "")])
    work = tmp_path / "work"
    work.mkdir()
    r = subprocess.run(
        [sys.executable, str(CHECK), str(work)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no-extras checks passed" in r.stdout


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{cmd}\n{r.stdout}\n{r.stderr}"
    return r


@pytest.mark.slow
def test_wheel_in_a_venv_without_torch(tmp_path):
    """Build the wheel (or take ``OVERSEG_WHEEL``), install it with only the core dependencies
    into a fresh venv, and run the no-extras checks there."""
    wheel = os.environ.get("OVERSEG_WHEEL")
    if wheel is None:
        dist = tmp_path / "dist"
        _run(
            [sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "-w", str(dist)],
            timeout=7200,
        )
        wheel = str(next(dist.glob("overseg-*.whl")))
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], timeout=600)
    py = str(venv / "bin" / "python")
    _run([py, "-m", "pip", "install", "--no-deps", wheel], timeout=600)
    _run([py, "-m", "pip", "install", *sorted(CORE_DEPS)], timeout=1800)
    _run([py, "-m", "pip", "check"], timeout=300)
    r = _run(
        [
            py,
            "-c",
            "import importlib.metadata as m, overseg; print(overseg.__file__, overseg.__version__, "
            "m.version('overseg'))",
        ],
        cwd=tmp_path,
        timeout=300,
    )
    path, version, meta_version = r.stdout.split()
    assert path.startswith(str(venv)) and version == meta_version == overseg.__version__
    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = _run(
        [py, str(CHECK), str(work)], cwd=tmp_path, env=dict(env, OMP_NUM_THREADS="1"), timeout=1800
    )
    assert "no-extras checks passed" in r.stdout


def test_ci_runs_the_readme_test_command():
    # besides the README's command, .ci/run may only try to install the optional system tools
    # (chromium, cloudcompare, xvfb) whose tests skip without them, and must make a new venv
    # first, so that CI sees what a new user's resolver picks (not what an old venv kept)
    lines = [
        ln
        for ln in (REPO / ".ci" / "run").read_text().splitlines()
        if ln and not ln.startswith(("#", "set ", "cd ")) and "apt-get install" not in ln
    ]
    assert len(lines) == 3, lines
    venv, ci, docs = lines
    assert "mktemp -d" in venv and "-m venv" in venv and "/bin/activate" in venv
    readme = (REPO / "README.md").read_text()
    assert ci.endswith("python -m pytest")
    assert f"```bash\n{ci}\n```" in readme
    assert "learned" in ci and "dask" in ci and "test" in ci and "docs" in ci
    assert docs == "tools/build_docs.sh" and (REPO / docs).is_file()
