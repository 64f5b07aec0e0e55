"""The k-NN + graph stage of ``segment`` on voxel centroids, one stage per fresh process.

    python benchmarks/bench_knn.py --points 10000000 --stages knn,edges,features,smooth,ckdtree
    python benchmarks/bench_knn.py --data local.npy --pkg /path/to/other/python   # other build
    # fused features:
    python benchmarks/bench_knn.py --points 10000000 --stages stage_new,stage_fused

Input: ``generate_scene('urban', points)`` voxelized at 0.1 m, float32 voxel means recentred
on the grid origin (as in segment.py), cached in --data. Every stage prints wall and process
CPU seconds and the child's peak RSS (ru_maxrss, includes the input).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from _bench_common import overseg_env, use_overseg  # noqa: E402

PRELUDE = r"""
import json, resource, sys, time
import numpy as np
from overseg import ops
local = np.load(sys.argv[1])
k, kg, threads = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c
def done(**kw):
    kw["rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(json.dumps(kw))
def neighbors():
    try:
        return ops.knn(local, k, threads=threads, return_distances=False, index_dtype=np.int32)
    except TypeError:
        return ops.knn(local, k, threads=threads)[0]
"""

# numpy reference for smooth_rows: the chunked gather segment() used before the native kernel
NUMPY_SMOOTH = (
    "def _smooth(values, neighbors, rounds, chunk=1 << 17):\n"
    "    values = np.ascontiguousarray(values, dtype=np.float32)\n"
    "    for _ in range(rounds):\n"
    "        out = np.empty_like(values)\n"
    "        for a in range(0, len(values), chunk):\n"
    "            nb = neighbors[a:a + chunk]\n"
    "            valid = nb >= 0\n"
    "            g = values[np.where(valid, nb, 0)] * valid[:, :, None]\n"
    "            den = (valid.sum(axis=1) + 1).astype(np.float32)[:, None]\n"
    "            out[a:a + chunk] = (g.sum(axis=1) + values[a:a + chunk]) / den\n"
    "        values = out\n"
    "    return values\n"
)

STAGES = {
    "knn": "r, w, c = timed(lambda: ops.knn(local, k, threads=threads))\ndone(wall=w, cpu=c)",
    "knn_noDist": "r, w, c = timed(neighbors)\ndone(wall=w, cpu=c, dtype=str(r.dtype))",
    "edges": (
        "nb = ops.knn(local, k, threads=threads)[0]\n"
        "sub = np.ascontiguousarray(nb[:, :kg])\n"
        "e, w, c = timed(lambda: ops.symmetric_edges(sub, threads=threads))\n"
        "done(wall=w, cpu=c, edges=len(e))"
    ),
    "edges32": (
        "nb = neighbors()\n"
        "sub = np.ascontiguousarray(nb[:, :kg])\n"
        "e, w, c = timed(lambda: ops.symmetric_edges(sub, threads=threads))\n"
        "done(wall=w, cpu=c, edges=len(e))"
    ),
    "graph": (
        "r, w, c = timed(lambda: ops.knn_graph(local, k, kg, threads=threads))\n"
        "done(wall=w, cpu=c, edges=len(r[1]), dtype=str(r[0].dtype))"
    ),
    "features": (
        "nb = neighbors()\n"
        "g, w, c = timed(lambda: ops.geometric_features(local, nb, threads=threads))\n"
        "done(wall=w, cpu=c)"
    ),
    "smooth": (
        "nb = neighbors()\n"
        "v = np.random.default_rng(0).random((len(local), 4), dtype=np.float32)\n"
        + NUMPY_SMOOTH
        +
        "s, w, c = timed(lambda: _smooth(v, nb, 1))\n"
        "done(wall=w, cpu=c)"
    ),
    "smooth_native": (
        "nb = neighbors()\n"
        "v = np.random.default_rng(0).random((len(local), 4), dtype=np.float32)\n"
        "s, w, c = timed(lambda: ops.smooth_rows(v, nb, 1, threads=threads))\n"
        "done(wall=w, cpu=c)"
    ),
    # the whole kNN + graph + eigen-feature smoothing part of segment(), before / after
    "stage_old": (
        NUMPY_SMOOTH +
        "def run():\n"
        "    nb, _ = ops.knn(local, k, threads=threads)\n"
        "    e = ops.symmetric_edges(np.ascontiguousarray(nb[:, :kg]), threads=threads)\n"
        "    g = ops.geometric_features(local, nb, threads=threads)\n"
        "    eig = np.stack([g.linearity, g.planarity, g.scattering, g.verticality], axis=1)\n"
        "    return e, _smooth(eig, nb, 1)\n"
        "r, w, c = timed(run)\n"
        "done(wall=w, cpu=c, edges=len(r[0]))"
    ),
    "stage_new": (
        "def run():\n"
        "    nb, e = ops.knn_graph(local, k, kg, threads=threads)\n"
        "    g = ops.geometric_features(local, nb, threads=threads)\n"
        "    eig = np.stack([g.linearity, g.planarity, g.scattering, g.verticality], axis=1)\n"
        "    return e, ops.smooth_rows(eig, nb, 1, threads=threads)\n"
        "r, w, c = timed(run)\n"
        "done(wall=w, cpu=c, edges=len(r[0]))"
    ),
    # stage_new with the fused knn_graph(..., features=True) (same results)
    "stage_fused": (
        "def run():\n"
        "    nb, e, g = ops.knn_graph(local, k, kg, threads=threads, features=True)\n"
        "    eig = np.stack([g.linearity, g.planarity, g.scattering, g.verticality], axis=1)\n"
        "    return e, ops.smooth_rows(eig, nb, 1, threads=threads)\n"
        "r, w, c = timed(run)\n"
        "done(wall=w, cpu=c, edges=len(r[0]))"
    ),
    "graph_features": (
        "r, w, c = timed(lambda: ops.knn_graph(local, k, kg, threads=threads, features=True))\n"
        "done(wall=w, cpu=c, edges=len(r[1]))"
    ),
    "ckdtree": (
        "from scipy.spatial import cKDTree\n"
        "r, w, c = timed(lambda: cKDTree(local).query(local, k + 1, workers=threads))\n"
        "done(wall=w, cpu=c)"
    ),
}


def make_data(points: int, path: str) -> None:
    code = (
        "import sys, numpy as np\n"
        "from overseg import synthetic, ops\n"
        "xyz = np.asarray(synthetic.generate_scene('urban', n_points=int(sys.argv[1]),"
        " seed=0).xyz)\n"
        "g = ops.voxelize(xyz, 0.1, threads=0)\n"
        "np.save(sys.argv[2], np.ascontiguousarray(g.means - np.asarray(g.origin),"
        " dtype=np.float32))\n"
    )
    subprocess.run([sys.executable, "-c", code, str(points), path], check=True, env=overseg_env())


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--data", default=None, help="cached .npy of float32 voxel centroids")
    ap.add_argument("--stages", default="knn,edges,features,smooth")
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--k-graph", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--pkg",
        default=None,
        help="folder holding the overseg package of another build to measure "
        "(default: the installed one, or this checkout's python/ with --source)",
    )
    use_overseg()
    args = ap.parse_args()
    data = args.data or f"/tmp/overseg_bench_knn_{args.points}.npy"
    if not os.path.exists(data):
        make_data(args.points, data)
    env = dict(os.environ, PYTHONPATH=args.pkg) if args.pkg else overseg_env()
    for st in args.stages.split(","):
        res = subprocess.run(
            [
                sys.executable,
                "-c",
                PRELUDE + STAGES[st],
                data,
                str(args.k),
                str(args.k_graph),
                str(args.threads),
            ],
            capture_output=True,
            text=True,
            env=env,
        )
        if res.returncode != 0:
            print(f"{st:14s} failed: {res.stderr.strip().splitlines()[-1:]}")
            continue
        r = json.loads(res.stdout.strip().splitlines()[-1])
        extra = {key: v for key, v in r.items() if key not in ("wall", "cpu", "rss_gb")}
        print(
            f"{st:14s} wall {r['wall']:7.2f} s  cpu {r['cpu']:7.2f} s  "
            f"peak RSS {r['rss_gb']:.2f} GB  {extra or ''}",
            flush=True,
        )


if __name__ == "__main__":
    main()
