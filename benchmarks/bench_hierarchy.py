"""Nested levels in one call against separate single-level calls (overseg.segment, geometric mode).

    python benchmarks/bench_hierarchy.py [--points 10000000] [--threads 2] \\
        [--levels 20000,4000,1000,250]

The scene is generated once (overseg.synthetic, urban, UTM-like offsets) and saved to a
temporary .npy. Each measurement runs in a fresh subprocess so that its peak RSS
(``ru_maxrss``, which includes the 240 MB input array) belongs to it alone:

* ``single``: ``segment(xyz, levels[0], model=None)``: one single-level call at the finest count
  (what the 1.15x aim is measured against);
* ``hierarchy``: ``segment(xyz, levels, model=None)``: all levels from one clustering pass;
* ``separate``: ``segment(xyz, c, model=None)`` for every count ``c``, one after the other in
  one process (total time, peak RSS of the largest);
* ``graph``: the hierarchy with ``return_details=True`` then
  :func:`overseg.graph.graphs_from_details` (superpoint graphs of every level): the graph time.

A markdown section (machine, date, command, table) is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import tempfile
from pathlib import Path

from _bench_common import child as _child
from _bench_common import machine_line as _machine
from _bench_common import print_and_append, save_synthetic_scene, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

CHILD = r"""
import json, resource, sys, time
import numpy as np
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); mode = sys.argv[3]; levels = [int(c) for c in sys.argv[4].split(",")]
t = time.perf_counter(); c = time.process_time()
out = {}
if mode == "single":
    lab = segment(xyz, levels[0], model=None, threads=threads)
    out["counts"] = [int(lab.max()) + 1]
elif mode == "hierarchy":
    labs = segment(xyz, levels, model=None, threads=threads)
    out["counts"] = [int(x.max()) + 1 for x in labs]
elif mode == "separate":
    out["counts"], out["each"] = [], []
    for n in levels:
        t1 = time.perf_counter()
        lab = segment(xyz, n, model=None, threads=threads)
        out["each"].append(time.perf_counter() - t1)
        out["counts"].append(int(lab.max()) + 1)
        del lab
elif mode == "graph":
    from overseg.graph import graphs_from_details
    det = segment(xyz, levels, model=None, threads=threads, return_details=True)
    t1 = time.perf_counter(); c1 = time.process_time()
    graphs = graphs_from_details(det, xyz)
    out["graph_wall"] = time.perf_counter() - t1; out["graph_cpu"] = time.process_time() - c1
    out["counts"] = [g.n_superpoints for g in graphs]
    out["edges"] = [g.n_edges for g in graphs]
    out["n_voxels"] = int(len(det.voxel_counts)); out["voxel_size"] = det.voxel_size
out["wall"] = time.perf_counter() - t; out["cpu"] = time.process_time() - c
out["peak_rss_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps(out))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--levels", default="20000,4000,1000,250", help="comma-separated counts, finest first"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--no-append", action="store_true", help="print only, do not append to RESULTS.md"
    )
    use_overseg(argv)
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        path, n = save_synthetic_scene(tmp, args.points, args.seed)
        res = {
            m: _child(CHILD, path, str(args.threads), m, args.levels)
            for m in ("single", "hierarchy", "separate", "graph")
        }

    single, hier, sep, gr = res["single"], res["hierarchy"], res["separate"], res["graph"]

    def gib(r):
        return r["peak_rss_kb"] / 2**20

    rows = [
        (f"single level ({args.levels.split(',')[0]})", single),
        (f"hierarchy, one call ({args.levels})", hier),
        (f"separate calls ({args.levels})", sep),
    ]
    cmd = "python benchmarks/bench_hierarchy.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    try:
        load = "load average {:.1f} / {:.1f} / {:.1f}".format(*os.getloadavg())
    except OSError:
        load = "load average unknown"
    ratio_t = hier["wall"] / single["wall"]
    ratio_m = gib(hier) / gib(single)
    lines = [
        "",
        f"## bench_hierarchy: nested levels in one call, {n / 1e6:g}M points, "
        f"threads={args.threads}",
        "",
        f"- date: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}; {load} at "
        "the end (shared machine)",
        f"- machine: {_machine()}",
        f"- command: `{cmd.strip()}`",
        f"- scene: overseg.synthetic urban (seed {args.seed}, UTM offsets); voxel "
        f"{gr['voxel_size']:g} m (auto) -> "
        f"{gr['n_voxels']:,} voxels; geometric mode; one run each (fresh process)",
        f"- hierarchy / single-level call: **{ratio_t:.2f}x** wall, **{ratio_m:.2f}x** peak RSS "
        "(aim <= 1.15x); "
        f"separate calls / hierarchy: {sep['wall'] / hier['wall']:.2f}x wall",
        f"- superpoint graphs of all levels (`graphs_from_details`, after the hierarchy call): "
        f"{gr['graph_wall']:.2f} s wall / {gr['graph_cpu']:.2f} s CPU; directed edges per level "
        f"{gr['edges']}; "
        f"peak RSS of that process {gib(gr):.2f} GiB (return_details=True)",
        "",
        "| run | wall / CPU (s) | peak RSS (GiB, incl. input) | superpoints per level |",
        "|---|---|---|---|",
    ]
    for name, r in rows:
        extra = f" (each: {', '.join(f'{x:.2f}' for x in r['each'])})" if "each" in r else ""
        lines.append(
            f"| {name} | {r['wall']:.2f} / {r['cpu']:.2f}{extra} | {gib(r):.2f} | {r['counts']} |"
        )
    print_and_append("\n".join(lines) + "\n", args.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
