"""Nested levels of a tiled run (pass 3, one global agglomeration) against the untiled nested run.

    python benchmarks/bench_tiled_hierarchy.py [--points 300000] [--tile-size 50] \\
        [--levels 6000,1500,300]

One synthetic urban scene (overseg.synthetic, geometric mode, serial scheduler, one thread):
OOA / BR / BP (overseg.protocol) of every level for ``segment(xyz, levels)`` and
``segment_tiles(xyz, levels)``, and the wall time of ``segment_tiles`` with one count, with
the levels, and with the levels plus the superpoint graphs (``return_graphs=True``). A
markdown section is appended to benchmarks/RESULTS.md unless ``--no-append``.
"""

from __future__ import annotations

import argparse
import sys
import time

from _bench_common import append_results, use_overseg


def main() -> None:
    use_overseg()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=300_000)
    ap.add_argument("--tile-size", type=float, default=50.0)
    ap.add_argument("--halo", type=float, default=5.0)
    ap.add_argument("--levels", default="6000,1500,300")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    from overseg import segment, synthetic
    from overseg.protocol import evaluate_partition, sample
    from overseg.tiles import segment_tiles

    counts = [int(c) for c in args.levels.split(",")]
    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=1)
    kw = {
        "tile_size": args.tile_size,
        "halo": args.halo,
        "model": None,
        "scheduler": "serial",
        "threads": 1,
    }
    times = {}
    t = time.perf_counter()
    segment_tiles(cloud.xyz, counts[0], **kw)
    times["one count"] = time.perf_counter() - t
    t = time.perf_counter()
    tiled = segment_tiles(cloud.xyz, counts, **kw)
    times["levels"] = time.perf_counter() - t
    t = time.perf_counter()
    segment_tiles(cloud.xyz, counts, return_graphs=True, graph_labels=cloud.labels, **kw)
    times["levels + graphs"] = time.perf_counter() - t
    untiled = segment(cloud.xyz, counts, model=None, threads=1)
    s = sample(cloud.xyz, cloud.labels)
    rows = [
        "| level | asked | untiled S | untiled OOA / BR / BP | tiled S | tiled OOA / BR / BP |",
        "|---|---|---|---|---|---|",
    ]
    for lvl, c in enumerate(counts):
        u = evaluate_partition(cloud.xyz, cloud.labels, untiled[lvl], sampled=s)
        r = evaluate_partition(cloud.xyz, cloud.labels, tiled[lvl], sampled=s)
        rows.append(
            f"| {lvl} | {c} | {u['n_superpoints']} | {u['ooa']:.1f} / {u['br']:.1f} / "
            f"{u['bp']:.1f} | "
            f"{r['n_superpoints']} | {r['ooa']:.1f} / {r['br']:.1f} / {r['bp']:.1f} |"
        )
    rows.append("")
    rows.append("segment_tiles wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
    table = "\n".join(rows)
    print(table)
    if not args.no_append:
        append_results(
            "bench_tiled_hierarchy: global nested levels of a tiled run",
            " ".join(["python benchmarks/bench_tiled_hierarchy.py", *sys.argv[1:]]),
            f"Synthetic urban scene, {args.points} points, {args.tile_size:g} m tiles, "
            f"{args.halo:g} m halo, geometric "
            "mode, serial, 1 thread; shared 2-core VM (another job running).",
            table,
        )


if __name__ == "__main__":
    main()
