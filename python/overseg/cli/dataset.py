"""``overseg build-dataset`` (a distillation dataset from labelled scenes) and ``overseg
show-sample`` (one of its samples drawn as a PNG)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from .argtypes import nonneg_float, nonneg_int, positive_float, positive_int
from .checks import check_scheduler, check_scheduler_answers, save_png
from .command import Command, Input, Output
from .preload import learned_imports

__all__ = ["BUILD_DATASET", "SHOW_SAMPLE", "label_map_arg"]


def label_map_arg(text: str | None):
    """``--label-map``: 'auto' when not given, None for 'none', parsed JSON text, or the
    name / file path as given."""
    if text is None:
        return "auto"
    t = text.strip()
    if t.lower() in ("none", "identity-raw"):
        return None
    if t.startswith("{"):
        try:
            obj = json.loads(t)
        except json.JSONDecodeError as exc:
            raise InputError(f"--label-map: invalid JSON ({exc})") from None
        return obj
    return t


# ---------------------------------------------------------------- build-dataset


def _sam_options(args) -> dict:
    if not args.sam_checkpoint:
        raise InputError("--teacher sam needs --sam-checkpoint PATH (a SAM checkpoint such as "
                         "sam_vit_h_4b8939.pth)")
    opts = {"checkpoint": args.sam_checkpoint, "model_type": args.sam_model}
    if args.sam_device:
        opts["device"] = args.sam_device
    for name in ("points_per_side", "pred_iou_thresh", "stability_score_thresh",
                 "crop_n_layers"):
        v = getattr(args, f"sam_{name}")
        if v is not None:
            opts[name] = v
    if args.sam_min_mask_region_area:
        opts["min_mask_region_area"] = args.sam_min_mask_region_area
    return opts


# the build-dataset options that build_dataset takes as they are, under the same names
_BUILD_AS_GIVEN = (
    "block_size", "overlap", "pixel_size", "min_points", "min_coverage", "min_region",
    "merge_radius", "group_radius", "spacing_factor", "unlabeled", "labels", "val_fraction",
    "scheduler", "threads",
)  # fmt: skip


def _run_build(args) -> int:
    # overseg.dataset imports scipy (a second at start-up): only its two commands need it
    from ..dataset import build_dataset
    from ..dataset.scenes import parse_scene_args

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    scenes = parse_scene_args(args.scenes)
    opts: dict = {}
    if args.teacher == "sam":
        opts = _sam_options(args)
    elif args.segments_per_image is not None:
        opts["segments_per_image"] = args.segments_per_image
    man = build_dataset(
        scenes,
        args.output,
        teacher=args.teacher,
        teacher_options=opts,
        **{name: getattr(args, name) for name in _BUILD_AS_GIVEN},
        drop_small=not args.keep_small,
        label_map=label_map_arg(args.label_map),
        workers=args.workers or 1,
        resume=not args.no_resume,
        progress=not args.quiet,
    )
    c = man["counts"]
    print(
        f"{c['scenes']} scenes -> {c['samples']} blocks, {c['points']} points, "
        f"{c['regions']} regions -> {args.output} (content hash {man.content_hash[:12]})"
    )
    for s in man.failed:
        print(f"overseg build-dataset: scene failed: {s['source']}: {s['error']}",
              file=sys.stderr)
    return 1 if man.failed else 0


def _add_sam(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sam-checkpoint", metavar="PATH", default=None,
                   help="SAM / SAM 2 checkpoint file (for --teacher sam)")
    p.add_argument("--sam-model", default="vit_h", metavar="TYPE",
                   help="vit_h (default), vit_l, vit_b, or a SAM 2 type such as sam2.1_hiera_l")
    p.add_argument("--sam-device", default=None, metavar="DEV",
                   help="torch device for SAM (default cuda when available)")
    p.add_argument("--sam-points-per-side", dest="sam_points_per_side", type=positive_int,
                   default=None, metavar="N", help="SAM prompt grid: N x N points (default 32)")
    p.add_argument("--sam-pred-iou-thresh", dest="sam_pred_iou_thresh", type=float,
                   default=None, metavar="T", help="SAM predicted-IoU threshold (default 0.88)")
    p.add_argument("--sam-stability-thresh", dest="sam_stability_score_thresh", type=float,
                   default=None, metavar="T",
                   help="SAM stability-score threshold (default 0.95)")
    p.add_argument("--sam-crop-layers", dest="sam_crop_n_layers", type=int, default=None,
                   metavar="N", help="SAM crop layers (default 0)")
    p.add_argument("--sam-min-region-area", dest="sam_min_mask_region_area", type=int,
                   default=0, metavar="PX",
                   help="remove mask islands/holes under PX pixels (default 0)")


def _add_build(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenes", nargs="+", metavar="SCENES",
                   help="point cloud files, directories, or synthetic:KIND[:N_POINTS[:SEED]]")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="dataset directory")
    p.add_argument("--teacher", choices=("classical", "sam"), default="classical",
                   help="2D teacher (default classical, offline)")
    _add_sam(p)
    p.add_argument("--segments-per-image", type=positive_int, default=None, metavar="N",
                   help="classical teacher: segments in a fully covered block image "
                   "(default 150)")
    p.add_argument("--block-size", type=positive_float, default=50.0, metavar="M",
                   help="block side in metres (default 50)")
    p.add_argument("--overlap", type=nonneg_float, default=0.0, metavar="M",
                   help="block overlap in metres (default 0)")
    p.add_argument("--pixel-size", type=positive_float, default=None, metavar="M",
                   help="BEV pixel size (default: from density, 0.1-0.25 m)")
    p.add_argument("--min-points", type=int, default=1000, metavar="N",
                   help="drop blocks with fewer points (default 1000)")
    p.add_argument("--min-coverage", type=float, default=0.1, metavar="F",
                   help="drop blocks covering less than this share of their footprint "
                   "(default 0.1)")
    p.add_argument("--min-region", type=positive_int, default=20, metavar="N",
                   help="merge refined regions smaller than N points (default 20)")
    p.add_argument("--group-radius", type=nonneg_float, default=None, metavar="M",
                   help="small same-label regions still left within M metres of each other "
                   "are grouped into one (default: 1.5 x the spacing-raised merge radius, "
                   "0 = off)")
    p.add_argument("--merge-radius", type=nonneg_float, default=2.0, metavar="M",
                   help="small regions with no same-label neighbour join the nearest "
                   "same-label region within M metres (default 2, 0 = off)")
    p.add_argument("--spacing-factor", type=nonneg_float, default=3.0, metavar="F",
                   help="refinement graph radius of at least F median point spacings "
                   "(default 3, 0 = the fixed 1 m)")
    p.add_argument("--keep-small", action="store_true",
                   help="keep regions still below --min-region after merging instead of "
                   "marking them -1 (ignored by the loss)")
    p.add_argument("--unlabeled", choices=("propagate", "class"), default="propagate",
                   help="unlabeled points follow their labelled neighbours (default) or form "
                   "a class of their own")
    p.add_argument("--labels", default="classification", metavar="FIELD",
                   help="field with the ground-truth class codes (default classification)")
    p.add_argument("--label-map", default=None, metavar="NAME|JSON",
                   help="label map: a name of overseg.labelmaps, JSON text or file, or 'none' "
                   "(default: asprs-default for LAS classification)")
    p.add_argument("--val-fraction", type=float, default=0.1, metavar="F",
                   help="share of blocks in the validation split (default 0.1)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run scenes on a Dask scheduler (tcp://host:8786)")
    g.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="run scenes on a local Dask cluster of N worker processes")
    p.add_argument("--threads", type=nonneg_int, default=0, metavar="T",
                   help="kernel threads per task (0 = all cores)")
    p.add_argument("--no-resume", action="store_true",
                   help="rebuild from scratch instead of skipping finished scenes")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="store_true", help="log each scene")


def _check_build(args) -> None:
    if args.teacher == "sam":
        _sam_options(args)
    check_scheduler(args.scheduler)
    check_scheduler_answers(args.scheduler)


def _scene_inputs(args) -> list[Input]:
    # build_dataset checks every scene before any work, with its own message
    return [Input("SCENES", s, kind="any") for s in args.scenes
            if not str(s).startswith("synthetic:")]


def _dataset_output(args) -> list[Output]:
    # a dataset folder may sit next to its scenes: no input collision check
    return [Output("-o", args.output, kind="dir", make_parents=True, overwrite_inputs=True)]


BUILD_DATASET = Command(
    name="build-dataset",
    help="build a distillation dataset (BEV teacher masks lifted to 3D regions)",
    description="Cut labelled scenes into blocks, segment each block's bird's-eye-view image "
    "with a 2D teacher (offline classical segmenter or SAM), lift the masks to the points, "
    "refine them by ground-truth label and 3D connectivity, and store sharded samples with a "
    "manifest. Resumable: finished scenes are skipped. SCENES are files, directories or "
    "synthetic:KIND[:N[:SEED]].",
    add_arguments=_add_build,
    run=_run_build,
    check=_check_build,
    inputs=_scene_inputs,
    outputs=_dataset_output,
    imports=learned_imports,
)


# ---------------------------------------------------------------- show-sample


def _add_show(p: argparse.ArgumentParser) -> None:
    p.add_argument("directory", metavar="DIR")
    p.add_argument("index", type=int, metavar="INDEX")
    p.add_argument("-o", "--output", required=True, metavar="PNG")


def _run_show(args) -> int:
    from ..dataset.preview import render_sample

    img = render_sample(args.directory, args.index)
    out = Path(args.output)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    save_png(np.asarray(img.convert("RGB")), out)
    print(f"sample {args.index} -> {out}")
    return 0


SHOW_SAMPLE = Command(
    name="show-sample",
    help="draw a dataset sample: BEV image, teacher masks, refined regions",
    description="Draw sample INDEX of dataset DIR side by side: the BEV image the teacher "
    "saw, the teacher's masks and the refined 3D regions (seen from above), as a PNG.",
    add_arguments=_add_show,
    run=_run_show,
    inputs=lambda args: [Input("DIR", args.directory, kind="dir")],
    outputs=lambda args: [Output("-o", args.output, kind="png", make_parents=True)],
    threads=None,
)
