"""Shared by the benchmark scripts: choose which overseg is timed, run a measurement in a fresh
interpreter (so that peak RSS belongs to that measurement alone) and name the CPU for
RESULTS.md.

The scripts time the *installed* package: whatever ``import overseg`` resolves to on the
normal ``sys.path`` (site-packages after ``pip install``, or the folder in ``PYTHONPATH``).
``--source`` on the command line, or ``OVERSEG_BENCH_SOURCE=1``, puts this checkout's
``python/`` first instead (it needs the development build of ``_core`` there). Every script
prints the installation path and version it timed (:func:`use_overseg`), and the children
it starts import that same installation (:func:`overseg_env`).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCE_FLAG = "--source"


def use_overseg(argv: list[str] | None = None) -> str:
    """Import overseg from the installation (or from this checkout's ``python/`` with
    ``--source`` / ``OVERSEG_BENCH_SOURCE=1``; the flag is removed from ``sys.argv``), print
    which one, and return its package folder."""
    args = sys.argv if argv is None else argv
    source = os.environ.get("OVERSEG_BENCH_SOURCE", "") not in ("", "0")
    if SOURCE_FLAG in args:
        args.remove(SOURCE_FLAG)
        source = True
    if source:
        sys.path.insert(0, str(REPO / "python"))
    try:
        import overseg
    except ImportError as exc:
        where = "this checkout's python/ (--source)" if source else "the installation"
        raise SystemExit(f"cannot import overseg from {where}: {exc}") from None
    folder = str(Path(overseg.__file__).resolve().parent)
    print(
        f"# timing overseg {overseg.__version__} from {folder}{' (--source)' if source else ''}",
        flush=True,
    )
    return folder


def overseg_env(env: dict | None = None) -> dict:
    """Environment for a child interpreter that imports the overseg this process imported."""
    import overseg

    env = dict(os.environ if env is None else env)
    root = str(Path(overseg.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    return env


def child(code: str, *args: str) -> dict:
    """Run ``code`` in a new Python process; its last stdout line is a JSON result."""
    res = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=overseg_env()
    )
    if res.returncode != 0:
        raise SystemExit(f"benchmark child failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])



def cpu_model(fallback: str) -> str:
    """The CPU's model name from /proc/cpuinfo, or ``fallback`` where that is unreadable."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return fallback


def machine_line() -> str:
    """CPU, cores, RAM, OS and Python of this machine, for the 'machine:' line of RESULTS.md."""
    cpu = cpu_model(platform.processor() or "unknown CPU")
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
        mem_s = f", {mem:.0f} GiB RAM"
    except (ValueError, OSError):
        mem_s = ""
    return (
        f"{cpu}, {os.cpu_count()} logical cores{mem_s}, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}"
    )


def save_synthetic_scene(folder: str, n_points: int, seed: int) -> tuple[str, int]:
    """The urban synthetic scene (UTM offsets) as float64 ``folder/scene.npy``: (path, point count).

    Uses the overseg that :func:`use_overseg` imported."""
    import numpy as np
    from overseg import synthetic

    cloud = synthetic.generate_scene("urban", n_points=n_points, seed=seed, utm_offset=True)
    path = os.path.join(folder, "scene.npy")
    np.save(path, np.ascontiguousarray(cloud.xyz, dtype=np.float64))
    return path, len(cloud.xyz)


def print_and_append(text: str, no_append: bool = False) -> None:
    """Print a finished RESULTS.md section and append it there unless ``no_append``."""
    print(text)
    if not no_append:
        with open(REPO / "benchmarks" / "RESULTS.md", "a", encoding="utf-8") as fh:
            fh.write(text)


def append_results(title: str, command: str, notes: str, table: str) -> None:
    """Append a dated section (machine, load, command, notes, table) to benchmarks/RESULTS.md."""
    import datetime
    import platform

    load = os.getloadavg()[0]
    with open(REPO / "benchmarks" / "RESULTS.md", "a") as f:
        f.write(
            f"\n## {title} ({datetime.date.today().isoformat()})\n\n"
            f"Machine: {platform.machine()}, {os.cpu_count()} cores, load {load:.1f}; command: "
            f"`{command}`. {notes}\n\n"
            f"{table}\n"
        )
