"""``overseg evaluate``: OOA / BR / BP of oversegmentation methods at matched superpoint
counts on labelled scenes (:func:`overseg.evaluate.evaluate`)."""

from __future__ import annotations

import argparse

from .. import labelmaps, protocol
from ..evaluate import (
    DEFAULT_METHODS,
    METHODS,
    evaluate,
    plot_curves,
    render_figures,
    to_markdown,
    write_json,
)
from .argtypes import nonneg_float, nonneg_int, positive_float, positive_int
from .checks import write_whole
from .command import Command, Input, Output
from .preload import work_imports

__all__ = ["COMMAND", "targets_arg", "methods_arg"]


def targets_arg(text: str) -> list[int]:
    """``--n-superpoints``: comma-separated positive integers."""
    try:
        vals = [int(float(t)) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return vals


def methods_arg(text: str) -> list[str]:
    """``--methods``: comma-separated names of :data:`overseg.evaluate.METHODS`."""
    vals = [t.strip() for t in text.split(",") if t.strip()]
    bad = [v for v in vals if v not in METHODS]
    if bad or not vals:
        raise argparse.ArgumentTypeError(
            f"unknown method {bad[0] if bad else text!r} (choose from {', '.join(METHODS)})")
    return vals


def _add_arguments(p: argparse.ArgumentParser) -> None:
    grid, k, tol = protocol.DEFAULT_GRID, protocol.DEFAULT_K, protocol.COUNT_TOLERANCE
    p.add_argument("scenes", nargs="+", metavar="SCENE")
    p.add_argument("--methods", type=methods_arg, default=list(DEFAULT_METHODS),
                   help=f"comma-separated, from {', '.join(METHODS)} "
                   f"(default: {','.join(DEFAULT_METHODS)})")
    p.add_argument("--n-superpoints", type=targets_arg, default=[1050], metavar="N[,N...]",
                   help="target count(s); several give curves (default 1050)")
    p.add_argument("--label-field", default="classification",
                   help="per-point field with raw class codes, or 'labels' "
                   "(default classification)")
    p.add_argument("--label-map", default="asprs-default",
                   help=f"built-in ({', '.join(labelmaps.available())}) or a JSON mapping/file")
    p.add_argument("--grid", type=positive_float, default=grid,
                   help=f"evaluation voxel size in metres (default {grid:g})")
    p.add_argument("--k", type=positive_int, default=k,
                   help=f"neighbours of the evaluation graph (default {k})")
    p.add_argument("--tolerance", type=nonneg_float, default=tol,
                   help=f"accepted relative count deviation (default {tol:g})")
    p.add_argument("--model", default="default",
                   help="model of the 'overseg' method (default: bundled weights)")
    p.add_argument("--spg-backend", default="native", choices=["native", "cut-pursuit", "auto"],
                   help="l0 solver of the spg baseline (default native)")
    p.add_argument("--nested", action="store_true",
                   help="also run each overseg method once with all targets as nested levels "
                   "and report every level next to the separate runs (nesting cost table)")
    p.add_argument("--json", metavar="OUT", help="write all results as JSON")
    p.add_argument("--markdown", metavar="OUT", help="write the tables as markdown")
    p.add_argument("--curves", metavar="PNG",
                   help="draw BR/OOA/BP against the count (several targets)")
    p.add_argument("--figures", metavar="DIR",
                   help="write Figure-3 style BEV pictures + error maps per scene/method")
    p.add_argument("--threads", type=nonneg_int, default=0,
                   help="worker threads (0 = all cores)")
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines on stderr")


def _run(args) -> int:
    params = {"spg": {"backend": args.spg_backend}, "overseg": {"model": args.model}}
    result = evaluate(
        args.scenes, args.methods, args.n_superpoints, label_field=args.label_field,
        label_map=args.label_map, grid=args.grid, k=args.k, tolerance=args.tolerance,
        threads=args.threads, params=params, progress=not args.quiet,
        keep_superpoints=bool(args.figures), nested=args.nested,
    )
    md = to_markdown(result)
    print(md, end="")
    if args.json:
        write_json(result, args.json)
    if args.markdown:
        write_whole(args.markdown, lambda tmp: tmp.write_text(md, encoding="utf-8"))
    if args.curves:
        plot_curves(result, args.curves)
    if args.figures:
        render_figures(result, args.figures, threads=args.threads)
    return 0


def _inputs(args) -> list[Input]:
    return [Input("SCENE", s) for s in args.scenes if not s.startswith("synthetic:")]


def _outputs(args) -> list[Output]:
    outs = []
    if args.json:
        outs.append(Output("--json", args.json, kind="file"))
    if args.markdown:
        outs.append(Output("--markdown", args.markdown, kind="file"))
    if args.curves:
        outs.append(Output("--curves", args.curves, kind="png"))
    if args.figures:
        outs.append(Output("--figures", args.figures, kind="dir", make_parents=True,
                           overwrite_inputs=True))
    return outs


COMMAND = Command(
    name="evaluate",
    help="compare oversegmentation methods (OOA/BR/BP at matched superpoint counts)",
    description=(
        "Evaluate superpoint methods on labeled scenes with the protocol of overseg.protocol: "
        f"{protocol.DEFAULT_GRID:g} m voxel sampling (mean point, majority label), "
        f"k={protocol.DEFAULT_K} directed neighbour graph, tolerance 1, each method's knob "
        "bisected to the target count (+-5%%), micro-averaged OOA/BR/BP. Scenes: files, or "
        "synthetic:KIND[:N_POINTS[:SEED]]."
    ),
    add_arguments=_add_arguments,
    run=_run,
    inputs=_inputs,
    outputs=_outputs,
    imports=work_imports,
)
