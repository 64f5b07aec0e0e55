"""Benchmark of learned-mode segmentation: ``overseg.segment(points, model=...)``.

    python benchmarks/bench_model.py [--points 10000000] [--threads 2] [--model default] \\
        [--repeat 3] [--no-append]
    # a real file:
    python benchmarks/bench_model.py --scene ../shared/data/more/lidarhd_semis_0299_6802.laz
    # model-card comparison:
    python benchmarks/bench_model.py --card [--split test] [--model PATH]

Speed mode: an urban synthetic scan (overseg.synthetic, UTM-like offsets; or the file given
with ``--scene``) is saved to a temporary .npy; for ``model=MODEL`` and then for geometric
mode (``model=None``, the reference, same run) a fresh subprocess loads it and runs
``segment(xyz, model=..., threads=T, return_details=True)``, so its peak RSS
(``ru_maxrss``) belongs to the pipeline (it includes the input array). With ``--repeat N``
the two alternate N times and the run of median wall time of each is reported; every stage
shows geometric mode's time next to it, and the table ends with the ratio learned /
geometric (wall and CPU; target :data:`RATIO_TARGET`). The time of the
encoder alone (``overseg.model.embed`` on the voxel centroids) is reported from the stage
timings ("embed") and, separately, by wrapping ``overseg.model.embed`` in the child
(wall and CPU time, peak RSS before and after it). With ``--points`` below 10M the 10M figure
is extrapolated linearly and the section says so.

Card mode: the model-card numbers. The held-back files of ``--split`` (``val``: used to
choose the epoch and the embedding weight; ``test``: reported only; never in the training
set) are evaluated with the protocol of :mod:`overseg.evaluate` (0.05 m voxel sampling, k=20
directed graph, tolerance 1, ~1050 superpoints per file reached by bisecting each method's
count, micro-averaged) for ``model=MODEL`` and ``model=None`` (geometric mode).

Each run appends a markdown section (machine, date, command, table) to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from _bench_common import child as _child
from _bench_common import cpu_model, print_and_append, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SHARED = Path(os.environ.get("OVERSEG_SHARED_DATA", REPO.parent / "shared" / "data"))
#: held-back files of the bundled model (whole files, never in its training set)
HELD_OUT = {
    "val": (
        "ign_lidarhd/pdaltools__test_data_77055_627760_LA93_IGN69.laz",
        "ahn/ahn_2397_9705.laz",
        "lastools/house.laz",
    ),
    "test": (
        "more/pyfor_forest.laz",
        "more/lidarhd_semis_0299_6802.laz",
        "more/lidR_topography.laz",
        "more/lidarprod_870000_6618000.laz",
    ),
}

#: issue 22 item 5: the learned mode costs at most this multiple of geometric mode's time
RATIO_TARGET = 1.3

CHILD = r"""
import json, resource, sys, time
import numpy as np
import torch
import overseg.model as model_mod
from overseg import segment
xyz = np.load(sys.argv[1])
threads = int(sys.argv[2]); model = None if sys.argv[3] == "none" else sys.argv[3]
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rss0 = rss()
emb = {}
_embed = model_mod.embed
def timed_embed(*a, **kw):  # the encoder alone, inside segment's "embed" stage
    emb["rss_before_kb"] = rss()
    t, c = time.perf_counter(), time.process_time()
    out = _embed(*a, **kw)
    emb.update(wall=time.perf_counter() - t, cpu=time.process_time() - c, rss_after_kb=rss(),
               n=len(a[1]))
    return out
model_mod.embed = timed_embed
t, c = time.perf_counter(), time.process_time()
det = segment(xyz, model=model, threads=threads, return_details=True)
wall, cpu = time.perf_counter() - t, time.process_time() - c
print(json.dumps({"wall": wall, "cpu": cpu, "timings": det.timings, "cpu_timings": det.cpu_timings,
                  "embed": emb, "mode": det.mode, "n_superpoints": det.n_superpoints,
                  "n_voxels": int(len(det.voxel_counts)), "voxel_size": det.voxel_size,
                  "rss_input_kb": rss0, "peak_rss_kb": rss(),
                  "torch_threads": torch.get_num_threads()}))
"""


def _median_run(runs: list) -> dict:
    """The run of median wall time (the lower middle one of an even count)."""
    return sorted(runs, key=lambda r: r["wall"])[(len(runs) - 1) // 2]


def _machine() -> str:
    cpu = cpu_model(platform.processor() or "unknown CPU")
    try:
        load = os.getloadavg()[0]
        load_s = f", load average {load:.1f} at start (shared machine)"
    except OSError:
        load_s = ""
    return (
        f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}{load_s}"
    )


def _append(text: str, no_append: bool) -> None:
    print_and_append(text, no_append)


def speed(args, argv) -> int:
    import numpy as np
    from overseg import synthetic

    if args.scene:
        from overseg import io

        cloud = io.read(args.scene)
        scene_desc = f"file {os.path.basename(args.scene)}"
    else:
        cloud = synthetic.generate_scene(
            "urban", n_points=args.points, seed=args.seed, utm_offset=True
        )
        scene_desc = f"overseg.synthetic urban (seed {args.seed}, UTM offsets)"
    xy = np.asarray(cloud.xyz[:, :2], dtype=np.float64)
    footprint = float(np.prod(xy.max(0) - xy.min(0))) if len(xy) else 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.npy")
        np.save(path, np.ascontiguousarray(cloud.xyz, dtype=np.float64))
        n = len(cloud.xyz)
        del cloud
        # learned and geometric runs alternate (--repeat), so load changes on a shared
        # machine hit both; each reported run is the one of median wall time
        runs, refs = [], []
        for _ in range(max(1, args.repeat)):
            runs.append(_child(CHILD, path, str(args.threads), args.model))
            if args.model != "none":
                refs.append(_child(CHILD, path, str(args.threads), "none"))
        res = _median_run(runs)
        ref = _median_run(refs) if refs else None
    tm = res["timings"]
    ctm = res.get("cpu_timings", {})
    emb = res.get("embed") or {}
    scale = 10_000_000 / n
    gib = res["peak_rss_kb"] / 2**20
    extrap = n < 10_000_000
    rows = []
    rtm = ref["timings"] if ref is not None else {}
    rctm = ref.get("cpu_timings", {}) if ref is not None else {}
    for k, v in tm.items():
        if k == "total":
            continue
        same = f" (geometric {rtm[k]:.2f} / {rctm.get(k, float('nan')):.2f})" if k in rtm else ""
        rows.append((k, f"{v:.2f} / {ctm.get(k, float('nan')):.2f}{same}"))
        if k == "embed" and emb:
            rows.append(("- of which overseg.model.embed", f"{emb['wall']:.2f} / {emb['cpu']:.2f}"))
            rows.append(("- of which the rest (loading the model)",
                         f"{v - emb['wall']:.2f} / {ctm.get(k, float('nan')) - emb['cpu']:.2f}"))
    rows.append(("**total**", f"**{res['wall']:.2f} / {res.get('cpu', float('nan')):.2f}**"))
    rows.append(("peak RSS (GiB, incl. input array)", f"{gib:.2f}"))
    rows.append(
        (
            "microseconds per point / per voxel (wall)",
            f"{1e6 * res['wall'] / max(n, 1):.2f} / "
            f"{1e6 * res['wall'] / max(res['n_voxels'], 1):.2f}",
        )
    )
    if ref is not None:
        rows.append(
            (
                f"geometric mode (model=None, voxel {ref['voxel_size']:g} m, {ref['n_voxels']:,} "
                "voxels), same run: total",
                f"{ref['wall']:.2f} / {ref.get('cpu', float('nan')):.2f}",
            )
        )
        rows.append(("geometric mode peak RSS (GiB)", f"{ref['peak_rss_kb'] / 2**20:.2f}"))
        rows.append(
            (
                f"**learned / geometric** (target <= {RATIO_TARGET}; medians of {len(runs)})",
                f"**{res['wall'] / ref['wall']:.2f} / {res['cpu'] / ref['cpu']:.2f}**",
            )
        )
        rows.append(
            (
                "geometric mode microseconds per point / per voxel (wall)",
                f"{1e6 * ref['wall'] / max(n, 1):.2f} / "
                f"{1e6 * ref['wall'] / max(ref['n_voxels'], 1):.2f}",
            )
        )
    if emb:
        rows.append(("peak RSS before / after embed (GiB)",
                     f"{emb['rss_before_kb'] / 2**20:.2f} / {emb['rss_after_kb'] / 2**20:.2f}"))
    cmd = "python benchmarks/bench_model.py " + " ".join(argv if argv is not None else sys.argv[1:])
    est = res["wall"] * scale
    lines = [
        "",
        f"## bench_model: overseg.segment(model={args.model!r}), {n / 1e6:g}M points, "
        f"threads={args.threads}",
        "",
        f"- date: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {_machine()}",
        f"- command: `{cmd.strip()}`",
        f"- scene: {scene_desc}, {n:,} points over a {footprint / 1e6:.3g} km2 footprint; segment "
        f"voxel {res.get('voxel_size', 0.1):g} m -> "
        f"{res['n_voxels']:,} voxels, {res['n_superpoints']:,} superpoints, mode {res['mode']}",
        "- a PTv3 encoder runs in the 'embed' stage (overseg.model.embed, tiled); the hybrid "
        "encoder's averaging rounds 1-2 in 'descriptors' (next to the geometric columns), its "
        "third round, inputs and MLP block by block in 'embed'",
    ]
    if extrap and not args.scene:
        lines.append(
            f"- 10M points NOT measured: linear extrapolation x{scale:.1f} gives ~{est:.0f} s "
            f"(target <= 30 s -> {'met' if est <= 30 else 'NOT met'}); RSS grows roughly linearly "
            "too"
        )
    elif not args.scene:
        lines.append(
            "- targets (10M points, 2 cores): <= 30 s -> "
            f"{'met' if res['wall'] <= 30 else 'NOT met'}; "
            f"peak RSS <= 4 GB (3.73 GiB) -> {'met' if gib <= 3.73 else 'NOT met'}"
        )
    if emb:
        lines.append(
            f"- embed: {emb['n']:,} voxel centroids, {emb['wall']:.1f} s wall / {emb['cpu']:.1f} s "
            "CPU "
            f"(~{emb['wall'] * scale:.0f} s at 10M points if linear)"
        )
    lines += ["", "| stage | wall / CPU seconds |", "|---|---|"] + [
        f"| {a} | {b} |" for a, b in rows
    ]
    _append("\n".join(lines) + "\n", args.no_append)
    return 0


def card(args, argv) -> int:
    from overseg.evaluate import evaluate

    held = HELD_OUT[args.split]
    scenes = [str(SHARED / f) for f in held]
    missing = [s for s in scenes if not os.path.exists(s)]
    if missing:
        raise SystemExit(f"held-out files not found: {missing}")
    t = time.perf_counter()
    res = evaluate(
        scenes,
        methods=["overseg", "overseg-geometric"],
        n_superpoints=args.n_superpoints,
        threads=args.threads,
        params={"overseg": {"model": args.model}},
    )
    wall = time.perf_counter() - t
    cmd = "python benchmarks/bench_model.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "",
        f"## bench_model --card: learned (model='{args.model}') vs geometric on the held-back "
        f"{args.split.upper()} files",
        "",
        f"- date: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {_machine()}",
        f"- command: `{cmd.strip()}` ({wall:.0f} s)",
        f"- files: {', '.join(held)}; protocol of overseg.evaluate (0.05 m sampling, k=20 directed "
        "graph, "
        f"tolerance 1, target {args.n_superpoints} superpoints per file, micro-averaged)",
        "",
        "| method | OOA | BR | BP | mean superpoints |",
        "|---|---|---|---|---|",
    ]
    summary = {}
    for row in res["summary"]:
        summary[row["method"]] = row
        lines.append(f"| {row['method']} | {row['ooa']:.2f} | {row['br']:.2f} | {row['bp']:.2f} | "
                     f"{row.get('mean_superpoints', row.get('superpoints', float('nan'))):.0f} |")
    lines += ["", "| file | method | OOA | BR | BP | superpoints |", "|---|---|---|---|---|---|"]
    for row in res["results"]:
        lines.append(
            f"| {os.path.basename(str(row['scene']))} | {row['method']} | {row['ooa']:.2f} | "
            f"{row['br']:.2f} | {row['bp']:.2f} | {row.get('n_superpoints', row.get('count', ''))} "
            "|"
        )
    _append("\n".join(lines) + "\n", args.no_append)
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "summary": res["summary"],
                    "results": [
                        {k: v for k, v in r.items() if k != "superpoints"} for r in res["results"]
                    ],
                },
                indent=1,
                default=str,
            )
        )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--model", default="default", help="'default', a checkpoint path, or 'none'")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="speed mode: alternate this many learned and geometric runs, report the medians",
    )
    ap.add_argument(
        "--scene",
        default=None,
        help="speed mode: time this point cloud file instead of a synthetic scan",
    )
    ap.add_argument("--card", action="store_true", help="held-back comparison for the model card")
    ap.add_argument(
        "--split", default="val", choices=sorted(HELD_OUT), help="card mode: which held-back files"
    )
    ap.add_argument("--n-superpoints", type=int, default=1050)
    ap.add_argument("--json", default=None, help="card mode: also write the results here")
    ap.add_argument(
        "--no-append", action="store_true", help="print only, do not append to RESULTS.md"
    )
    use_overseg(argv)
    args = ap.parse_args(argv)
    return card(args, argv) if args.card else speed(args, argv)


if __name__ == "__main__":
    sys.exit(main())
