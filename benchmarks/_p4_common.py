"""Shared helpers of the evaluation benchmarks (bench_evaluate, ablation, figure4)."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.environ.get("OVERSEG_DATA", os.path.join(ROOT, "..", "shared", "data"))
RESULTS = os.path.join(HERE, "RESULTS.md")

#: the 11 labeled ALS files of ../shared/data/README.md ("Numbers to beat")
ALS_FILES = [
    "ign_lidarhd/pdaltools__test_data_77050_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77050_627760_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77055_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77055_627760_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77060_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77060_627760_LA93_IGN69.laz",
    "ign_lidarhd/st_barth_subset_100m.laz",
    "lastools/fusa.laz",
    "lastools/house.laz",
    "ahn/ahn_2386_9702.laz",
    "ahn/ahn_2397_9705.laz",
]

#: synthetic test set (seeds disjoint from the dataset builder's 1..999 range)
SYNTHETIC = [
    "synthetic:urban:250000:9001",
    "synthetic:urban:250000:9002",
    "synthetic:street:250000:9003",
    "synthetic:indoor:200000:9004",
]


def als_paths() -> list[str]:
    paths = [os.path.normpath(os.path.join(DATA, f)) for f in ALS_FILES]
    missing = [p for p in paths if not os.path.exists(p)]
    if missing:
        raise SystemExit(f"missing data files (set OVERSEG_DATA): {missing[0]}")
    return paths


def machine() -> str:
    try:
        cpu = subprocess.run(
            ["bash", "-c", "lscpu | sed -n 's/^Model name: *//p'"], capture_output=True, text=True
        ).stdout.strip()
    except Exception:  # noqa: BLE001
        cpu = platform.processor()
    return (
        f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores ({cpu or 'cpu'}), "
        f"Python {platform.python_version()}"
    )


def append_results(title: str, command: str, body: str, notes: str = "") -> None:
    """Append a section to benchmarks/RESULTS.md (never rewrites it)."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = f"\n## {title}\n\n- date: {stamp}\n- machine: {machine()}\n- command: `{command}`\n"
    if notes:
        text += f"- notes: {notes}\n"
    text += "\n" + body.rstrip() + "\n"
    with open(RESULTS, "a", encoding="utf-8") as fh:
        fh.write(text)


def command_line() -> str:
    return " ".join(["python", os.path.relpath(sys.argv[0], ROOT)] + sys.argv[1:])
