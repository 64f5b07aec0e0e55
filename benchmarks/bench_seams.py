"""Seams of tiled segmentation: tiled (with and without the seam pass) vs untiled.

    python benchmarks/bench_seams.py [--synthetic 20000000] [--threads 2] [--no-append]

Scenes:

* ``ign6``: the six contiguous 50 m IGN LiDAR HD tiles of ../shared/data/ign_lidarhd as one
  scan (406k points), at 1050 superpoints per file (6300), cut into 50 m tiles (the files'
  own borders) and 25 m tiles.
* ``synthetic``: an urban scene of overseg.synthetic (``--synthetic`` points, 0 to skip) at
  its default superpoint count, cut into 100 m tiles.

For each: OOA / BR / BP (overseg.protocol: 0.05 m sampling, k=20, tolerance 1) of the
untiled run, the tiled run with the seam pass (default) and without it (``stitch=False``),
the superpoint count, and the share of superpoints whose points lie in more than one tile
(untiled: how often the scene's own superpoints cross the tile lines; the seam pass should
get close to it; without it the share is 0 by construction). Geometric mode, halo 5 m,
serial tiles with ``--threads`` kernel threads (the partition does not depend on the
executor). A markdown section is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from _bench_common import append_results, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SHARED = Path(os.environ.get("OVERSEG_SHARED_DATA", REPO.parent / "shared" / "data"))


def crossing_share(xyz: np.ndarray, labels: np.ndarray, tile_size: float) -> float:
    t = np.floor(xyz[:, :2] / tile_size).astype(np.int64)
    key = t[:, 1] * (1 << 32) + (t[:, 0] - t[:, 0].min())
    s = int(labels.max()) + 1
    lo = np.full(s, np.iinfo(np.int64).max)
    hi = np.full(s, np.iinfo(np.int64).min)
    np.minimum.at(lo, labels, key)
    np.maximum.at(hi, labels, key)
    return 100.0 * float((lo != hi).mean())


def blocks_of(xyz, max_points=3_000_000, block=250.0, offset=37.0):
    """Point ids of square blocks (``block`` m, lines offset from the tile lines) when the cloud
    is over ``max_points``, else one block of every point."""
    if len(xyz) <= max_points:
        return [np.arange(len(xyz))]
    key = np.floor((xyz[:, :2] - offset) / block).astype(np.int64)
    k = key[:, 1] * (1 << 32) + (key[:, 0] - key[:, 0].min())
    order = np.argsort(k, kind="stable")
    cuts = np.flatnonzero(np.r_[True, k[order][1:] != k[order][:-1], True])
    return [np.sort(order[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]


def evaluate_all(xyz, labels, partitions, threads):
    """OOA/BR/BP of every partition. Large clouds are scored block by block (sampled once per
    block for all partitions) and the raw counts summed (protocol.combine): the evaluation
    graph then lacks the edges that cross a block line, the same for every partition, and
    memory stays bounded."""
    from overseg import protocol

    per = [[] for _ in partitions]
    for idx in blocks_of(xyz):
        s = protocol.sample(xyz[idx], labels[idx], threads=threads)
        for i, sp in enumerate(partitions):
            per[i].append(
                protocol.evaluate_partition(
                    xyz[idx], labels[idx], sp[idx], sampled=s, threads=threads
                )
            )
        del s
    out = []
    for sp, rows in zip(partitions, per):
        m = protocol.combine(rows)
        m["n_superpoints"] = int(len(np.unique(sp)))
        out.append(m)
    return out


def measure(name, xyz, labels, target, tile_sizes, threads, rows):
    from overseg import choose_voxel_size, segment
    from overseg.tiles import segment_tiles

    voxel = choose_voxel_size(xyz, model=None)
    t = time.perf_counter()
    untiled = segment(xyz, target, model=None, threads=threads).astype(np.int32)
    wall_u = time.perf_counter() - t
    runs = []
    for ts in tile_sizes:
        # the tile edge snapped to the voxel grid, as the tiler does
        ts = max(1, round(ts / voxel)) * voxel
        runs.append(("untiled", ts, untiled, wall_u))
        for stitch in (True, False):
            t = time.perf_counter()
            tiled = segment_tiles(
                xyz,
                target,
                tile_size=ts,
                halo=5.0,
                scheduler="serial",
                threads=threads,
                model=None,
                stitch=stitch,
                voxel_size=voxel,
            ).astype(np.int32)
            runs.append(
                (
                    "tiled + seam pass" if stitch else "tiled, no seam pass",
                    ts,
                    tiled,
                    time.perf_counter() - t,
                )
            )
            print(name, runs[-1][0], f"{ts:.4g} m: {runs[-1][3]:.1f} s", flush=True)
    t = time.perf_counter()
    scores = evaluate_all(xyz, labels, [r[2] for r in runs], threads)
    print(f"{name}: evaluated in {time.perf_counter() - t:.1f} s", flush=True)
    for (run, ts, sp, wall), m in zip(runs, scores):
        rows.append((name, run, ts, m, crossing_share(xyz, sp, ts), wall))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--synthetic", type=int, default=20_000_000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-shared", action="store_true", help="skip the IGN scan")
    ap.add_argument("--no-append", action="store_true")
    use_overseg()
    args = ap.parse_args()
    from overseg import io, labelmaps
    from overseg.synthetic import generate_scene

    rows: list = []
    ign = sorted((SHARED / "ign_lidarhd").glob("pdaltools__test_data_*.laz"))
    if args.no_shared:
        pass
    elif len(ign) == 6:
        clouds = [io.read(p) for p in ign]
        xyz = np.concatenate([c.xyz for c in clouds])
        lm = labelmaps.get("asprs-default")
        labels = np.concatenate([lm.apply(c.attributes["classification"]) for c in clouds])
        measure("ign6 (406k points)", xyz, labels, 1050 * 6, (50.0, 25.0), args.threads, rows)
    else:
        print(f"skipping the IGN scan: {SHARED / 'ign_lidarhd'} has not the six tiles")
    if args.synthetic:
        t = time.perf_counter()
        cloud = generate_scene("urban", args.synthetic, seed=0, utm_offset=True)
        print(
            f"synthetic scene of {args.synthetic} points in {time.perf_counter() - t:.1f} s",
            flush=True,
        )
        measure(
            f"synthetic urban ({args.synthetic / 1e6:g}M points)",
            cloud.xyz,
            cloud.labels,
            None,
            (100.0,),
            args.threads,
            rows,
        )
        del cloud

    key = {"ooa": "OOA", "br": "BR", "bp": "BP"}
    lines = [
        "| scene | run | tile (m) | OOA | BR | BP | superpoints | in > 1 tile (%) | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, run, ts, m, cross, wall in rows:
        vals = " | ".join(f"{m[k]:.2f}" for k in key)
        lines.append(
            f"| {name} | {run} | {ts:.4g} | {vals} | {m['n_superpoints']} | {cross:.1f} | "
            f"{wall:.1f} |"
        )
    table = "\n".join(lines)
    print(table)
    if not args.no_append:
        append_results(
            "Tiled vs untiled: seams",
            f"python benchmarks/bench_seams.py --synthetic {args.synthetic} --threads "
            f"{args.threads}",
            "Geometric mode, halo 5 m, serial tiles; protocol 0.05 m / k=20 / tolerance 1.",
            table,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
