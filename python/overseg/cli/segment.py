"""``overseg segment``: one file in memory, tiled, or LAS/LAZ files streamed into a folder."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import io
from ..colorize import colorize
from ..errors import InputError
from ..graph import graphs_from_details, save_graphs
from ..io.cloud import SUPERPOINT_FIELDS
from ..pipeline import choose_voxel_size, segment
from ..render import render_figure
from ..validation import count_tolerance
from .argtypes import nonneg_int, positive_float, positive_int
from .checks import check_model_arg, check_scheduler, check_scheduler_answers, save_png
from .command import Command, Input, Output
from .common import (
    CliError,
    WarningLines,
    attributes_note,
    color_bits,
    default_model,
    features_argument,
    features_from,
    labels_from,
    model_arg,
    read_cloud,
    warn_line,
)
from .preload import work_imports
from .signals import EXIT_USAGE

__all__ = ["COMMAND", "level_counts", "is_streamed"]

_LAS_SUFFIXES = (".las", ".laz")


def level_counts(text: str) -> int | list[int]:
    """--n-superpoints: one positive integer, or a comma-separated strictly decreasing list."""
    parts = [t.strip() for t in text.split(",")]
    if len(parts) == 1:
        return positive_int(text)
    counts = [positive_int(t) for t in parts]
    if any(b >= a for a, b in zip(counts, counts[1:])):
        raise argparse.ArgumentTypeError(
            "expected strictly decreasing counts, finest first (e.g. 20000,4000,1000), "
            f"got {text!r}"
        )
    return counts


def _add_arguments(p: argparse.ArgumentParser) -> None:
    model = default_model()
    p.add_argument("input", metavar="IN", nargs="+",
                   help="input point cloud (.las .laz .ply .npy .npz .txt .xyz .csv), or "
                   "LAS/LAZ files, folders or globs of adjacent tiles (quote a glob; an "
                   "existing file is never a pattern: a[1].laz is that file when it exists, "
                   "and a glob only when it does not)")
    p.add_argument("-o", "--output", metavar="OUT", required=True,
                   help="output file (format from the extension), or a folder for several "
                   "LAS/LAZ inputs (then not named like a point cloud file)")
    p.add_argument("--n-superpoints", type=level_counts, default=None, metavar="N[,N...]",
                   help="target number of superpoints (+-10%%); default: one per ~2 m x 2 m of "
                   "surface. Several strictly decreasing counts (e.g. 20000,4000,1000) give "
                   "nested levels from one run, written as superpoint_0, superpoint_1, ... "
                   "('superpoint' = the finest)")
    p.add_argument("--graph", metavar="OUT.npz", default=None,
                   help="also write the superpoint graph of every level "
                   "(overseg.graph.load_graphs reads it)")
    p.add_argument("--voxel-size", type=positive_float, default=None, metavar="S",
                   help="voxel size in metres (default: from the point density, 0.1-0.3 m, in "
                   "geometric mode and with the bundled hybrid encoder; a PTv3-family "
                   "checkpoint's own grid)")
    p.add_argument("--model", type=model_arg, default=model, metavar="PATH|none|default",
                   help="learned encoder checkpoint, 'default' (bundled) or 'none' (geometric "
                   f"features); default: {model or 'none'}")
    features_argument(p, "per-point fields segmented with, normalised per scan (as "
                      "overseg.segment(PointCloud, attributes=...)): comma-separated names, "
                      "'auto' (intensity, colour, NIR, returns when present) or 'none' (geometry "
                      "only); tiled and streamed runs fit the normalisation once on the whole "
                      "scan")
    p.add_argument("--threads", type=nonneg_int, default=0, metavar="T",
                   help="kernel threads (0 = all cores)")
    p.add_argument("--picture", metavar="OUT.png", default=None,
                   help="also write a bird's-eye-view picture")
    p.add_argument("--tile-size", type=positive_float, default=None, metavar="M",
                   help="segment in square tiles of M metres (scale-out)")
    p.add_argument("--halo", type=positive_float, default=5.0, metavar="M",
                   help="halo around each tile in metres (default 5)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --tile-size: 'processes' (default), 'serial', 'dask' "
                   "(LocalCluster) or a Dask scheduler address")
    p.add_argument("--workers", type=positive_int, default=None, metavar="W",
                   help="with --tile-size: pool / LocalCluster size")
    p.add_argument("--overwrite", action="store_true",
                   help="allow OUT to be IN: the input is replaced when the run succeeds")
    p.add_argument("--colorize", action="store_true",
                   help="also write the superpoints as RGB colours (originals kept as "
                   "orig_red/orig_green/orig_blue), for viewers without scalar fields")
    p.add_argument("--no-seams", dest="seams", action="store_false",
                   help="with --tile-size: skip the pass that re-clusters the tile borders "
                   "(superpoints stop at them)")
    p.add_argument("--fresh", action="store_true",
                   help="streamed runs: ignore the finished tiles of an earlier run in "
                   "OUT/.overseg-state")
    p.add_argument("--wait", action="store_true",
                   help="streamed runs: when another run is writing into OUT, wait for it to "
                   "finish (then resume from its finished tiles) instead of stopping")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def is_pattern(name: str) -> bool:
    """``name`` is a glob pattern: it has ``*``, ``?`` or ``[`` and names no existing path
    (an existing file called ``a[1].laz`` is that file)."""
    return any(ch in name for ch in "*?[") and not os.path.lexists(name)


def is_streamed(args) -> bool:
    """LAS/LAZ inputs tiled, several inputs, a folder or a glob: the streamed files path."""
    if len(args.input) > 1:
        return True
    one = args.input[0]
    if os.path.isdir(one) or is_pattern(one):
        return True
    return args.tile_size is not None and Path(one).suffix.lower() in _LAS_SUFFIXES


def _expand(args) -> list[Path]:
    # overseg.tiles (process pools, Dask glue) is imported only by the runs that use it
    from ..tiles import expand_inputs

    return expand_inputs(args.input)


def _check(args) -> None:
    """Option combinations of ``segment``, before any path is looked at."""
    if (not args.seams and args.tile_size is None) or (args.fresh and not is_streamed(args)):
        raise CliError("--no-seams needs --tile-size; --fresh needs a streamed LAS/LAZ run")
    if args.wait and not is_streamed(args):
        raise CliError("--wait needs a streamed LAS/LAZ run (--tile-size, several inputs, "
                       "a folder or a glob)")
    if args.tile_size is None and (args.scheduler is not None or args.workers is not None):
        raise CliError("--scheduler/--workers need --tile-size")
    if is_streamed(args):
        if args.picture is not None:
            raise CliError(
                "--picture is not available for streamed (tiled LAS/LAZ, folder) inputs"
            )
        if args.colorize:
            raise CliError(
                "--colorize needs one untiled input (streamed tiles write the superpoint "
                "fields only)"
            )
    check_scheduler(args.scheduler)
    check_model_arg(args.model)
    check_scheduler_answers(args.scheduler)  # last: it may wait for a connect


def _inputs(args) -> list[Input]:
    if not is_streamed(args):
        return [Input("IN", args.input[0])]
    paths = _expand(args)
    if not paths:
        raise CliError(f"IN: no LAS/LAZ files match {' '.join(args.input)}")
    return [Input("IN", str(q), kind="any") for q in paths]


def _named_like_a_cloud(path: Path) -> bool:
    try:
        io.detect_format(path, head=b"")
    except InputError:
        return False
    return True


def _outputs(args) -> list[Output]:
    outs = []
    if is_streamed(args):
        n_inputs = len(_expand(args))
        out = Path(args.output)
        if n_inputs == 1 and out.suffix.lower() in _LAS_SUFFIXES:
            outs.append(Output("-o", args.output, overwrite_inputs=args.overwrite))
        else:
            if n_inputs > 1 and not out.is_dir() and _named_like_a_cloud(out):
                raise CliError(
                    f"-o: {out}: {n_inputs} inputs are written into a folder (one output "
                    f"per input), and {out.name} is named like a point cloud file; name a "
                    "folder without a point cloud extension"
                )
            outs.append(Output("-o", args.output, kind="dir",
                               overwrite_inputs=args.overwrite))
    else:
        outs.append(Output("-o", args.output, overwrite_inputs=args.overwrite))
        if args.picture is not None:
            outs.append(Output("--picture", args.picture, kind="png"))
    if args.graph is not None:
        outs.append(Output("--graph", args.graph, kind="npz", superpoints=False))
    return outs


def _tiled_count_note(asked: int | None, got: int, n: int) -> str | None:
    if asked is None or abs(got - asked) <= count_tolerance(asked):
        return None
    why = "the cloud is empty" if n == 0 else (
        "each tile is clustered on its own and superpoints are cut at the tile borders; "
        "larger tiles come closer"
    )
    return f"asked for {asked} superpoints, returned {got}: {why}"


def _new_fields(args) -> list[str]:
    """The fields this run adds next to ``superpoint``: nested levels, --colorize colours."""
    levels = args.n_superpoints if isinstance(args.n_superpoints, list) else ()
    return [f"superpoint_{i}" for i in range(len(levels))] + (
        ["red", "green", "blue"] if args.colorize else [])


def _without_old_superpoints(cloud):
    """``cloud`` without the superpoint fields of an earlier run (a shallow copy)."""
    keep = {n: a for n, a in cloud.attributes.items() if not SUPERPOINT_FIELDS.match(n)}
    return io.PointCloud(cloud.xyz, keep, cloud.labels, cloud.meta, cloud.las_xyz)


def _check_stream_outputs(args, paths) -> None:
    """Refuse, before any tile is segmented, an output the writer would refuse at the end
    (io.check_writable on the first chunk of every input; an unreadable input is reported
    per file by the run)."""
    from ..tiles.lasfiles import output_name

    out = Path(args.output)
    single = len(paths) == 1 and out.suffix.lower() in _LAS_SUFFIXES and not out.is_dir()
    for p in paths:
        try:
            chunk = next(iter(io.iter_chunks(p, 10_000)), None)
        except (InputError, OSError):
            continue
        if chunk is None:
            continue
        # a folder the run creates: its names are checked in the nearest existing parent
        folder = out
        while not single and not folder.is_dir() and folder != folder.parent:
            folder = folder.parent
        target = out if single else folder / output_name(Path(p))
        io.check_writable(target, _without_old_superpoints(chunk),
                          extra_fields=_new_fields(args))


def _run_files(args, t0: float) -> int:
    from ..tiles import DEFAULT_TILE_SIZE, segment_files

    paths = _expand(args)
    _check_stream_outputs(args, paths)
    with WarningLines():
        rep = segment_files(
            paths,
            args.output,
            args.n_superpoints,
            tile_size=args.tile_size or DEFAULT_TILE_SIZE,
            halo=args.halo,
            scheduler=args.scheduler,
            workers=args.workers,
            attributes=args.features,
            voxel_size=args.voxel_size,
            model=args.model,
            threads=1 if args.threads == 0 else args.threads,
            progress=not args.quiet,
            stitch=args.seams,
            resume=not args.fresh,
            graph=args.graph,
            wait=args.wait,
        )
    for msg in rep.errors.values():
        print(f"overseg segment: error: {msg}", file=sys.stderr)
    done = "already done, " if rep.skipped else ""
    if rep.level_superpoints:
        what = " / ".join(str(c) for c in rep.level_superpoints) + " nested"
    else:
        what = str(rep.n_superpoints)
    print(
        f"{len(rep.outputs)} of {len(paths)} files, {rep.n_points} points -> {what} superpoints "
        f"({rep.n_tiles} tiles, {rep.voxel_size:g} m voxels, {attributes_note(rep.attributes)}) "
        f"{done}in "
        f"{time.perf_counter() - t0:.2f} s -> {args.output}"
        + (f", graph -> {rep.graph}" if rep.graph else "")
    )
    return EXIT_USAGE if rep.errors else 0


def _segment_tiled(args, cloud, feats, feat_names, voxel):
    from ..tiles import segment_tiles

    out = segment_tiles(
        cloud.xyz,
        args.n_superpoints,
        tile_size=args.tile_size,
        halo=args.halo,
        scheduler=args.scheduler,
        workers=args.workers,
        features=feats,
        voxel_size=voxel,
        model=args.model,
        threads=1 if args.threads == 0 else args.threads,
        progress=not args.quiet,
        stitch=args.seams,
        return_graphs=args.graph is not None,
        graph_labels=labels_from(cloud, "auto") if args.graph is not None else None,
        feature_names=feat_names,
    )
    return out if args.graph is not None else (out, None)


def _drop_old_superpoints(cloud, name: str) -> None:
    """Remove the ``superpoint`` / ``superpoint_N`` fields of an earlier run from ``cloud``
    (re-segmenting an output), with one warning line naming them: this run writes its own,
    and old levels next to new ones would read as one hierarchy."""
    if not any(SUPERPOINT_FIELDS.match(n) for n in cloud.attributes):
        return
    # the streamed writer's rule (attributes and the LAS header's extra dimensions); only
    # this rare path imports overseg.tiles
    from ..tiles.writing import drop_old_superpoints

    old = drop_old_superpoints(cloud, {})
    warn_line(f"{name} already has the superpoint fields of an earlier run "
              f"({', '.join(old)}); they are replaced by this run's")


def _layered_source(args):
    """The source as a layered LAZ file when this run writes OUT by adding its fields to
    IN's compressed layers (:func:`overseg.io.laz_append.layered_source`; not with
    --colorize, which changes the colours). None: the whole file is read and written."""
    if args.colorize or not os.path.isfile(args.input):
        return None
    return io.laz_append.layered_source(args.input, args.output)


def _read_for_append(args, src):
    """(cloud, source to append to or None): only the coordinate layers of ``src`` when the
    run needs no attribute (geometry only, no picture, no graph), else the whole file; the
    whole file, with no source, when a point is in a scanner channel other than 0."""
    partial = args.features in (None, "none") and not args.picture and args.graph is None
    if partial:
        cloud, channels = io.laz_append.read_layered_xyz(src)
    else:
        cloud = read_cloud(args.input)
        channels = cloud.attributes["scanner_channel"]
    if io.laz_append.single_channel(channels):
        return cloud, src
    return (read_cloud(args.input) if partial else cloud), None


def _run(args) -> int:
    t0 = time.perf_counter()
    if is_streamed(args):
        return _run_files(args, t0)
    args.input = args.input[0]
    levels = isinstance(args.n_superpoints, list)
    append_to = _layered_source(args)
    if append_to is not None:
        cloud, append_to = _read_for_append(args, append_to)
    else:
        cloud = read_cloud(args.input)
    feats, feat_names = features_from(cloud, args.features)
    if append_to is None:  # (the layered writer adds fixed uint32 fields to kept points)
        # what the writer would refuse at the end is refused now, before the segmentation
        io.check_writable(args.output, _without_old_superpoints(cloud),
                          extra_fields=_new_fields(args))
    n = len(cloud.xyz)
    det = tiled_graphs = None
    with WarningLines():
        voxel = args.voxel_size
        if voxel is None:
            voxel = choose_voxel_size(cloud.xyz, model=args.model)
        if args.tile_size is not None:
            out, tiled_graphs = _segment_tiled(args, cloud, feats, feat_names, voxel)
        else:
            out = segment(
                cloud.xyz,
                args.n_superpoints,
                voxel_size=voxel,
                model=args.model,
                features=feats,
                threads=args.threads,
                progress=not args.quiet,
                return_details=args.graph is not None,
            )
            if args.graph is not None:
                det = out
                out = det.labels
        ids = out[0] if levels else out
        _drop_old_superpoints(cloud, args.input)
        if levels:
            for lvl, lab in enumerate(out):
                cloud.attributes[f"superpoint_{lvl}"] = lab.astype(np.uint32)
    if args.colorize:
        cloud = colorize(cloud, ids, bits=color_bits(args.output), threads=args.threads)
    s = int(ids.max()) + 1 if len(ids) else 0
    if args.tile_size is not None and args.n_superpoints is not None:
        asked = args.n_superpoints[0] if levels else args.n_superpoints
        note = _tiled_count_note(asked, s, n)
        if note:
            warn_line(note)
    if append_to is not None:  # the same points and fields as io.write, the layers copied
        fields = {k: v for k, v in cloud.attributes.items() if SUPERPOINT_FIELDS.match(k)}
        fields["superpoint"] = ids.astype(np.uint32)
        io.laz_append.write_appended(append_to, args.output, fields, threads=args.threads)
    else:
        io.write(args.output, cloud, superpoints=ids)
    if args.graph is not None:
        if det is not None:
            graphs = graphs_from_details(det, cloud.xyz, attributes=feats,
                                         attribute_names=feat_names,
                                         labels=labels_from(cloud, "auto"))
        else:
            graphs = tiled_graphs
        save_graphs(args.graph, graphs)
    if args.picture:
        labels = labels_from(cloud, "auto")
        save_png(render_figure(cloud.xyz, ids, labels, title=Path(args.input).name,
                               threads=args.threads), args.picture)
    counts = [int(x.max()) + 1 if len(x) else 0 for x in (out if levels else [ids])]
    what = " / ".join(str(c) for c in counts) + (" nested" if levels else "")
    print(f"{n} points -> {what} superpoints ({voxel:g} m voxels, "
          f"{attributes_note(feat_names)}) in "
          f"{time.perf_counter() - t0:.2f} s -> {args.output}"
          + (f", graph -> {args.graph}" if args.graph is not None else ""))
    return 0


COMMAND = Command(
    name="segment",
    help="segment a point cloud file into superpoints",
    description="Segment IN into superpoints and write OUT with a 'superpoint' field "
    "(LAS/LAZ extra dimension, PLY property, NPZ array). Large scans can be cut into tiles "
    "with a halo and segmented in parallel on a process pool or Dask; LAS/LAZ/COPC files, "
    "folders and globs of adjacent tiles are streamed (one output per input in OUT).",
    add_arguments=_add_arguments,
    run=_run,
    check=_check,
    inputs=_inputs,
    outputs=_outputs,
    imports=work_imports,
)
