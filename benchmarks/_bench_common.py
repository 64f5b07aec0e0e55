"""Shared by the benchmark scripts: run a measurement in a fresh interpreter (so that peak RSS
belongs to that measurement alone) and name the CPU for RESULTS.md."""

from __future__ import annotations

import json
import os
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


def append_results(title: str, command: str, notes: str, table: str) -> None:
    """Append a dated section (machine, load, command, notes, table) to benchmarks/RESULTS.md."""
    import datetime
    import platform

    load = os.getloadavg()[0]
    with open(REPO / "benchmarks" / "RESULTS.md", "a") as f:
        f.write(
            f"\n## {title} ({datetime.date.today().isoformat()})\n\n"
            f"Machine: {platform.machine()}, {os.cpu_count()} cores, load {load:.1f}; command: `{command}`. {notes}\n\n"
            f"{table}\n"
        )
