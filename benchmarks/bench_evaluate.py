"""Table-2-style comparison: every method at ~1050 superpoints on the labeled ALS files of
../shared/data (ASPRS labels mapped with asprs-default) and/or on a synthetic test set.

    python benchmarks/bench_evaluate.py --set als --append
    python benchmarks/bench_evaluate.py --set synthetic --append
    python benchmarks/bench_evaluate.py --set als --methods grid,vccs \\
        --n-superpoints 250,500,1050,2000 --curves /tmp/c.png

Writes JSON + markdown under --out; --append adds the micro-averaged table (and the
per-scene table) with the command to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

use_overseg()

from _p4_common import SYNTHETIC, als_paths, append_results, command_line  # noqa: E402
from overseg import evaluate as ev  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--set", choices=["als", "synthetic"], default="als")
    p.add_argument("--methods", default=",".join(ev.DEFAULT_METHODS))
    p.add_argument("--n-superpoints", default="1050")
    p.add_argument("--spg-backend", default="native", choices=["native", "cut-pursuit", "auto"])
    p.add_argument("--out", default="/tmp/overseg_eval")
    p.add_argument("--curves", default=None)
    p.add_argument("--figures", default=None, help="directory for Figure-3 pictures")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument(
        "--append", action="store_true", help="append the tables to benchmarks/RESULTS.md"
    )
    p.add_argument(
        "--points",
        type=int,
        default=None,
        help="--set synthetic: points per scene instead of the test set's (a quick smoke run)",
    )
    a = p.parse_args(argv)
    methods = [m for m in a.methods.split(",") if m]
    targets = [int(t) for t in a.n_superpoints.split(",")]
    if a.set == "als":
        scenes, label_field, label_map = als_paths(), "classification", "asprs-default"
    else:
        scenes, label_field, label_map = SYNTHETIC, "labels", "synthetic"
        if a.points:
            scenes = [
                ":".join(sc.split(":")[:2] + [str(a.points)] + sc.split(":")[3:]) for sc in scenes
            ]
    os.makedirs(a.out, exist_ok=True)
    t0 = time.perf_counter()
    res = ev.evaluate(
        scenes,
        methods,
        targets,
        label_field=label_field,
        label_map=label_map,
        threads=a.threads,
        params={"spg": {"backend": a.spg_backend}},
        progress=True,
        keep_superpoints=bool(a.figures),
    )
    wall = time.perf_counter() - t0
    md = ev.to_markdown(res)
    print(md)
    ev.write_json(res, os.path.join(a.out, f"table2_{a.set}.json"))
    with open(os.path.join(a.out, f"table2_{a.set}.md"), "w") as fh:
        fh.write(md)
    if a.curves:
        ev.plot_curves(res, a.curves)
    if a.figures:
        ev.render_figures(res, a.figures, threads=a.threads)
    if a.append:
        title = {
            "als": "Table 2 (ALS, ../shared/data, 11 labeled files)",
            "synthetic": "Table 2 (synthetic test set)",
        }[a.set]
        notes = (
            f"protocol: 0.05 m voxel-mean sampling with majority labels, {label_map} labels, k=20 "
            "directed "
            f"graph, tolerance 1, knob bisected per scene to +-5%, micro-averaged; spg backend "
            f"{a.spg_backend}; wall {wall:.0f} s"
        )
        append_results(title, command_line(), md, notes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
