"""cluster_superpoints on the graph overseg.segment builds: exact greedy vs coarsening.

    PYTHONPATH=python python benchmarks/bench_cluster.py [--graph /tmp/cl_graph.npz]
        [--n-points 10000000] [--coarsen 0 2 4 8] [--threads 2]

The graph (voxel kNN edges, geometric descriptors, voxel counts, target count) is what
``overseg.segment(points, model=None)`` passes to ``ops.cluster_superpoints`` on a synthetic
urban scan; it is captured once (a few minutes for 10M points) and cached as an .npz. Every
configuration then runs in its own subprocess: wall and process CPU seconds of the call,
peak RSS of the process and its rise over the loaded inputs, the superpoint count, and the
Ward energy (within-superpoint weighted squared error of the features) relative to the
exact greedy's (the baseline build's when given). ``--core`` runs an alternative _core build
(a directory holding overseg/_core*.so), e.g. the previous commit's, for a same-run baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _bench_common import overseg_env, use_overseg  # noqa: E402


def capture_graph(path: Path, n_points: int, threads: int) -> None:
    import overseg
    from overseg import ops, synthetic

    pc = synthetic.generate_scene("urban", n_points=n_points, seed=0)

    def capture(edges, features, **kw):
        np.savez(
            path,
            edges=np.asarray(edges, dtype=np.int64),
            features=np.asarray(features),
            weights=np.asarray(kw["weights"], dtype=np.float64),
            n_superpoints=np.int64(kw.get("n_superpoints") or 0),
        )
        return np.zeros(len(features), np.int64)

    real = ops.cluster_superpoints
    ops.cluster_superpoints = capture
    try:
        overseg.segment(pc, model=None, threads=threads)
    finally:
        ops.cluster_superpoints = real


def child(args: argparse.Namespace) -> None:
    import resource

    from overseg import ops

    g = np.load(args.graph)
    feats, weights = g["features"], g["weights"]
    if args.int32:  # cached once as .npy, so that the int64 array never counts in the peak RSS
        p32 = Path(str(args.graph) + ".e32.npy")
        if not p32.exists():
            np.save(p32, g["edges"].astype(np.int32))
        edges = np.load(p32)
    else:
        edges = g["edges"]
    target = int(args.target or g["n_superpoints"])
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0, c0 = time.perf_counter(), time.process_time()
    kw = {} if args.child_coarsen is None else {"coarsen": args.child_coarsen}
    lab = ops.cluster_superpoints(
        edges, feats, weights=weights, n_superpoints=target, threads=args.threads, **kw
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    np.save(args.labels, lab)
    print(
        json.dumps(
            dict(
                wall=wall,
                cpu=cpu,
                rss_mb=rss1 / 1024,
                rss_rise_mb=(rss1 - rss0) / 1024,
                count=int(lab.max() + 1),
            )
        )
    )


def ward_energy(lab: np.ndarray, feats: np.ndarray, w: np.ndarray) -> float:
    s = int(lab.max()) + 1
    mass = np.bincount(lab, w, s)
    e = 0.0
    for j in range(feats.shape[1]):
        f = feats[:, j].astype(np.float64)
        mu = np.bincount(lab, w * f, s) / mass
        e += float((w * (f - mu[lab]) ** 2).sum())
    return e


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--graph", default="/tmp/cl_graph.npz")
    ap.add_argument("--n-points", type=int, default=10_000_000)
    ap.add_argument("--coarsen", type=float, nargs="+", default=[0, 2, 4, 8])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--target", type=int, default=0, help="superpoint count (default: what segment() asked for)"
    )
    ap.add_argument(
        "--core", default=None, help="directory with overseg/_core*.so to use instead (baseline)"
    )
    ap.add_argument(
        "--base-coarsen",
        type=float,
        default=None,
        help="coarsen of the --core baseline run (default exact)",
    )
    ap.add_argument(
        "--int32", action="store_true", help="pass the edges as int32 (E, 2) (baseline: int64)"
    )
    ap.add_argument(
        "--exact-energy",
        type=float,
        default=None,
        help="Ward energy of the exact greedy (skips no run)",
    )
    ap.add_argument("--child-coarsen", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--labels", default=None, help=argparse.SUPPRESS)
    if "--child-coarsen" not in sys.argv:
        use_overseg()
    args = ap.parse_args()
    if args.labels:
        child(args)
        return
    graph = Path(args.graph)
    if not graph.exists():
        t = time.perf_counter()
        capture_graph(graph, args.n_points, args.threads)
        print(f"captured {graph} in {time.perf_counter() - t:.0f} s", flush=True)
    g = np.load(graph)
    print(
        f"graph: {len(g['features'])} nodes, {len(g['edges'])} edges, {g['features'].shape[1]} "
        "features, "
        f"target {int(args.target or g['n_superpoints'])}, threads {args.threads}",
        flush=True,
    )
    bc = args.base_coarsen
    runs = [(f"base c={bc:g}" if bc else "base exact", bc, args.core)] if args.core else []
    runs += [(f"coarsen={c:g}" if c else "exact", c, None) for c in args.coarsen]
    energies = {}
    for name, c, core in runs:
        labels = f"/tmp/bench_cluster_{os.getpid()}.npy"
        env = overseg_env()
        env["PYTHONPATH"] = os.pathsep.join(p for p in (core, env.get("PYTHONPATH")) if p)
        cmd = [
            sys.executable,
            __file__,
            "--graph",
            str(graph),
            "--threads",
            str(args.threads),
            "--labels",
            labels,
            "--target",
            str(args.target),
        ]
        if c is not None:
            cmd += ["--child-coarsen", str(c)]
        if args.int32 and core is None:
            cmd += ["--int32"]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if out.returncode:
            print(name, "failed:", out.stderr[-2000:], flush=True)
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        lab = np.load(labels)
        os.unlink(labels)
        energies[name] = ward_energy(lab, g["features"], g["weights"])
        ref = args.exact_energy or energies.get("base exact", energies.get("exact"))
        rel = f"{energies[name] / ref:.4f}" if ref else "-"
        print(
            f"{name:>12}: wall {r['wall']:7.2f} s  cpu {r['cpu']:7.2f} s  peak RSS "
            f"{r['rss_mb']:6.0f} MB "
            f"(+{r['rss_rise_mb']:5.0f} MB over inputs)  count {r['count']}  Ward energy "
            f"{energies[name]:.6g}"
            f" / exact's {rel}",
            flush=True,
        )


if __name__ == "__main__":
    main()
