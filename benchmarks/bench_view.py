"""overseg view / colorize at a million points: Python side and the page in headless Chromium.

Scene: the synthetic urban generator at --points, superpoints from segment(model=None).
Measured: superpoint_rgb (adjacency + palette), write_view (HTML size), and, when Chromium is
installed, the page's own timings (data decoded, WebGL set up, first frame drawn, one pick)
plus the browser's wall time. Reference in the same run: the hash-only colouring
(render.superpoint_colors), which ignores neighbours. Prints a markdown block for RESULTS.md.

    python benchmarks/bench_view.py --points 1000000 --threads 2
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import use_overseg  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--threads", type=int, default=2)
    use_overseg()
    args = ap.parse_args()

    from overseg import colorize, labelmaps, segment, synthetic, view
    from overseg.render import superpoint_colors

    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=0)
    ids = segment(cloud.xyz, None, model=None, threads=args.threads)
    t = time.perf_counter()
    superpoint_colors(ids)
    t_hash = time.perf_counter() - t
    t = time.perf_counter()
    colorize.superpoint_rgb(cloud.xyz, ids, threads=args.threads)
    t_rgb = time.perf_counter() - t
    tmp = Path(tempfile.mkdtemp(prefix="bench_view_"))
    t = time.perf_counter()
    page = view.write_view(tmp / "view.html", cloud.xyz, {"superpoint": ids}, labels=cloud.labels,
                           label_names=labelmaps.get("synthetic").class_names, threads=args.threads)
    t_view = time.perf_counter() - t
    browser = None
    try:
        from test_view import _body_attr, _chromium, run_browser

        if _chromium():
            t = time.perf_counter()
            dom, _, _ = run_browser(page, tmp, "#pick=500,325")
            wall = time.perf_counter() - t
            browser = {
                k: _body_attr(dom, f"data-{k}-ms") for k in ("decode", "webgl", "draw", "pick")
            }
            browser["wall"] = f"{wall:.1f}"
    except ImportError:
        pass
    load = os.getloadavg()
    print(
        f"## bench_view: overseg view / colorize, {args.points:,} points, threads={args.threads}\n"
    )
    print(f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average "
          f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end (shared machine)")
    print(
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical cores, "
        f"Python {platform.python_version()}"
    )
    print(
        f"- command: `python benchmarks/bench_view.py --points {args.points} --threads "
        f"{args.threads}`"
    )
    print(
        f"- scene: synthetic urban seed 0, {len(np.unique(ids)):,} superpoints (geometric mode, no "
        "target)\n"
    )
    print("| step | time |\n|---|---|")
    print(
        f"| reference: hash colours (render.superpoint_colors, no neighbour fix-up) | {t_hash:.2f} "
        "s |"
    )
    print(f"| colorize.superpoint_rgb (adjacency + palette colouring) | {t_rgb:.2f} s |")
    print(f"| view.write_view ({page.stat().st_size / 1e6:.1f} MB HTML) | {t_view:.2f} s |")
    if browser:
        print(
            "| headless Chromium (SwiftShader, no GPU): data decoded / WebGL set up / first frame "
            "| "
            f"{browser['decode']} / {browser['webgl']} / {browser['draw']} ms after the script "
            "starts |"
        )
        print(f"| one click (CPU nearest projected point over all points) | {browser['pick']} ms |")
        print(
            f"| browser wall time (start, parse, render, screenshot, exit) | {browser['wall']} s |"
        )


if __name__ == "__main__":
    main()
