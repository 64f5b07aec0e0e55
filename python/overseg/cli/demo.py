"""``overseg demo``: a labelled synthetic urban scene segmented and scored, offline."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from .. import io, labelmaps, protocol
from ..pipeline import segment
from ..render import render_figure
from ..view import write_view
from .argtypes import nonneg_int, positive_int
from .checks import check_model_arg, save_png, write_whole
from .command import Command, Output
from .common import (
    WarningLines,
    attributes_note,
    default_model,
    features_argument,
    features_from,
    model_arg,
    superpoint_metrics,
)
from .preload import work_imports

__all__ = ["COMMAND", "DEMO_FILES"]

#: the files ``overseg demo`` writes into its folder
DEMO_FILES = ("demo.laz", "demo.png", "metrics.json", "view.html")


def _add_arguments(p: argparse.ArgumentParser) -> None:
    model = default_model()
    p.add_argument("-o", "--output", metavar="DIR", default="demo_out",
                   help="output folder (default demo_out)")
    p.add_argument("--points", type=positive_int, default=300_000, metavar="N",
                   help="points in the scene (default 300000)")
    p.add_argument("--n-superpoints", type=positive_int, default=1000, metavar="N",
                   help="target number of superpoints (default 1000, as in the paper's "
                   "comparisons)")
    p.add_argument("--model", type=model_arg, default=model, metavar="PATH|none|default",
                   help="encoder: 'default' (bundled), a checkpoint or 'none' (geometric); "
                   f"default: {model or 'none'}")
    p.add_argument("--seed", type=nonneg_int, default=0, help="scene seed")
    features_argument(p, "scene fields segmented with, by the rule of overseg segment "
                      "--features (the scene has intensity): 'auto', names or 'none' (geometry "
                      "only)")
    p.add_argument("--threads", type=nonneg_int, default=0, metavar="T",
                   help="kernel threads (0 = all cores)")
    p.add_argument("--no-compare", dest="compare", action="store_false",
                   help="skip the second run in the other mode (geometric <-> bundled "
                   "encoder) that metrics.json compares")


def _check(args) -> None:
    check_model_arg(args.model)


def _outputs(args) -> list[Output]:
    return [Output("-o", args.output, kind="dir", files=DEMO_FILES, make_parents=True)]


def _protocol_text() -> str:
    return (f"one sample per {protocol.DEFAULT_GRID:g} m voxel, directed "
            f"k={protocol.DEFAULT_K} kNN edges, tolerance 1")


def _run(args) -> int:
    from .. import synthetic  # the scene generators: only the demo needs them

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=args.seed)
    t_gen = time.perf_counter() - t0
    features_from(cloud, args.features)  # a bad --features is a one-line error
    with WarningLines():
        det = segment(
            cloud,
            args.n_superpoints,
            model=args.model,
            attributes=args.features,
            threads=args.threads,
            progress=True,
            return_details=True,
        )
    ids = det.labels
    t_seg = det.timings["total"]
    io.write(out / "demo.laz", cloud, superpoints=ids)
    labels = np.asarray(cloud.labels, dtype=np.int64)
    other = _other_mode(cloud, labels, args, det.mode) if args.compare else None
    title = f"overseg demo: {len(cloud.xyz):,} points ({det.mode} mode)"
    save_png(render_figure(cloud.xyz, ids, labels, title=title, threads=args.threads),
             out / "demo.png")
    _view(out / "view.html", cloud, ids, labels, args.threads)
    metrics = superpoint_metrics(cloud.xyz, labels, ids, threads=args.threads)
    metrics.update(
        {
            "mode": det.mode,
            "voxel_size": det.voxel_size,
            "attributes": list(det.attributes),
            "segment_seconds": round(t_seg, 3),
            "generate_seconds": round(t_gen, 3),
            "timings": {k: round(v, 3) for k, v in det.timings.items()},
            "protocol": _protocol_text(),
        }
    )
    if other is not None:
        metrics["other_mode"] = other
    text = json.dumps(metrics, indent=2) + "\n"
    write_whole(out / "metrics.json", lambda tmp: tmp.write_text(text))
    print(
        f"{metrics['n_points']} points -> {metrics['n_superpoints']} superpoints ({det.mode}, "
        f"{attributes_note(det.attributes)}) "
        f"in {t_seg:.2f} s: OOA {metrics['ooa']:.2f}  BR {metrics['br']:.2f}  "
        f"BP {metrics['bp']:.2f}  -> {out}/demo.laz, demo.png, view.html, metrics.json"
    )
    if other is not None:
        print(f"  same scene, {other['mode']} mode: {other['n_superpoints']} superpoints in "
              f"{other['segment_seconds']:.2f} s: OOA {other['ooa']:.2f}  BR {other['br']:.2f}  "
              f"BP {other['bp']:.2f}")
    return 0


def _other_mode(cloud, labels, args, mode: str):
    """The demo scene segmented in the other mode (the bundled encoder when the main run was
    geometric, geometric mode otherwise), so metrics.json shows the measured choice of
    default. None when the bundled encoder cannot run here (no torch)."""
    if mode == "geometric":
        try:
            import torch  # noqa: F401
        except ImportError:
            return None
        model = "default"
    else:
        model = None
    with WarningLines():
        det = segment(cloud, args.n_superpoints, model=model, attributes=args.features,
                      threads=args.threads, return_details=True)
    m = superpoint_metrics(cloud.xyz, labels, det.labels, threads=args.threads)
    return {"mode": det.mode, "model": model, "n_superpoints": m["n_superpoints"],
            "ooa": m["ooa"], "br": m["br"], "bp": m["bp"],
            "segment_seconds": round(det.timings["total"], 3)}


def _view(path: Path, cloud, ids, labels, threads: int) -> None:
    write_view(path, cloud.xyz, {"superpoint": ids}, labels=labels,
               label_names=labelmaps.get("synthetic").class_names, label_field="class",
               title="overseg demo", threads=threads)


COMMAND = Command(
    name="demo",
    help="segment a synthetic urban scene and score it (offline)",
    description="Generate a labeled synthetic urban scan, segment it with the default model, "
    "write DIR/demo.laz (with a 'superpoint' field), DIR/demo.png, DIR/view.html (interactive "
    "3D view) and DIR/metrics.json (OOA/BR/BP).",
    add_arguments=_add_arguments,
    run=_run,
    check=_check,
    outputs=_outputs,
    imports=work_imports,
)
