"""End-to-end benchmark of overseg.segment (geometric mode) on a synthetic scan.

    python benchmarks/bench_segment.py [--points 10000000] [--threads 2] [--no-append]

The scene is generated once (overseg.synthetic, urban UAV-style, UTM-like offsets) and saved
to a temporary .npy. Each measured pipeline runs in a fresh subprocess that loads it, so the
peak RSS (``ru_maxrss``) belongs to that pipeline alone (it includes the 240 MB input array):

* ``overseg``: ``segment(xyz, model=None, threads=T, return_details=True)``, time per stage.
* ``labels``: ``labels = segment(xyz, model=None, threads=T)`` (what the targets are about),
  ``--repeat`` fresh processes (default 3); the median run is reported and judged.
* ``reference``: the same first stages with numpy/scipy: voxel keys with ``np.floor`` +
  ``np.unique(return_inverse)``, voxel means with ``np.bincount``, then
  ``scipy.spatial.cKDTree(...).query(k+1, workers=T)`` on the voxel centroids. It stops there
  (no descriptors, no clustering), so ``ref / overseg(voxelize+knn)`` is a like-for-like ratio
  and the total shows what the rest of the pipeline costs on top. Both run in the same
  invocation so the ratio holds on a noisy machine.

A markdown section (machine, date, command, table) is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import tempfile
import time
from pathlib import Path

from _bench_common import child as _child
from _bench_common import machine_line as _machine
from _bench_common import print_and_append, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

CHILD_OVERSEG = r"""
import json, resource, sys, time
import numpy as np
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); voxel = None if sys.argv[3] == "auto" else float(sys.argv[3])
target = None if sys.argv[4] == "none" else int(sys.argv[4])
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
det = segment(xyz, target, model=None, voxel_size=voxel, threads=threads, return_details=True)
wall = time.perf_counter() - t
print(json.dumps({"wall": wall, "timings": det.timings, "cpu": det.cpu_timings, "n_superpoints": det.n_superpoints,
                  "n_voxels": int(len(det.voxel_counts)), "n_edges": int(len(det.edges)), "voxel_size": det.voxel_size,
                  "rss_input_kb": rss0, "peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""

# what `labels = segment(points)` costs: no details kept, so the pipeline frees what it can
CHILD_LABELS = r"""
import json, resource, sys, time
import numpy as np
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); voxel = None if sys.argv[3] == "auto" else float(sys.argv[3])
target = None if sys.argv[4] == "none" else int(sys.argv[4])
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter(); c = time.process_time()
labels = segment(xyz, target, model=None, voxel_size=voxel, threads=threads)
wall = time.perf_counter() - t; cpu = time.process_time() - c
print(json.dumps({"wall": wall, "cpu": cpu, "n_superpoints": int(labels.max()) + 1, "rss_input_kb": rss0,
                  "peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""

CHILD_REFERENCE = r"""
import json, resource, sys, time
import numpy as np
from scipy.spatial import cKDTree
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); voxel = float(sys.argv[3]); k = int(sys.argv[4])
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter(); c0 = time.process_time()
origin = np.floor(xyz.min(axis=0) / voxel) * voxel
cells = np.floor((xyz - origin) / voxel).astype(np.int64)
dims = cells.max(axis=0) + 1
key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
means = np.stack([np.bincount(inverse, weights=xyz[:, c] - origin[c]) for c in range(3)], 1) / counts[:, None]
t1 = time.perf_counter(); c1 = time.process_time()
dist, idx = cKDTree(means).query(means, k + 1, workers=threads)
t2 = time.perf_counter(); c2 = time.process_time()
print(json.dumps({"voxelize": t1 - t0, "knn": t2 - t1, "total": t2 - t0,
                  "cpu": {"voxelize": c1 - c0, "knn": c2 - c1, "total": c2 - c0}, "n_voxels": int(len(uniq)),
                  "rss_input_kb": rss0, "peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--voxel-size", default="auto", help="voxel edge in metres or 'auto' (segment's default, voxel_size=None)")
    ap.add_argument("--n-superpoints", default="none", help="target count or 'none' (default resolution)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3, help="labels-only runs (median reported)")
    ap.add_argument("--no-append", action="store_true", help="print only, do not append to RESULTS.md")
    use_overseg(argv)
    args = ap.parse_args(argv)

    import numpy as np
    from overseg import synthetic
    from overseg.config import DEFAULT_CONFIG

    DEFAULT_K, FEATURE_K = DEFAULT_CONFIG.k, DEFAULT_CONFIG.feature_k

    t = time.perf_counter()
    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=args.seed, utm_offset=True)
    t_gen = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.npy")
        np.save(path, np.ascontiguousarray(cloud.xyz, dtype=np.float64))
        n = len(cloud.xyz)
        del cloud
        ov = _child(CHILD_OVERSEG, path, str(args.threads), str(args.voxel_size), args.n_superpoints)
        # the labels-only run is what the targets are about: repeated (fresh process each time)
        # and judged on the median, because single runs on a shared VM vary by +-20 %
        labs = [_child(CHILD_LABELS, path, str(args.threads), str(args.voxel_size), args.n_superpoints)
                for _ in range(max(1, args.repeat))]
        labs.sort(key=lambda r: r["wall"])
        lab = labs[len(labs) // 2]
        # the reference grids the points with the voxel segment() used
        ref = _child(CHILD_REFERENCE, path, str(args.threads), repr(ov["voxel_size"]), str(max(DEFAULT_K, FEATURE_K)))

    tm, cm = ov["timings"], ov["cpu"]
    rt, rc = ref, ref["cpu"]
    ov_vk = tm["voxelize"] + tm["knn"]
    ov_vk_cpu = cm["voxelize"] + cm["knn"]
    kq = max(DEFAULT_K, FEATURE_K)

    def cell(w, c):
        return f"{w:.2f} / {c:.2f}"

    rows = [
        ("voxelize (+ voxel means)", cell(tm["voxelize"], cm["voxelize"]), cell(rt["voxelize"], rc["voxelize"])),
        (f"kNN over voxels (k={kq}) + graph", cell(tm["knn"], cm["knn"]), cell(rt["knn"], rc["knn"])),
        ("descriptors (geometric)", cell(tm["descriptors"], cm["descriptors"]), "-"),
        ("cluster_superpoints", cell(tm["cluster"], cm["cluster"]), "-"),
        ("propagate to points", cell(tm["propagate"], cm["propagate"]), "-"),
        ("**total**", "**" + cell(tm["total"], cm["total"]) + "**", cell(rt["total"], rc["total"]) + " (voxelize+kNN only)"),
        ("peak RSS (GiB, incl. the input array), return_details=True", f"{ov['peak_rss_kb'] / 2**20:.2f}",
         f"{ref['peak_rss_kb'] / 2**20:.2f}"),
        ("`labels = segment(xyz)` (no details): wall / CPU (s), median of "
         f"{len(labs)} runs (all: {', '.join(cell(r['wall'], r['cpu']) for r in labs)})",
         cell(lab["wall"], lab["cpu"]), "-"),
        ("`labels = segment(xyz)`: peak RSS (GiB, incl. the input array)", f"{lab['peak_rss_kb'] / 2**20:.2f}", "-"),
    ]
    cmd = "python benchmarks/bench_segment.py " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        load = "load average {:.1f} / {:.1f} / {:.1f}".format(*os.getloadavg())
    except OSError:
        load = "load average unknown"
    lines = [
        "",
        f"## bench_segment: overseg.segment end to end, {n / 1e6:g}M points, threads={args.threads}",
        "",
        f"- date: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}; {load} at the end (shared machine)",
        f"- machine: {_machine()}",
        f"- command: `{cmd.strip()}`",
        f"- scene: overseg.synthetic urban (seed {args.seed}, UTM offsets), generated in {t_gen:.1f} s (not timed); "
        f"voxel {ov['voxel_size']:g} m ({args.voxel_size}) -> {ov['n_voxels']:,} voxels, {ov['n_edges']:,} graph edges, "
        f"{ov['n_superpoints']:,} superpoints (geometric mode, target {args.n_superpoints})",
        f"- reference: numpy `np.unique` voxel keys + `np.bincount` means + `scipy.spatial.cKDTree.query(k={kq + 1}, workers={args.threads})`",
        f"- ratio reference / overseg on the shared stages (voxelize + kNN): **{rt['total'] / ov_vk:.1f}x** wall, "
        f"{rc['total'] / max(ov_vk_cpu, 1e-9):.1f}x CPU time",
        (f"- targets (10M points, 2 cores) for `labels = segment(xyz)`: total <= 10 s -> "
         f"{'met' if lab['wall'] <= 10 else 'NOT met'}; peak RSS <= 2.5 GB -> "
         f"{'met' if lab['peak_rss_kb'] * 1024 <= 2.5e9 else 'NOT met'}; "
         if n >= 10_000_000 else f"- `labels = segment(xyz)` ({n:,} points; the targets are for 10M): ")
        + f"median of {len(labs)} runs wall {lab['wall']:.1f} s (range {labs[0]['wall']:.1f}-{labs[-1]['wall']:.1f}), "
        f"CPU {lab['cpu']:.1f} s over {args.threads} threads, peak RSS "
        f"{lab['peak_rss_kb'] * 1024 / 1e9:.2f} GB; stage split below from the return_details=True run",
        "",
        "| stage | overseg wall / CPU (s) | numpy/scipy reference wall / CPU (s) |",
        "|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    print_and_append("\n".join(lines) + "\n", args.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
