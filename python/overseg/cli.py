"""Command line interface: ``overseg`` (console script) and ``python -m overseg``.

Subcommands here: ``segment``, ``render``, ``demo``. Other subcommands are discovered: every
module of :data:`CLI_MODULES` that imports defines ``add_cli(subparsers)``, which adds its
parsers with ``set_defaults(func=fn)`` where ``fn(args) -> int`` is the exit code.

Bad arguments, missing or corrupt files and other input errors print one line
(``overseg <command>: error: ...``) to stderr and exit with code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ._argtypes import nonneg_int as _nonneg_int
from ._argtypes import positive_float as _positive_float
from ._argtypes import positive_int as _positive_int
from .errors import InputError, MissingDependencyError

__all__ = ["main", "build_parser", "CLI_MODULES"]

CLI_MODULES = ["overseg.dataset.cli", "overseg.train", "overseg.evaluate"]

EXIT_USAGE = 2


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage block) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _model_arg(text: str) -> Any:
    return None if text.lower() in ("none", "geometric") else text


def _warn_line(message: str) -> None:
    print(f"overseg: warning: {message}", file=sys.stderr)


class _Warnings:
    """Show warnings raised during a command as single 'overseg: warning:' lines."""

    def __enter__(self):
        self._cm = warnings.catch_warnings(record=True)
        self._log = self._cm.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        log = list(self._log)
        self._cm.__exit__(*exc)
        seen = set()
        for w in log:
            msg = str(w.message)
            if msg not in seen:
                seen.add(msg)
                _warn_line(msg)
        return False


# ------------------------------------------------------------------ helpers


def _read(path: str):
    from . import io

    if not os.path.exists(path):
        raise CliError(f"{path}: no such file")
    return io.read(path)


def _labels_from(cloud, field: str | None):
    """Semantic labels: cloud.labels, or an attribute (LAS classification mapped with asprs-default)."""
    import numpy as np

    if field is None or field.lower() == "none":
        return None
    if field == "auto":
        if getattr(cloud, "labels", None) is not None:
            return cloud.labels
        field = "classification" if "classification" in cloud.attributes else None
        if field is None:
            return None
    if field not in cloud.attributes:
        raise CliError(f"--labels: the file has no field {field!r} (fields: {', '.join(sorted(cloud.attributes))})")
    raw = np.asarray(cloud.attributes[field])
    if field == "classification":
        from . import labelmaps

        return labelmaps.get("asprs-default").apply(raw)
    return raw.astype(np.int64)


def _features_from(cloud, spec: str):
    """(N, C) per-point features named by --features ('auto': intensity and colour when present)."""
    import numpy as np

    if spec is None or spec.lower() == "none":
        return None, []
    attrs = cloud.attributes
    if spec == "auto":
        names = [n for n in ("intensity", "red", "green", "blue") if n in attrs]
    else:
        names = [s.strip() for s in spec.split(",") if s.strip()]
        missing = [s for s in names if s not in attrs]
        if missing:
            raise CliError(f"--features: the file has no field {missing[0]!r} (fields: {', '.join(sorted(attrs))})")
    if not names:
        return None, []
    cols = []
    for nme in names:
        a = np.asarray(attrs[nme], dtype=np.float64)
        cols.append(a.reshape(len(a), -1))
    return np.concatenate(cols, axis=1), names


def superpoint_metrics(xyz, labels, superpoints, *, grid: float = 0.05, k: int = 20, threads: int = 0) -> dict:
    """OOA / BR / BP (percent, rounded) of ``superpoints`` against ``labels`` (-1 ignored).

    :func:`overseg.protocol.evaluate_partition`: one sample per ``grid`` voxel (majority
    label and majority superpoint of its points), directed k=20 edges, tolerance 1.
    """
    from . import protocol

    r = protocol.evaluate_partition(xyz, labels, superpoints, grid=grid, k=k, threads=threads)
    return {
        "ooa": round(r["ooa"], 2),
        "br": round(r["br"], 2),
        "bp": round(r["bp"], 2),
        "n_superpoints": r["n_superpoints"],
        "n_points": r["n_points"],
        "n_samples": r["n_samples"],
    }


# ------------------------------------------------------------------ segment


def _add_segment(sub) -> None:
    p = sub.add_parser(
        "segment",
        help="segment a point cloud file into superpoints",
        description="Segment IN into superpoints and write OUT with a 'superpoint' field "
        "(LAS/LAZ extra dimension, PLY property, NPZ array). Large scans can be cut into tiles "
        "with a halo and segmented in parallel on a process pool or Dask; LAS/LAZ/COPC files, "
        "folders and globs of adjacent tiles are streamed (one output per input in OUT).",
    )
    p.add_argument("input", metavar="IN", nargs="+", help="input point cloud (.las .laz .ply .npy .npz .txt .xyz .csv), or LAS/LAZ files, folders or globs of adjacent tiles")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output file (format from the extension), or a folder for several LAS/LAZ inputs")
    p.add_argument("--n-superpoints", type=_positive_int, default=None, metavar="N", help="target number of superpoints (+-10%%); default: one per ~2 m x 2 m of surface")
    p.add_argument("--voxel-size", type=_positive_float, default=None, metavar="S", help="voxel size in metres (default: from the point density, 0.1-0.3 m, in geometric mode; the model's grid, 0.2 m for the bundled one, in learned mode)")
    p.add_argument("--model", type=_model_arg, default="default", metavar="PATH|none|default", help="learned encoder checkpoint, 'default' (bundled) or 'none' (geometric features)")
    p.add_argument("--features", default="auto", metavar="LIST", help="comma-separated per-point fields used as features, 'auto' (intensity, colour when present) or 'none'")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.add_argument("--picture", metavar="OUT.png", default=None, help="also write a bird's-eye-view picture")
    p.add_argument("--tile-size", type=_positive_float, default=None, metavar="M", help="segment in square tiles of M metres (scale-out)")
    p.add_argument("--halo", type=_positive_float, default=5.0, metavar="M", help="halo around each tile in metres (default 5)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="with --tile-size: 'processes' (default), 'serial', 'dask' (LocalCluster) or a Dask scheduler address")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="W", help="with --tile-size: pool / LocalCluster size")
    p.add_argument("--no-seams", dest="seams", action="store_false", help="with --tile-size: skip the pass that re-clusters the tile borders (superpoints stop at them)")
    p.add_argument("--fresh", action="store_true", help="streamed runs: ignore the finished tiles of an earlier run in OUT/.overseg-state")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_segment)


def _streamed(args) -> bool:
    """LAS/LAZ inputs tiled, several inputs, a folder or a glob: the streamed files path."""
    if len(args.input) > 1:
        return True
    one = args.input[0]
    if os.path.isdir(one) or any(ch in one for ch in "*?["):
        return True
    return args.tile_size is not None and Path(one).suffix.lower() in (".las", ".laz")


def _stream_features(paths, spec: str) -> tuple:
    """--features for streamed LAS inputs, from the first readable header."""
    if spec is None or spec.lower() == "none":
        return ()
    if spec != "auto":
        return tuple(s.strip() for s in spec.split(",") if s.strip())
    import laspy

    for p in paths:
        try:
            with laspy.open(str(p)) as r:
                dims = set(r.header.point_format.dimension_names)
        except Exception:  # noqa: BLE001 - unreadable files are reported per file by segment_files
            continue
        return tuple(n for n in ("intensity", "red", "green", "blue") if n in dims)
    return ()


def _cmd_segment_files(args, t0: float) -> int:
    from .tiles import DEFAULT_TILE_SIZE, _expand_inputs, segment_files

    if args.picture:
        raise CliError("--picture is not available for streamed (tiled LAS/LAZ, folder) inputs")
    paths = _expand_inputs(args.input)
    with _Warnings():
        rep = segment_files(
            paths,
            args.output,
            args.n_superpoints,
            tile_size=args.tile_size or DEFAULT_TILE_SIZE,
            halo=args.halo,
            scheduler=args.scheduler,
            workers=args.workers,
            features=_stream_features(paths, args.features),
            voxel_size=args.voxel_size,
            model=args.model,
            threads=1 if args.threads == 0 else args.threads,
            progress=not args.quiet,
            stitch=args.seams,
            resume=not args.fresh,
        )
    for msg in rep.errors.values():
        print(f"overseg segment: error: {msg}", file=sys.stderr)
    done = "already done, " if rep.skipped else ""
    print(
        f"{len(rep.outputs)} of {len(paths)} files, {rep.n_points} points -> {rep.n_superpoints} superpoints "
        f"({rep.n_tiles} tiles, {rep.voxel_size:g} m voxels) {done}in {time.perf_counter() - t0:.2f} s -> {args.output}"
    )
    return EXIT_USAGE if rep.errors else 0


def _cmd_segment(args) -> int:
    from . import io
    from ._pipeline import choose_voxel_size, segment

    t0 = time.perf_counter()
    if _streamed(args):
        return _cmd_segment_files(args, t0)
    args.input = args.input[0]
    if (not args.seams and args.tile_size is None) or args.fresh:
        raise CliError("--no-seams needs --tile-size; --fresh needs a streamed LAS/LAZ run")
    cloud = _read(args.input)
    feats, _ = _features_from(cloud, args.features)
    n = len(cloud.xyz)
    with _Warnings():
        voxel = args.voxel_size if args.voxel_size is not None else choose_voxel_size(cloud.xyz, model=args.model)
        if args.tile_size is not None:
            from .tiles import segment_tiles

            ids = segment_tiles(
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
            )
        else:
            if args.scheduler is not None or args.workers is not None:
                raise CliError("--scheduler/--workers need --tile-size")
            ids = segment(
                cloud.xyz,
                args.n_superpoints,
                voxel_size=voxel,
                model=args.model,
                features=feats,
                threads=args.threads,
                progress=not args.quiet,
            )
    io.write(args.output, cloud, superpoints=ids)
    if args.picture:
        from .render import render_bev

        labels = _labels_from(cloud, "auto")
        render_bev(cloud.xyz, ids, labels, path=args.picture, threads=args.threads)
    s = int(ids.max()) + 1 if len(ids) else 0
    print(f"{n} points -> {s} superpoints ({voxel:g} m voxels) in {time.perf_counter() - t0:.2f} s -> {args.output}")
    return 0


# ------------------------------------------------------------------ render


def _add_render(sub) -> None:
    p = sub.add_parser(
        "render",
        help="bird's-eye-view picture of a segmented point cloud",
        description="Write a top-down PNG of the superpoints of IN (random colours, boundaries dark) "
        "and, when labels exist, the error map of points whose label differs from their superpoint's majority (red).",
    )
    p.add_argument("input", metavar="IN", help="segmented point cloud (e.g. the output of 'overseg segment')")
    p.add_argument("-o", "--output", metavar="OUT.png", required=True, help="PNG to write")
    p.add_argument("--superpoints", default="superpoint", metavar="FIELD", help="field with superpoint ids (default 'superpoint')")
    p.add_argument("--labels", default="auto", metavar="FIELD", help="semantic label field ('classification' is mapped with the ASPRS default map), 'auto' or 'none'")
    p.add_argument("--pixel-size", type=_positive_float, default=None, metavar="M", help="metres per pixel (default: automatic)")
    p.add_argument("--no-boundaries", action="store_true", help="do not draw superpoint boundaries")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args) -> int:
    import numpy as np

    from .render import render_bev

    cloud = _read(args.input)
    if args.superpoints not in cloud.attributes:
        raise CliError(f"--superpoints: {args.input} has no field {args.superpoints!r} (fields: {', '.join(sorted(cloud.attributes))})")
    sp = np.asarray(cloud.attributes[args.superpoints]).astype(np.int64)
    labels = _labels_from(cloud, args.labels)
    img = render_bev(cloud.xyz, sp, labels, pixel_size=args.pixel_size, path=args.output, boundaries=not args.no_boundaries)
    print(f"{args.output}: {img.shape[1]}x{img.shape[0]} pixels")
    return 0


# ------------------------------------------------------------------ demo


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="segment a synthetic urban scene and score it (offline)",
        description="Generate a labeled synthetic urban scan, segment it with the default model, "
        "write DIR/demo.laz (with a 'superpoint' field), DIR/demo.png and DIR/metrics.json (OOA/BR/BP).",
    )
    p.add_argument("-o", "--output", metavar="DIR", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--points", type=_positive_int, default=300_000, metavar="N", help="points in the scene (default 300000)")
    p.add_argument("--n-superpoints", type=_positive_int, default=1000, metavar="N", help="target number of superpoints (default 1000, as in the paper's comparisons)")
    p.add_argument("--model", type=_model_arg, default="default", metavar="PATH|none|default", help="encoder (default: bundled)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="scene seed")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    import numpy as np

    from . import io, synthetic
    from ._pipeline import segment
    from .render import render_bev

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise CliError(f"-o: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cloud = synthetic.generate_scene("urban", n_points=args.points, seed=args.seed)
    t_gen = time.perf_counter() - t0
    feats = cloud.attributes.get("intensity")
    with _Warnings():
        det = segment(
            cloud.xyz,
            args.n_superpoints,
            model=args.model,
            features=feats,
            threads=args.threads,
            progress=True,
            return_details=True,
        )
    ids = det.labels
    t_seg = det.timings["total"]
    io.write(out / "demo.laz", cloud, superpoints=ids)
    labels = np.asarray(cloud.labels, dtype=np.int64)
    render_bev(cloud.xyz, ids, labels, path=out / "demo.png", threads=args.threads)
    metrics = superpoint_metrics(cloud.xyz, labels, ids, threads=args.threads)
    metrics.update(
        {
            "mode": det.mode,
            "voxel_size": det.voxel_size,
            "segment_seconds": round(t_seg, 3),
            "generate_seconds": round(t_gen, 3),
            "timings": {k: round(v, 3) for k, v in det.timings.items()},
            "protocol": "one sample per 0.05 m voxel, directed k=20 kNN edges, tolerance 1",
        }
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(
        f"{metrics['n_points']} points -> {metrics['n_superpoints']} superpoints ({det.mode}) in {t_seg:.2f} s: "
        f"OOA {metrics['ooa']:.2f}  BR {metrics['br']:.2f}  BP {metrics['bp']:.2f}  -> {out}/demo.laz, demo.png, metrics.json"
    )
    return 0


# ------------------------------------------------------------------ main


OWN_COMMANDS = ("segment", "render", "demo")


def _first_command(argv: Sequence[str]) -> str | None:
    for a in argv:
        if not a.startswith("-"):
            return a
    return None


def build_parser(discover: bool = True) -> argparse.ArgumentParser:
    """The ``overseg`` parser; ``discover=False`` skips importing the CLI_MODULES (faster
    start-up when the command is one of this module's own)."""
    from . import __version__

    parser = _Parser(prog="overseg", description="LiDAR point cloud oversegmentation into superpoints.")
    parser.add_argument("--version", action="version", version=f"overseg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_segment(sub)
    _add_render(sub)
    _add_demo(sub)
    for name in CLI_MODULES if discover else ():
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        add = getattr(mod, "add_cli", None)
        if callable(add):
            add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(discover=_first_command(argv) not in OWN_COMMANDS)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    prog = f"overseg {args.command}"
    try:
        return int(args.func(args) or 0)
    except (CliError, InputError, MissingDependencyError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
