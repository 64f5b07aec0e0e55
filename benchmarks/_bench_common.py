"""Shared by the benchmark scripts: run a measurement in a fresh interpreter (so that peak RSS
belongs to that measurement alone) and name the CPU for RESULTS.md."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def child(code: str, *args: str) -> dict:
    """Run ``code`` in a new Python process; its last stdout line is a JSON result."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "python"), env.get("PYTHONPATH", "")])
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env)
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
    return f"{cpu}, {os.cpu_count()} logical cores{mem_s}, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def save_synthetic_scene(folder: str, n_points: int, seed: int) -> tuple[str, int]:
    """The urban synthetic scene (UTM offsets) as float64 ``folder/scene.npy``: (path, point count)."""
    sys.path.insert(0, str(REPO / "python"))
    import numpy as np
    from overseg import synthetic

    cloud = synthetic.generate_scene("urban", n_points=n_points, seed=seed, utm_offset=True)
    path = os.path.join(folder, "scene.npy")
    np.save(path, np.ascontiguousarray(cloud.xyz, dtype=np.float64))
    return path, len(cloud.xyz)
