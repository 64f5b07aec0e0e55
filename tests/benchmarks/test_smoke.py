"""Every benchmark script runs on a tiny input against the installed package: the overseg that
``import overseg`` resolves to in this test process (the scripts run in subprocesses with this
process's ``sys.path``; in a dev checkout with PYTHONPATH=python that is the source tree, after
``pip install`` it is site-packages). Each script must print which installation and version
it timed. Nothing is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import overseg
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
FOLDER = str(Path(overseg.__file__).resolve().parent)
TIMED = f"# timing overseg {overseg.__version__} from {FOLDER}"


def _env(pythonpath: list[str]) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(pythonpath)
    env["OMP_NUM_THREADS"] = "1"
    env.pop("OVERSEG_BENCH_SOURCE", None)
    return env


def _same_sys_path() -> list[str]:
    return [p for p in sys.path if p and os.path.isdir(p)]


# script -> arguments of a tiny run (ablation trains models on a built dataset: only its
# start-up, which is where the installed package is imported, runs here)
RUNS = {
    "bench_segment.py": ["--points", "3000", "--repeat", "1", "--threads", "1", "--no-append"],
    "bench_kernels.py": ["--points", "3000", "--only", "voxelize", "--threads", "1", "--no-append"],
    "bench_knn.py": [
        "--points",
        "3000",
        "--stages",
        "knn",
        "--threads",
        "1",
        "--data",
        "{tmp}/knn.npy",
    ],
    "bench_dataset.py": ["--points", "3000", "--tiles", "1", "--workers", "1", "--no-append"],
    "bench_cluster.py": [
        "--graph",
        "{tmp}/graph.npz",
        "--n-points",
        "3000",
        "--coarsen",
        "0",
        "--threads",
        "1",
    ],
    "bench_model.py": ["--points", "3000", "--model", "none", "--threads", "1", "--no-append"],
    "bench_evaluate.py": [
        "--set",
        "synthetic",
        "--points",
        "3000",
        "--methods",
        "grid",
        "--n-superpoints",
        "20",
        "--threads",
        "1",
        "--out",
        "{tmp}/eval",
    ],
    "figure4.py": [
        "synthetic:urban:3000",
        "--model",
        "geometric",
        "--queries",
        "20",
        "--pool",
        "100",
        "--threads",
        "1",
        "--out",
        "{tmp}/fig4",
    ],
    "bench_view.py": ["--points", "3000", "--threads", "1"],
    "bench_hierarchy.py": [
        "--points",
        "3000",
        "--threads",
        "1",
        "--levels",
        "40,10",
        "--no-append",
    ],
    "ablation.py": ["--help"],
    "bench_boundary.py": ["--help"],  # a real run scores held-back scans for minutes
    "bench_file_job.py": ["--points", "3000", "--repeat", "1"],
    "bench_validation.py": ["synthetic:urban:3000", "--counts", "20", "--areas", "50", "--quiet"],
    "bench_attributes.py": ["synthetic:urban:3000", "--quiet"],
    "bench_seams.py": ["--synthetic", "20000", "--no-shared", "--threads", "1", "--no-append"],
    "bench_tiled_hierarchy.py": [
        "--points",
        "20000",
        "--tile-size",
        "20",
        "--levels",
        "300,60",
        "--no-append",
    ],
    "bench_tiles.py": [
        "--points",
        "20000",
        "--reference",
        "20000",
        "--workers",
        "1",
        "--tile-size",
        "20",
        "--levels",
        "200,50",
        "--no-append",
    ],
}


def test_every_benchmark_script_has_a_smoke_run():
    scripts = {p.name for p in BENCH.glob("*.py") if not p.name.startswith("_")}
    assert scripts == set(RUNS), scripts ^ set(RUNS)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    results_md = BENCH / "RESULTS.md"
    before = results_md.read_bytes() if results_md.exists() else b""

    # the folders are made before the threads start: pytest's mktemp is not thread-safe
    tmps = {name: tmp_path_factory.mktemp(name.replace(".py", "")) for name in RUNS}

    def run(name: str):
        tmp = tmps[name]
        args = [a.format(tmp=tmp) for a in RUNS[name]]
        return subprocess.run(
            [sys.executable, str(BENCH / name), *args],
            capture_output=True,
            text=True,
            env=_env(_same_sys_path()),
            cwd=tmp,
            timeout=600,
        )

    with ThreadPoolExecutor(max_workers=3) as pool:
        out = dict(zip(RUNS, pool.map(run, RUNS)))
    assert (results_md.read_bytes() if results_md.exists() else b"") == before
    return out


@pytest.mark.parametrize("name", sorted(RUNS))
def test_benchmark_runs_on_the_installed_package_and_says_which(runs, name):
    res = runs[name]
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    assert TIMED in res.stdout, res.stdout[:500]


def test_the_source_tree_is_used_only_on_request(tmp_path):
    """A script must not put this checkout's python/ before the installation."""
    fake = tmp_path / "site" / "overseg"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('__version__ = "9.9.9"\n')
    script = str(BENCH / "bench_dataset.py")
    res = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True,
                         env=_env([str(tmp_path / "site")]), timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"# timing overseg 9.9.9 from {fake}" in res.stdout
    res = subprocess.run(
        [sys.executable, script, "--source", "--help"],
        capture_output=True,
        text=True,
        env=_env([str(tmp_path / "site")]),
        timeout=120,
    )
    pkg = BENCH.parent / "python" / "overseg"
    if list(pkg.glob("_core*.so")) or list(pkg.glob("_core*.pyd")):
        assert f"from {BENCH.parent / 'python' / 'overseg'} (--source)" in res.stdout
    else:  # a checkout without a development build: --source says it cannot import it
        assert (
            res.returncode != 0
            and "cannot import overseg from this checkout's python/ (--source)" in res.stderr
        )
