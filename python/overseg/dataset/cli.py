"""``overseg build-dataset`` and ``overseg show-sample`` (discovered by overseg.cli)."""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

import numpy as np

from .._argtypes import nonneg_float as _nonneg_float
from .._argtypes import positive_float as _positive_float
from .._argtypes import positive_int as _positive_int
from ..errors import InputError

__all__ = ["add_cli", "parse_scene_args", "render_sample", "colorize"]

SCENE_SUFFIXES = (".las", ".laz", ".ply", ".npz", ".npy", ".txt", ".xyz", ".csv")


def parse_scene_args(items) -> list:
    """Scene arguments: files, directories (their point cloud files, sorted) and
    ``synthetic:KIND[:N_POINTS[:SEED]]`` (a generated, labelled scene)."""
    scenes: list = []
    for item in items:
        s = str(item)
        if s.startswith("synthetic:"):
            parts = s.split(":")
            kind = parts[1] if len(parts) > 1 and parts[1] else "urban"
            try:
                n = int(float(parts[2])) if len(parts) > 2 else 200_000
                seed = int(parts[3]) if len(parts) > 3 else 0
            except ValueError:
                raise InputError(f"scene {s!r}: expected synthetic:KIND[:N_POINTS[:SEED]] with integer N_POINTS and SEED") from None
            from .. import synthetic

            cloud = synthetic.generate_scene(kind=kind, n_points=n, seed=seed)
            scenes.append((f"synthetic-{kind}-{n}-{seed}", cloud))
            continue
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in SCENE_SUFFIXES)
            if not found:
                raise InputError(f"scene {s!r}: directory holds no point cloud files ({', '.join(SCENE_SUFFIXES)})")
            scenes.extend(str(q) for q in found)
        else:
            scenes.append(s)
    return scenes


def _label_map_arg(text: str | None):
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


def _cmd_build(args) -> int:
    from .build import build_dataset

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    scenes = parse_scene_args(args.scenes)
    opts: dict = {}
    if args.teacher == "sam":
        if not args.sam_checkpoint:
            raise InputError("--teacher sam needs --sam-checkpoint PATH (a SAM checkpoint such as sam_vit_h_4b8939.pth)")
        opts = {"checkpoint": args.sam_checkpoint, "model_type": args.sam_model}
        if args.sam_device:
            opts["device"] = args.sam_device
        for name in ("points_per_side", "pred_iou_thresh", "stability_score_thresh", "crop_n_layers"):
            v = getattr(args, f"sam_{name}")
            if v is not None:
                opts[name] = v
        if args.sam_min_mask_region_area:
            opts["min_mask_region_area"] = args.sam_min_mask_region_area
    else:
        if args.segments_per_image is not None:
            opts["segments_per_image"] = args.segments_per_image
    man = build_dataset(
        scenes,
        args.output,
        teacher=args.teacher,
        teacher_options=opts,
        block_size=args.block_size,
        overlap=args.overlap,
        pixel_size=args.pixel_size,
        min_points=args.min_points,
        min_coverage=args.min_coverage,
        min_region=args.min_region,
        merge_radius=args.merge_radius,
        group_radius=args.group_radius,
        spacing_factor=args.spacing_factor,
        drop_small=not args.keep_small,
        unlabeled=args.unlabeled,
        labels=args.labels,
        label_map=_label_map_arg(args.label_map),
        val_fraction=args.val_fraction,
        workers=args.workers or 1,
        scheduler=args.scheduler,
        threads=args.threads,
        resume=not args.no_resume,
        progress=not args.quiet,
    )
    c = man["counts"]
    print(
        f"{c['scenes']} scenes -> {c['samples']} blocks, {c['points']} points, {c['regions']} regions "
        f"-> {args.output} (content hash {man.content_hash[:12]})"
    )
    for s in man.failed:
        print(f"overseg build-dataset: scene failed: {s['source']}: {s['error']}", file=sys.stderr)
    return 1 if man.failed else 0


# ---------------------------------------------------------------- show-sample


def colorize(ids: np.ndarray) -> np.ndarray:
    """Deterministic colour per id (uint8 RGB), black for -1."""
    ids = np.asarray(ids, dtype=np.int64)
    h = (ids.astype(np.uint64) * np.uint64(2654435761) + np.uint64(97)) & np.uint64(0xFFFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=-1).astype(np.uint8)
    rgb = (rgb // 2 + 96).astype(np.uint8)  # keep colours away from black
    rgb[ids < 0] = 0
    return rgb


def _region_image(coord: np.ndarray, region: np.ndarray, shape, pixel_size: float, size: float) -> np.ndarray:
    """Region id of the highest point of each pixel (-1 where empty)."""
    h, w = int(shape[0]), int(shape[1])
    col = np.floor(coord[:, 0] / pixel_size).astype(np.int64)
    row = np.floor((size - coord[:, 1]) / pixel_size).astype(np.int64)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    order = np.argsort(coord[:, 2], kind="stable")
    order = order[ok[order]]
    img = np.full(h * w, -1, dtype=np.int64)
    img[row[order] * w + col[order]] = region[order]
    img = img.reshape(h, w)
    empty = img < 0
    if empty.any() and not empty.all():  # for display: empty pixels take the nearest region (2 px)
        from scipy import ndimage

        dist, (ri, ci) = ndimage.distance_transform_edt(empty, return_indices=True)
        near = empty & (dist <= 2.0)
        img[near] = img[ri[near], ci[near]]
    return img


def render_sample(directory: str | os.PathLike, index: int, *, min_width: int = 360):
    """PIL image: BEV image | teacher masks | refined regions of sample ``index``."""
    from PIL import Image, ImageDraw

    from .store import DistillationDataset

    ds = DistillationDataset(directory, as_numpy=True, images=True)
    if not -len(ds) <= index < len(ds):
        raise InputError(f"INDEX: expected 0..{len(ds) - 1}, got {index}")
    s = ds.read(index)
    meta = ds.samples[index]
    bev = np.asarray(s["bev"])
    masks = np.asarray(s["mask2d"])
    size = float(ds.manifest["settings"]["block_size"])
    reg = _region_image(np.asarray(s["coord"]), np.asarray(s["region"]), bev.shape[:2], meta["pixel_size"], size)
    panels = [bev, colorize(masks), colorize(reg)]
    titles = [
        f"BEV {bev.shape[1]}x{bev.shape[0]} @ {meta['pixel_size']:.2f} m",
        f"teacher: {meta['n_masks']} masks",
        f"refined: {meta['n_regions']} regions",
    ]
    scale = max(1, int(np.ceil(min_width / max(1, bev.shape[1]))))
    ims = [Image.fromarray(p).resize((p.shape[1] * scale, p.shape[0] * scale), Image.NEAREST) for p in panels]
    pad, head = 8, 22
    w = sum(im.width for im in ims) + pad * (len(ims) + 1)
    h = max(im.height for im in ims) + head + pad + 18
    canvas = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    x = pad
    for im, title in zip(ims, titles):
        canvas.paste(im, (x, head))
        draw.text((x, 4), title, fill=(0, 0, 0))
        x += im.width + pad
    draw.text((pad, h - 16), f"sample {index}: {os.path.basename(meta['source'])} block {tuple(meta['block'])}, {meta['n_points']} points", fill=(0, 0, 0))
    ds.close()
    return canvas


def _cmd_show(args) -> int:
    img = render_sample(args.directory, args.index)
    out = Path(args.output)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    print(f"sample {args.index} -> {out}")
    return 0


def add_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "build-dataset",
        help="build a distillation dataset (BEV teacher masks lifted to 3D regions)",
        description="Cut labelled scenes into blocks, segment each block's bird's-eye-view image with a 2D "
        "teacher (offline classical segmenter or SAM), lift the masks to the points, refine them by "
        "ground-truth label and 3D connectivity, and store sharded samples with a manifest. "
        "Resumable: finished scenes are skipped. SCENES are files, directories or synthetic:KIND[:N[:SEED]].",
    )
    p.add_argument("scenes", nargs="+", metavar="SCENES", help="point cloud files, directories, or synthetic:KIND[:N_POINTS[:SEED]]")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="dataset directory")
    p.add_argument("--teacher", choices=("classical", "sam"), default="classical", help="2D teacher (default classical, offline)")
    p.add_argument("--sam-checkpoint", metavar="PATH", default=None, help="SAM / SAM 2 checkpoint file (for --teacher sam)")
    p.add_argument("--sam-model", default="vit_h", metavar="TYPE", help="vit_h (default), vit_l, vit_b, or a SAM 2 type such as sam2.1_hiera_l")
    p.add_argument("--sam-device", default=None, metavar="DEV", help="torch device for SAM (default cuda when available)")
    p.add_argument("--sam-points-per-side", dest="sam_points_per_side", type=_positive_int, default=None, metavar="N", help="SAM prompt grid: N x N points (default 32)")
    p.add_argument("--sam-pred-iou-thresh", dest="sam_pred_iou_thresh", type=float, default=None, metavar="T", help="SAM predicted-IoU threshold (default 0.88)")
    p.add_argument("--sam-stability-thresh", dest="sam_stability_score_thresh", type=float, default=None, metavar="T", help="SAM stability-score threshold (default 0.95)")
    p.add_argument("--sam-crop-layers", dest="sam_crop_n_layers", type=int, default=None, metavar="N", help="SAM crop layers (default 0)")
    p.add_argument("--sam-min-region-area", dest="sam_min_mask_region_area", type=int, default=0, metavar="PX", help="remove mask islands/holes under PX pixels (default 0)")
    p.add_argument("--segments-per-image", type=_positive_int, default=None, metavar="N", help="classical teacher: segments in a fully covered block image (default 150)")
    p.add_argument("--block-size", type=_positive_float, default=50.0, metavar="M", help="block side in metres (default 50)")
    p.add_argument("--overlap", type=_nonneg_float, default=0.0, metavar="M", help="block overlap in metres (default 0)")
    p.add_argument("--pixel-size", type=_positive_float, default=None, metavar="M", help="BEV pixel size (default: from density, 0.1-0.25 m)")
    p.add_argument("--min-points", type=int, default=1000, metavar="N", help="drop blocks with fewer points (default 1000)")
    p.add_argument("--min-coverage", type=float, default=0.1, metavar="F", help="drop blocks covering less than this share of their footprint (default 0.1)")
    p.add_argument("--min-region", type=_positive_int, default=20, metavar="N", help="merge refined regions smaller than N points (default 20)")
    p.add_argument("--group-radius", type=_nonneg_float, default=None, metavar="M", help="small same-label regions still left within M metres of each other are grouped into one (default: 1.5 x the spacing-raised merge radius, 0 = off)")
    p.add_argument("--merge-radius", type=_nonneg_float, default=2.0, metavar="M", help="small regions with no same-label neighbour join the nearest same-label region within M metres (default 2, 0 = off)")
    p.add_argument("--spacing-factor", type=_nonneg_float, default=3.0, metavar="F", help="refinement graph radius of at least F median point spacings (default 3, 0 = the fixed 1 m)")
    p.add_argument("--keep-small", action="store_true", help="keep regions still below --min-region after merging instead of marking them -1 (ignored by the loss)")
    p.add_argument("--unlabeled", choices=("propagate", "class"), default="propagate", help="unlabeled points follow their labelled neighbours (default) or form a class of their own")
    p.add_argument("--labels", default="classification", metavar="FIELD", help="field with the ground-truth class codes (default classification)")
    p.add_argument("--label-map", default=None, metavar="NAME|JSON", help="label map: a name of overseg.labelmaps, JSON text or file, or 'none' (default: asprs-default for LAS classification)")
    p.add_argument("--val-fraction", type=float, default=0.1, metavar="F", help="share of blocks in the validation split (default 0.1)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run scenes on a Dask scheduler (tcp://host:8786)")
    g.add_argument("--workers", type=_positive_int, default=None, metavar="N", help="run scenes on a local Dask cluster of N worker processes")
    p.add_argument("--threads", type=int, default=0, metavar="T", help="kernel threads per task (0 = all cores)")
    p.add_argument("--no-resume", action="store_true", help="rebuild from scratch instead of skipping finished scenes")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="store_true", help="log each scene")
    p.set_defaults(func=_cmd_build)

    q = subparsers.add_parser(
        "show-sample",
        help="draw a dataset sample: BEV image, teacher masks, refined regions",
        description="Draw sample INDEX of dataset DIR side by side: the BEV image the teacher saw, the teacher's masks "
        "and the refined 3D regions (seen from above), as a PNG.",
    )
    q.add_argument("directory", metavar="DIR")
    q.add_argument("index", type=int, metavar="INDEX")
    q.add_argument("-o", "--output", required=True, metavar="PNG")
    q.set_defaults(func=_cmd_show)
