"""Looking at a segmented cloud: ``overseg render`` (a bird's-eye-view PNG), ``overseg
colorize`` (superpoints as RGB in a copy of the cloud) and ``overseg view`` (one
self-contained HTML page with a WebGL view)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import io, labelmaps
from ..colorize import colorize
from ..render import render_figure
from ..view import DEFAULT_BUDGET, view_cloud
from .argtypes import nonneg_int, positive_float, positive_int
from .checks import save_png
from .command import Command, Input, Output
from .common import CliError, color_bits, labels_from, read_cloud, read_with_field
from .preload import work_imports

__all__ = ["RENDER", "COLORIZE", "VIEW"]

_LABELS_HELP = ("semantic label field ('classification' is mapped with the ASPRS default map), "
                "'auto' or 'none'")
_SEGMENTED_HELP = "segmented point cloud (e.g. the output of 'overseg segment')"


def _input(args) -> list[Input]:
    return [Input("IN", args.input)]


def _segmented_command(kind: str, **fields) -> Command:
    """A command that reads the segmented cloud IN and writes ``-o`` OUT, a ``kind`` output
    (see :class:`Output`); ``fields``: the rest of its :class:`Command`."""
    return Command(
        inputs=_input,
        outputs=lambda args: [Output("-o", args.output, kind=kind)],
        imports=work_imports,
        **fields,
    )


def _add_in_out(p: argparse.ArgumentParser, metavar: str, help: str) -> None:
    """IN, a segmented cloud, and ``-o/--output`` (required)."""
    p.add_argument("input", metavar="IN", help=_SEGMENTED_HELP)
    p.add_argument("-o", "--output", metavar=metavar, required=True, help=help)


def _add_field(p: argparse.ArgumentParser, more: str = "") -> None:
    """``--field``: the superpoint field of IN (``more``: the rest of its help)."""
    p.add_argument("--field", default="superpoint", metavar="FIELD",
                   help="field with superpoint ids (default 'superpoint')" + more)


def _add_threads(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=nonneg_int, default=0, metavar="T",
                   help="kernel threads (0 = all cores)")


# ------------------------------------------------------------------ render


def _add_render(p: argparse.ArgumentParser) -> None:
    _add_in_out(p, "OUT.png", "PNG to write")
    p.add_argument("--superpoints", default="superpoint", metavar="FIELD",
                   help="field with superpoint ids (default 'superpoint'; a level of a nested "
                   "run: superpoint_1, ...)")
    p.add_argument("--level", type=nonneg_int, default=None, metavar="L",
                   help="draw level L of a nested run (the field superpoint_L)")
    p.add_argument("--labels", default="auto", metavar="FIELD", help=_LABELS_HELP)
    p.add_argument("--pixel-size", type=positive_float, default=None, metavar="M",
                   help="metres per pixel (default: automatic)")
    p.add_argument("--no-boundaries", action="store_true",
                   help="do not draw superpoint boundaries")


def _run_render(args) -> int:
    cloud = read_cloud(args.input)
    if args.level is not None:
        args.superpoints = f"superpoint_{args.level}"
    if args.superpoints not in cloud.attributes:
        fields = ", ".join(sorted(cloud.attributes))
        raise CliError(f"--superpoints: {args.input} has no field {args.superpoints!r} "
                       f"(fields: {fields})")
    sp = np.asarray(cloud.attributes[args.superpoints]).astype(np.int64)
    labels = labels_from(cloud, args.labels)
    img = render_figure(cloud.xyz, sp, labels,
                        title=f"{Path(args.input).name}: {args.superpoints}",
                        pixel_size=args.pixel_size, boundaries=not args.no_boundaries)
    save_png(img, args.output)
    print(f"{args.output}: {img.shape[1]}x{img.shape[0]} pixels")
    return 0


RENDER = _segmented_command(
    "png",
    name="render",
    help="bird's-eye-view picture of a segmented point cloud",
    description="Write a top-down PNG of the superpoints of IN (random colours, boundaries "
    "dark) and, when labels exist, the error map of points whose label differs from their "
    "superpoint's majority (red).",
    add_arguments=_add_render,
    run=_run_render,
    threads=None,
)


# ------------------------------------------------------------------ colorize


def _add_colorize(p: argparse.ArgumentParser) -> None:
    _add_in_out(p, "OUT", "output file (format from the extension)")
    _add_field(p)
    _add_threads(p)


def _run_colorize(args) -> int:
    cloud = read_with_field(args.input, args.field, "--field")
    out = colorize(cloud, field=args.field, bits=color_bits(args.output), threads=args.threads)
    io.write(args.output, out)
    print(f"{len(out)} points, superpoints of {args.field!r} as RGB -> {args.output}")
    return 0


# KITTI .bin cannot hold the colours either: a cloud output that stores superpoints
COLORIZE = _segmented_command(
    "cloud",
    name="colorize",
    help="write superpoints as RGB colours into a copy of a cloud",
    description="Copy IN to OUT with the superpoints of FIELD as red/green/blue (one colour "
    "per superpoint, touching superpoints in different colours), so any viewer shows them. "
    "The input's colours are kept as orig_red/orig_green/orig_blue; LAS point formats "
    "without RGB are upgraded to the matching one with RGB.",
    add_arguments=_add_colorize,
    run=_run_colorize,
)


# ------------------------------------------------------------------ view


def _add_view(p: argparse.ArgumentParser) -> None:
    _add_in_out(p, "OUT.html", "HTML file to write")
    _add_field(p, "; FIELD_* fields are shown as further levels")
    p.add_argument("--labels", default="auto", metavar="FIELD", help=_LABELS_HELP)
    p.add_argument("--budget", type=positive_int, default=DEFAULT_BUDGET, metavar="N",
                   help=f"most points shown (default {DEFAULT_BUDGET})")
    _add_threads(p)


def _run_view(args) -> int:
    cloud = read_with_field(args.input, args.field, "--field")
    labels = labels_from(cloud, args.labels)
    source = args.labels
    if source == "auto":
        if getattr(cloud, "labels", None) is not None:
            source = None
        else:
            source = "classification" if "classification" in cloud.attributes else None
    names = labelmaps.get("asprs-default").class_names if source == "classification" else None
    out = view_cloud(cloud, args.output, field=args.field, labels=labels, label_names=names,
                     label_field=source or "", budget=args.budget, title=Path(args.input).name,
                     threads=args.threads)
    shown = min(len(cloud), args.budget)
    print(f"{args.output}: {shown} of {len(cloud)} points, {out.stat().st_size / 1e6:.1f} MB")
    return 0


VIEW = _segmented_command(
    "html",
    name="view",
    help="interactive 3D view (one self-contained HTML file)",
    description="Write OUT.html: a WebGL view of IN (subsampled to --budget points) coloured "
    "by superpoint, hierarchy level (FIELD_* fields), label or error map, with point size "
    "control, orbit/zoom and a click that shows the superpoint's id, size and majority "
    "label. The page works offline.",
    add_arguments=_add_view,
    run=_run_view,
)
