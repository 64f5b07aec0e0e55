"""End-to-end benchmark of overseg.segment (geometric mode) on a synthetic scan, per stage.

    python benchmarks/bench_segment.py [--points 10000000] [--threads 1,2] [--baseline PATH]
        [--n-superpoints 10000] [--repeat 3] [--laz] [--cli] [--no-append]

The scene is generated once (overseg.synthetic, urban UAV-style, UTM-like offsets) and saved
to a temporary .npy. Every measurement runs in a fresh subprocess that loads it, so each
peak RSS (``ru_maxrss``) belongs to that measurement alone (it includes the input array):

* ``stages``: ``segment(xyz, n, model=None, threads=T, return_details=True)`` for every T of
  ``--threads``: wall and CPU seconds of each stage and the peak RSS reached during it (a
  sampler thread reads /proc/self/statm every 5 ms; the kernels release the GIL), then the
  thread scaling per stage (wall at the first T / wall at the last T).
* ``labels``: ``labels = segment(xyz, n, model=None, threads=T)`` at the last T, ``--repeat``
  fresh processes, median reported (what a user's call costs, details not kept).
* numpy floor: 1-D voxel keys + ``np.unique(return_inverse=True)`` at 0.1 m, min of 3.
* ``--laz``: the laspy (lazrs) read + write floor of the same cloud stored as LAZ, min of 2;
  ``--cli`` also times ``overseg segment cloud.laz -o out.laz --n-superpoints N`` as a whole
  process (file job), against that floor.
* ``--baseline PATH``: the same stage and labels runs with ``PYTHONPATH=PATH`` (another
  tree's ``python/`` folder with its own native module), interleaved with the current tree
  in the same invocation, so before / after ratios hold on a noisy, shared machine.

A markdown section (machine, load, command, tables) is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _bench_common import machine_line as _machine
from _bench_common import overseg_env, print_and_append, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

# per-stage wall, CPU and the peak RSS sampled during each stage
CHILD_STAGES = r"""
import json, resource, sys, threading, time
import numpy as np
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); target = None if sys.argv[3] == "none" else int(sys.argv[3])
page = 4096
samples = []
stop = threading.Event()
def sample():
    with open("/proc/self/statm") as fh:
        while not stop.is_set():
            fh.seek(0)
            samples.append((time.perf_counter(), int(fh.read().split()[1]) * page))
            time.sleep(0.005)
th = threading.Thread(target=sample, daemon=True)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
th.start()
t0 = time.perf_counter()
det = segment(xyz, target, model=None, threads=threads, return_details=True)
wall = time.perf_counter() - t0
stop.set(); th.join()
peaks, start = {}, t0
for name, dt in det.timings.items():
    if name == "total":
        continue
    end = start + dt
    inside = [r for t, r in samples if start <= t <= end]
    peaks[name] = max(inside) / 2**30 if inside else None
    start = end
print(json.dumps({"wall": wall, "timings": det.timings, "cpu": det.cpu_timings, "peak_gib": peaks,
                  "n_superpoints": det.n_superpoints, "n_voxels": int(len(det.voxel_counts)),
                  "n_edges": int(len(det.edges)), "voxel_size": det.voxel_size,
                  "rss_input_gib": rss0 / 2**20,
                  "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}))
"""

CHILD_LABELS = r"""
import json, resource, sys, time
import numpy as np
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); target = None if sys.argv[3] == "none" else int(sys.argv[3])
t = time.perf_counter(); c = time.process_time()
labels = segment(xyz, target, model=None, threads=threads)
wall = time.perf_counter() - t; cpu = time.process_time() - c
print(json.dumps({"wall": wall, "cpu": cpu, "n_superpoints": int(labels.max()) + 1,
                  "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}))
"""

# the floor of any voxel grid: 1-D keys + np.unique(return_inverse=True), min of 3
CHILD_NUMPY = r"""
import json, sys, time
import numpy as np
xyz = np.load(sys.argv[1]); size = float(sys.argv[2])
best = None
for _ in range(3):
    t = time.perf_counter()
    lo = xyz.min(axis=0)
    cells = ((xyz - lo) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    uniq, inverse = np.unique(key, return_inverse=True)
    dt = time.perf_counter() - t
    best = dt if best is None else min(best, dt)
    del cells, key, uniq, inverse
print(json.dumps({"wall": best}))
"""

CHILD_WRITE_LAZ = r"""
import sys
import laspy, numpy as np
xyz = np.load(sys.argv[1])
header = laspy.LasHeader(point_format=6, version="1.4")
header.offsets = np.floor(xyz.min(axis=0))
header.scales = np.array([0.001, 0.001, 0.001])
las = laspy.LasData(header)
las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
las.write(sys.argv[2])
print("{}")
"""

# laspy (lazrs) read + write of the same LAZ: what any tool that rewrites the file pays
CHILD_LASPY = r"""
import json, resource, sys, time
import laspy
best = None
for _ in range(2):
    t = time.perf_counter()
    las = laspy.read(sys.argv[1])
    las.write(sys.argv[2])
    dt = time.perf_counter() - t
    best = dt if best is None else min(best, dt)
    del las
print(json.dumps({"wall": best,
                  "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}))
"""


def run_child(code: str, *args: str, pythonpath: str | None = None) -> dict:
    """Run ``code`` in a new Python process (the given tree first on the path); its last
    stdout line is a JSON result."""
    env = overseg_env()
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join([pythonpath, env.get("PYTHONPATH", "")])
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         env=env)
    if res.returncode != 0:
        raise SystemExit(f"benchmark child failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_cli(laz: str, out: str, target: str, threads: int, pythonpath: str | None) -> dict:
    """Wall seconds and peak RSS (GiB) of the whole ``overseg segment`` process."""
    import resource

    env = overseg_env()
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join([pythonpath, env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "overseg", "segment", laz, "-o", out, "--threads", str(threads)]
    if target != "none":
        cmd += ["--n-superpoints", target]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"overseg segment failed:\n{res.stderr}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    # ru_maxrss of the children is the largest child so far: only exact when this one is
    return {"wall": wall, "peak_rss_gib": peak / 2**20 if peak > before else None}


def stage_table(runs: dict, threads: list[int]) -> list[str]:
    """Rows: stage | for every (tree, T): wall / CPU s, peak GiB | scaling per tree."""
    trees = list(runs)
    first = runs[trees[0]][threads[0]]
    names = [s for s in first["timings"] if s != "total"] + ["total"]
    head = ["stage"] + [f"{tree} T={t}: wall / CPU s (peak GiB)" for tree in trees for t in threads]
    if len(threads) > 1:
        head += [f"{tree} scaling T={threads[0]} / T={threads[-1]}" for tree in trees]
    if len(trees) > 1:
        head += [f"{trees[-1]} / {trees[0]} wall at T={t}" for t in threads]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in names:
        cells = [s if s != "total" else "**total**"]
        for tree in trees:
            for t in threads:
                r = runs[tree][t]
                pk = r["peak_rss_gib"] if s == "total" else r["peak_gib"].get(s)
                pk_s = f" ({pk:.2f})" if pk is not None else ""
                cells.append(f"{r['timings'][s]:.2f} / {r['cpu'][s]:.2f}{pk_s}")
        if len(threads) > 1:
            for tree in trees:
                a, b = runs[tree][threads[0]]["timings"][s], runs[tree][threads[-1]]["timings"][s]
                cells.append(f"{a / b:.2f}x" if b > 0 else "-")
        if len(trees) > 1:
            for t in threads:
                a, b = runs[trees[0]][t]["timings"][s], runs[trees[-1]][t]["timings"][s]
                cells.append(f"{b / a:.2f}" if a > 0 else "-")
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def _load() -> str:
    try:
        return "load average {:.2f} / {:.2f} / {:.2f}".format(*os.getloadavg())
    except OSError:
        return "load average unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts, e.g. 1,2")
    ap.add_argument("--n-superpoints", default="10000", help="target count or 'none'")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3, help="labels-only runs (median reported)")
    ap.add_argument("--baseline", default=None, metavar="PATH",
                    help="python/ folder of another tree to time in the same run (before)")
    ap.add_argument("--laz", action="store_true", help="also the laspy read + write floor")
    ap.add_argument("--cli", action="store_true",
                    help="also `overseg segment` on the LAZ (implies --laz)")
    ap.add_argument("--no-append", action="store_true",
                    help="print only, do not append to RESULTS.md")
    use_overseg(argv)
    args = ap.parse_args(argv)
    threads = [int(t) for t in args.threads.split(",") if t.strip()]
    args.laz = args.laz or args.cli

    import numpy as np
    from overseg import synthetic

    trees = {"before": args.baseline, "after": None} if args.baseline else {"current": None}
    load_start = _load()
    t = time.perf_counter()
    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=args.seed, utm_offset=True)
    t_gen = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.npy")
        np.save(path, np.ascontiguousarray(cloud.xyz, dtype=np.float64))
        n = len(cloud.xyz)
        del cloud
        floor = run_child(CHILD_NUMPY, path, "0.1")
        runs: dict = {tree: {} for tree in trees}
        labels: dict = {tree: [] for tree in trees}
        for t in threads:  # trees interleaved: both see the same load
            for tree, pp in trees.items():
                runs[tree][t] = run_child(CHILD_STAGES, path, str(t), args.n_superpoints,
                                          pythonpath=pp)
                print(f"# {tree} T={t}: {runs[tree][t]['wall']:.2f} s", flush=True)
        for _ in range(max(1, args.repeat)):
            for tree, pp in trees.items():
                labels[tree].append(run_child(CHILD_LABELS, path, str(threads[-1]),
                                              args.n_superpoints, pythonpath=pp))
        lasf = cli = None
        if args.laz:
            laz, out = os.path.join(tmp, "cloud.laz"), os.path.join(tmp, "out.laz")
            run_child(CHILD_WRITE_LAZ, path, laz)
            laz_mb = os.path.getsize(laz) / 1e6
            lasf = run_child(CHILD_LASPY, laz, out)
            if args.cli:
                cli = {tree: run_cli(laz, out, args.n_superpoints, threads[-1], pp)
                       for tree, pp in trees.items()}
    load_end = _load()

    tlast = threads[-1]
    ref = next(iter(runs.values()))[threads[0]]
    given = argv if argv is not None else sys.argv[1:]
    cmd = "python benchmarks/bench_segment.py " + " ".join(given)
    lines = [
        "",
        f"## bench_segment: stages of overseg.segment, {n / 1e6:g}M points, threads {args.threads}",
        "",
        f"- date: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}; "
        f"{load_start} at the start, {load_end} at the end",
        f"- machine: {_machine()}",
        f"- command: `{cmd.strip()}`",
        f"- scene: overseg.synthetic urban (seed {args.seed}, UTM offsets), generated in "
        f"{t_gen:.1f} s (not timed); voxel {ref['voxel_size']:g} m (auto) -> {ref['n_voxels']:,} "
        f"voxels, {ref['n_edges']:,} graph edges, {ref['n_superpoints']:,} superpoints "
        f"(geometric mode, target {args.n_superpoints})",
        f"- numpy floor (1-D voxel keys + `np.unique(return_inverse=True)` at 0.1 m, min of 3): "
        f"{floor['wall']:.2f} s",
    ]
    if args.baseline:
        lines.append(f"- trees: before = `PYTHONPATH={args.baseline}`, after = this checkout "
                     "(runs interleaved)")
    for tree, labs in labels.items():
        labs = sorted(labs, key=lambda r: r["wall"])
        med = labs[len(labs) // 2]
        walls = ", ".join(f"{r['wall']:.2f}" for r in labs)
        lines.append(
            f"- `labels = segment(xyz, {args.n_superpoints}, model=None, threads={tlast})` "
            f"({tree}): median of {len(labs)} {med['wall']:.2f} s wall (all: {walls}), "
            f"{med['cpu']:.2f} s CPU, peak {med['peak_rss_gib']:.2f} GiB; "
            f"**{med['wall'] / floor['wall']:.2f}x the numpy floor**")
    if lasf is not None:
        lines.append(f"- laspy (lazrs) read + write of the same cloud as a {laz_mb:.0f} MB LAZ "
                     f"(min of 2): {lasf['wall']:.2f} s, peak {lasf['peak_rss_gib']:.2f} GiB")
    if cli is not None:
        for tree, r in cli.items():
            pk = f", peak {r['peak_rss_gib']:.2f} GiB" if r["peak_rss_gib"] else ""
            lines.append(f"- `overseg segment cloud.laz -o out.laz --threads {tlast}` ({tree}): "
                         f"{r['wall']:.2f} s{pk}; **{r['wall'] / lasf['wall']:.2f}x laspy "
                         "read + write**")
    lines += ["", "Stages from the `return_details=True` run (peak GiB: the largest RSS sampled "
              "during the stage, input array included):", ""]
    lines += stage_table(runs, threads)
    print_and_append("\n".join(lines) + "\n", args.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
