"""Streamed tiled segmentation of a large LAZ file vs the in-memory path.

    python benchmarks/bench_tiles.py [--points 100000000] [--reference 10000000] [--workers 2]
                                     [--tile-size 200] [--keep DIR] [--no-append]

1. A synthetic urban scan (overseg.synthetic, 25 pulses/m^2) of ``--points`` points is
   generated in pieces of ``--reference`` points (adjacent squares, one seed each) and
   streamed into one LAZ file with ``io.LasWriter`` (never the whole cloud in memory); the
   first piece is also written alone as the reference file.
2. ``overseg segment REF.laz -o ref_out.laz --model none`` (the in-memory path: whole file
   read, segmented, written) and ``overseg segment BIG.laz -o OUTDIR --tile-size T
   --workers W --model none`` (streamed: scratch tiles, a spawned process pool, seam pass,
   chunked output) each run as a subprocess; a monitor samples the RSS of the command and
   of every child process every 0.2 s.

Reported: wall time, time per million points (and its ratio to the in-memory run), peak RSS
of the driver, of each worker, and the peak of their sum. A markdown section is appended
to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _bench_common import append_results, overseg_env, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DENSITY = 25.0  # pulses per m^2 of the urban generator


def write_scene(path: Path, ref_path: Path, n_total: int, piece: int) -> float:
    """Stream the pieces into ``path`` (and the first alone into ``ref_path``); seconds taken."""
    from overseg import io
    from overseg.synthetic import generate_scene

    t0 = time.perf_counter()
    n_pieces = math.ceil(n_total / piece)
    side = math.sqrt(piece / DENSITY)
    cols = math.ceil(math.sqrt(n_pieces))
    x0, y0 = 500000.0, 5000000.0
    writer = None
    done = 0
    try:
        for i in range(n_pieces):
            n = min(piece, n_total - done)
            cx, cy = x0 + (i % cols) * side, y0 + (i // cols) * side
            cloud = generate_scene("urban", n, seed=i, extent=(cx, cy, cx + side, cy + side))
            cloud.meta = {"format": "synthetic"}
            if writer is None:
                corners = np.array(
                    [
                        [x0, y0, cloud.xyz[:, 2].min() - 100.0],
                        [x0 + cols * side, y0 + cols * side, cloud.xyz[:, 2].max() + 200.0],
                    ]
                )
                template = io.PointCloud(corners, {k: v[:2] for k, v in cloud.attributes.items()},
                                         labels=cloud.labels[:2], meta=cloud.meta)
                writer = io.LasWriter(path, template, superpoints=False)
                io.write(ref_path, cloud)
            writer.write(cloud)
            done += n
            print(
                f"  piece {i + 1}/{n_pieces}: {done} points, {time.perf_counter() - t0:.0f} s",
                flush=True,
            )
            del cloud
        writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    return time.perf_counter() - t0


def io_chunks(path: Path):
    from overseg import io

    return io.iter_chunks(path, 5_000_000)


def run_monitored(cmd: list[str], env: dict) -> dict:
    """Run ``cmd``; wall time, its exit code and the peak RSS of it and of each child (bytes)."""
    import psutil

    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    peaks: dict[int, int] = {}
    total_peak = [0]
    stop = threading.Event()

    def sample() -> None:
        p = psutil.Process(proc.pid)
        while not stop.is_set():
            try:
                procs = [p] + p.children(recursive=True)
            except psutil.Error:
                break
            total = 0
            for q in procs:
                try:
                    rss = q.memory_info().rss
                except psutil.Error:
                    continue
                peaks[q.pid] = max(peaks.get(q.pid, 0), rss)
                total += rss
            total_peak[0] = max(total_peak[0], total)
            stop.wait(0.2)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, _ = proc.communicate()
    stop.set()
    th.join()
    wall = time.perf_counter() - t0
    driver = peaks.pop(proc.pid, 0)
    # the pool's resource tracker and other helpers stay tiny; workers are the big children
    workers = sorted((v for v in peaks.values() if v > 200 << 20), reverse=True)
    return {
        "wall": wall,
        "rc": proc.returncode,
        "out": out,
        "driver": driver,
        "workers": workers,
        "total": total_peak[0],
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=100_000_000)
    ap.add_argument("--reference", type=int, default=10_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tile-size", type=float, default=200.0)
    ap.add_argument(
        "--keep", default=None, help="folder for the files (kept); default a temporary folder"
    )
    ap.add_argument(
        "--levels",
        default=None,
        metavar="N1,N2,...",
        help="also a streamed run with nested levels and --graph (pass 3), next to the plain one",
    )
    ap.add_argument("--no-append", action="store_true")
    use_overseg()
    args = ap.parse_args()
    env = overseg_env(dict(os.environ, OMP_NUM_THREADS="1"))

    work = (
        Path(args.keep)
        if args.keep
        else Path(tempfile.mkdtemp(prefix="bench_tiles_", dir=os.environ.get("TMPDIR", "/tmp")))
    )
    work.mkdir(parents=True, exist_ok=True)
    big, ref = work / "big.laz", work / "ref.laz"
    try:
        if not big.exists():
            gen = write_scene(big, ref, args.points, args.reference)
            print(
                f"generated {args.points} points in {gen:.0f} s ({big.stat().st_size / 1e9:.2f} GB "
                "LAZ)",
                flush=True,
            )
        py = sys.executable

        def segment(src: Path, out: Path, *options: str) -> dict:
            """``overseg segment SRC -o OUT --model none OPTIONS -q``, monitored."""
            argv = [py, "-m", "overseg", "segment", str(src), "-o", str(out), "--model", "none"]
            return run_monitored([*argv, *options, "-q"], env)

        in_mem = segment(ref, work / "ref_out.laz")
        print(in_mem["out"], flush=True)
        shutil.rmtree(work / "out", ignore_errors=True)
        tiled_options = ["--tile-size", f"{args.tile_size:g}", "--workers", str(args.workers)]
        tiled = segment(big, work / "out", *tiled_options)
        print(tiled["out"], flush=True)
        nested = None
        if args.levels:
            shutil.rmtree(work / "out_levels", ignore_errors=True)
            nested = segment(
                big, work / "out_levels", *tiled_options, "--n-superpoints", args.levels,
                "--graph", str(work / "graph.npz"),
            )
            print(nested["out"], flush=True)
            if nested["rc"]:
                print("the nested run failed", file=sys.stderr)
                return 1
            n_lv = sum(len(c) for c in io_chunks(work / "out_levels" / "big.laz"))
            assert n_lv == args.points, (n_lv, args.points)
        if in_mem["rc"] or tiled["rc"]:
            print("a run failed", file=sys.stderr)
            return 1
        n_out = sum(len(c) for c in io_chunks(work / "out" / "big.laz"))
        assert n_out == args.points, (n_out, args.points)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)

    gib = 1 << 30
    per_ref = in_mem["wall"] / (args.reference / 1e6)
    per_big = tiled["wall"] / (args.points / 1e6)
    rows = [
        "| run | points | wall (s) | s per M points | ratio | driver peak RSS (GiB) | worker peaks "
        "(GiB) | sum peak (GiB) |",
        "|---|---|---|---|---|---|---|---|",
        f"| in-memory `overseg segment` | {args.reference / 1e6:g}M | {in_mem['wall']:.1f} | "
        f"{per_ref:.2f} | 1.00 | "
        f"{in_mem['driver'] / gib:.2f} | - | {in_mem['total'] / gib:.2f} |",
        f"| streamed, {args.workers} workers, {args.tile_size:g} m tiles | {args.points / 1e6:g}M "
        f"| {tiled['wall']:.1f} | "
        f"{per_big:.2f} | {per_big / per_ref:.2f} | {tiled['driver'] / gib:.2f} | "
        f"{', '.join(f'{w / gib:.2f}' for w in tiled['workers'])} | {tiled['total'] / gib:.2f} |",
    ]
    if nested is not None:
        per_lv = nested["wall"] / (args.points / 1e6)
        rows.append(
            f"| streamed + levels {args.levels} + graph | {args.points / 1e6:g}M | "
            f"{nested['wall']:.1f} | "
            f"{per_lv:.2f} | {per_lv / per_ref:.2f} | {nested['driver'] / gib:.2f} | "
            f"{', '.join(f'{w / gib:.2f}' for w in nested['workers'])} | "
            f"{nested['total'] / gib:.2f} |"
        )
    table = "\n".join(rows)
    print(table)
    if not args.no_append:
        append_results(
            f"Streamed tiles: {args.points / 1e6:g}M-point LAZ",
            f"python benchmarks/bench_tiles.py --points {args.points} --reference {args.reference} "
            f"--workers {args.workers} --tile-size {args.tile_size:g}"
            + (f" --levels {args.levels}" if args.levels else ""),
            "Geometric mode, features auto (intensity), seam pass on, LAZ in and out; every output "
            "point "
            "counted.",
            table,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
