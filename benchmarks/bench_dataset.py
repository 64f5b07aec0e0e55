"""Benchmark of distillation dataset construction (classical teacher) on a synthetic scan.

    python benchmarks/bench_dataset.py [--points 10000000] [--workers 2] [--tiles 4] [--no-append]

One urban synthetic scene of ``--points`` points (overseg.synthetic, UTM-like offsets) is
generated and cut into ``--tiles`` square tiles, the way airborne scans are delivered: the
builder runs one task per scene, so tiles are what lets several Dask workers share one scan.
The tiles (PointCloud objects, shipped to the workers) go to ``build_dataset(tiles,
workers=W)`` on a Dask LocalCluster (``--workers 1`` runs serially in-process). Measured:

* wall time of the build and blocks per second (50 m blocks written),
* peak RSS: the largest resident set of the driver and of any worker (sampled every 0.2 s
  with psutil over the process tree), and the largest sum over the tree.

A markdown section (machine, date, command, table) is appended to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bench_common import use_overseg  # noqa: E402


class TreeRss:
    """Samples the RSS of this process and its children in a background thread."""

    def __init__(self, interval: float = 0.2):
        import psutil

        self.proc = psutil.Process()
        self.interval = interval
        self.peak_driver = 0
        self.peak_child = 0
        self.peak_total = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil

        while not self._stop.is_set():
            try:
                d = self.proc.memory_info().rss
                kids = []
                for c in self.proc.children(recursive=True):
                    try:
                        kids.append(c.memory_info().rss)
                    except psutil.Error:
                        pass
                self.peak_driver = max(self.peak_driver, d)
                self.peak_child = max([self.peak_child] + kids)
                self.peak_total = max(self.peak_total, d + sum(kids))
            except psutil.Error:
                pass
            self._stop.wait(self.interval)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def make_tiles(n_points: int, tiles: int, seed: int):
    from overseg import synthetic
    from overseg.io import PointCloud

    cloud = synthetic.generate_scene(kind="urban", n_points=n_points, seed=seed, utm_offset=True)
    side = int(round(np.sqrt(tiles)))
    if side * side != tiles:
        raise SystemExit(f"--tiles must be a square number, got {tiles}")
    xy = cloud.xyz[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    step = (hi - lo) / side
    ij = np.minimum(((xy - lo) / step).astype(int), side - 1)
    tile_id = ij[:, 1] * side + ij[:, 0]
    out = []
    for t in range(tiles):
        sel = np.flatnonzero(tile_id == t)
        tile = PointCloud(
            cloud.xyz[sel],
            {"intensity": cloud.attributes["intensity"][sel]},
            labels=cloud.labels[sel],
            meta={"format": "synthetic"},
        )
        out.append((f"tile_{t:02d}", tile))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tiles", type=int, default=4)
    ap.add_argument("--block-size", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-append", action="store_true")
    use_overseg(argv)
    args = ap.parse_args(argv)

    from overseg.dataset import build_dataset

    with tempfile.TemporaryDirectory(prefix="bench_dataset_") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        scenes = make_tiles(args.points, args.tiles, args.seed)
        t_gen = time.perf_counter() - t0
        load0 = os.getloadavg()[0]
        with TreeRss() as rss:
            t1 = time.perf_counter()
            man = build_dataset(
                scenes, tmp / "ds", block_size=args.block_size, workers=args.workers, progress=False
            )
            wall = time.perf_counter() - t1
        load1 = os.getloadavg()[0]
        c = man["counts"]
        blocks = c["samples"]
        size_mb = sum(f.stat().st_size for f in (tmp / "ds" / "shards").glob("*.npz")) / 2**20
        res = {
            "points": args.points,
            "tiles": args.tiles,
            "workers": args.workers,
            "blocks": blocks,
            "points_in_blocks": c["points"],
            "regions": c["regions"],
            "masks": c["masks"],
            "failed": len(man.failed),
            "wall": wall,
            "blocks_per_s": blocks / wall if wall > 0 else float("nan"),
            "points_per_s": c["points"] / wall if wall > 0 else float("nan"),
            "peak_driver_mb": rss.peak_driver / 2**20,
            "peak_worker_mb": rss.peak_child / 2**20,
            "peak_total_mb": rss.peak_total / 2**20,
            "dataset_mb": size_mb,
            "gen_s": t_gen,
            "loadavg_start": load0,
            "loadavg_end": load1,
        }
    for k, v in res.items():
        print(f"{k:18s} {v:.3f}" if isinstance(v, float) else f"{k:18s} {v}")
    if not args.no_append:
        append(res, argv)
    return 0


def append(res: dict, argv) -> None:
    import psutil

    cmd = "python benchmarks/bench_dataset.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cpu = platform.processor() or platform.machine()
    lines = [
        "",
        f"## Dataset construction (classical teacher) — {now}",
        "",
        f"Machine: {os.cpu_count()} cores ({cpu}), {psutil.virtual_memory().total / 2**30:.0f} GiB "
        "RAM, "
        f"Python {platform.python_version()}. Command: `{cmd.strip()}`.",
        f"Synthetic urban scene of {res['points']:,} points cut into {res['tiles']} tiles (one "
        "Dask task per tile, "
        f"{res['workers']} worker processes), 50 m blocks, classical teacher (ops.cluster_grid), "
        f"kNN k=10 r=1 m refinement. 1-min load average {res['loadavg_start']:.1f} at the start, "
        f"{res['loadavg_end']:.1f} at the end (other jobs on the machine slow every number down).",
        "",
        "| blocks | points in blocks | regions | wall s | blocks/s | Mpoints/s | peak RSS driver "
        "MB | peak RSS worker MB | peak RSS total MB | dataset MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {res['blocks']} | {res['points_in_blocks']:,} | {res['regions']:,} | {res['wall']:.1f} "
        f"| {res['blocks_per_s']:.2f} | "
        f"{res['points_per_s'] / 1e6:.3f} | {res['peak_driver_mb']:.0f} | "
        f"{res['peak_worker_mb']:.0f} | {res['peak_total_mb']:.0f} | {res['dataset_mb']:.0f} |",
        "",
    ]
    with open(HERE / "RESULTS.md", "a", encoding="utf-8") as f:
        f.write("\n".join(lines))
    print(f"appended to {HERE / 'RESULTS.md'}")


if __name__ == "__main__":
    sys.exit(main())
