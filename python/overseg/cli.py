"""Command line interface: ``overseg`` (console script) and ``python -m overseg``.

Subcommands here: ``segment``, ``render``, ``demo``, ``colorize``, ``view``. Other subcommands are discovered: every
module of :data:`CLI_MODULES` that imports defines ``add_cli(subparsers)``, which adds its
parsers with ``set_defaults(func=fn)`` where ``fn(args) -> int`` is the exit code.

Bad arguments, missing or corrupt files and other input errors print one line
(``overseg <command>: error: ...``) to stderr and exit with code 2, without a traceback.
Every output path and option is checked before any work starts (a command's
``set_defaults(check=fn)`` names its check, run by :func:`main` first). Ctrl-C (SIGINT) at
any stage prints one line ``overseg <command>: interrupted`` and exits with code 130; files
are written under a temporary ``.NAME.PID.partial`` name and renamed when complete, and the
temporaries a killed run left are removed by the next run that writes the same output. A
worker process that dies, or memory running out, is one line and exit code 1.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import signal
import sys
import threading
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

EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage block) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _default_model() -> Any:
    from ._pipeline import DEFAULT_MODEL

    return DEFAULT_MODEL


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
        cols.append(a[:, None] if a.ndim == 1 else a.reshape(a.shape[0], -1))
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


# ------------------------------------------------------------------ outputs: checked first, written whole

_PARTIAL = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.partial$")
_PICTURE_EXTENSIONS = (".png",)
_SCHEDULER_WORDS = ("processes", "serial", "dask")
_SCHEDULER_ADDRESS = re.compile(r"^(?:(?:tcp|tls|inproc|ucx|ws|wss)://\S+|[A-Za-z0-9_.-]+:\d{1,5})$")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale_partials(path: str | os.PathLike) -> list[Path]:
    """Remove the ``.NAME.PID.partial`` temporaries of output ``path`` whose writer process
    is gone (a run that was killed while writing); returns the removed paths."""
    p = Path(path)
    removed = []
    try:
        entries = list(p.parent.iterdir()) if p.parent.is_dir() else []
    except OSError:
        return removed
    for entry in entries:
        m = _PARTIAL.match(entry.name)
        if m is None or m.group("name") != p.name or _pid_alive(int(m.group("pid"))):
            continue
        try:
            entry.unlink()
            removed.append(entry)
        except OSError:
            pass
    return removed


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _check_writable_dir(folder: Path, option: str, target: Path) -> None:
    if not folder.exists():
        raise CliError(f"{option}: cannot write {target}: folder {folder} does not exist")
    if not folder.is_dir():
        raise CliError(f"{option}: cannot write {target}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CliError(f"{option}: cannot write {target}: folder {folder} is not writable")
    # access() says yes to root on read-only mounts: create (and remove) the temporary
    from .io.atomic import partial_path

    probe = partial_path(folder / target.name)
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return
    except OSError as exc:
        raise CliError(f"{option}: cannot write {target}: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass


def check_output_file(
    path: str | os.PathLike,
    option: str,
    *,
    kind: str = "cloud",
    inputs: Sequence[str | os.PathLike] = (),
    overwrite_inputs: bool = False,
    superpoints: bool = True,
) -> Path:
    """Validate an output file before any work: its format is known (``kind`` "cloud": a
    point cloud extension, "png": a picture, "html": a page), its folder exists and is writable, it is not a
    folder and not one of ``inputs`` (unless ``overwrite_inputs``). Removes the stale
    temporaries a killed earlier run left for it."""
    from . import io

    p = Path(path)
    if kind == "png":
        if p.suffix.lower() not in _PICTURE_EXTENSIONS:
            raise CliError(f"{option}: {p}: a picture is written as PNG; expected a .png file name")
    elif kind == "html":
        if p.suffix.lower() not in (".html", ".htm"):
            raise CliError(f"{option}: {p}: the view is one HTML page; expected a .html file name")
    else:
        try:
            fmt = io.detect_format(p, head=b"")
        except InputError:
            known = ", ".join(sorted(io.FORMATS))
            raise CliError(f"{option}: {p}: unknown output format {p.suffix or '(no extension)'!r}; expected one of {known}") from None
        if superpoints and fmt == "kitti":
            raise CliError(f"{option}: {p}: KITTI .bin holds only x, y, z, intensity and cannot store superpoint ids; write .laz, .ply, .npz or .csv")
    if p.is_dir():
        raise CliError(f"{option}: {p} is a folder; expected a file name")
    _check_writable_dir(p.parent if str(p.parent) else Path("."), option, p)
    for src in inputs:
        if _same_file(p, Path(src)):
            if not overwrite_inputs:
                raise CliError(f"{option}: {p} is the input file; refusing to replace it (pass --overwrite to replace it when the run succeeds)")
    remove_stale_partials(p)
    return p


def write_whole(path: str | os.PathLike, write: Any) -> Path:
    """Call ``write(tmp)`` on a temporary ``.NAME.PID.partial`` next to ``path`` and rename
    it to ``path`` when it returns, so ``path`` is never a partial file."""
    from .io.atomic import atomic_write

    return atomic_write(path, write)


def _save_png(image, path: str | os.PathLike) -> Path:
    from .render import save_png

    def write(tmp: Path) -> None:
        try:
            save_png(image, tmp)
        except OSError as exc:
            raise CliError(f"{path}: cannot write ({exc.strerror or exc})") from None

    return write_whole(path, write)


def check_scheduler(value: str | None) -> str | None:
    """``--scheduler``: processes, serial, dask or a Dask scheduler address."""
    if value is None or value in _SCHEDULER_WORDS or _SCHEDULER_ADDRESS.match(value):
        return value
    raise CliError(
        f"--scheduler: expected processes, serial, dask or a Dask scheduler address such as "
        f"tcp://HOST:8786, got {value!r}"
    )


def cap_threads(args, option: str = "--threads") -> None:
    """Cap ``args.threads`` at the usable core count, with one warning line."""
    from .validation import usable_cores

    threads = getattr(args, "threads", None)
    if isinstance(threads, int) and threads > usable_cores():
        cores = usable_cores()
        _warn_line(f"{option} {threads} exceeds the {cores} usable cores; using {cores}")
        args.threads = cores


def _check_input_file(path: str, option: str = "IN") -> None:
    p = Path(path)
    if not p.exists():
        raise CliError(f"{path}: no such file")
    if p.is_dir():
        raise CliError(f"{path}: is a folder, expected a point cloud file")
    if not os.access(p, os.R_OK):
        raise CliError(f"{path}: not readable (permission denied)")


def _check_model_arg(model: Any) -> None:
    if isinstance(model, str) and model != "default" and not os.path.exists(model):
        raise CliError(f"--model: {model}: no such checkpoint (use 'default', 'none' or a checkpoint path)")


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
    p.add_argument("--n-superpoints", type=_level_counts, default=None, metavar="N[,N...]", help="target number of superpoints (+-10%%); default: one per ~2 m x 2 m of surface. Several strictly decreasing counts (e.g. 20000,4000,1000) give nested levels from one run, written as superpoint_0, superpoint_1, ... ('superpoint' = the finest)")
    p.add_argument("--graph", metavar="OUT.npz", default=None, help="also write the superpoint graph of every level (overseg.graph.load_graphs reads it)")
    p.add_argument("--voxel-size", type=_positive_float, default=None, metavar="S", help="voxel size in metres (default: from the point density, 0.1-0.3 m, in geometric mode and with the bundled hybrid encoder; a PTv3-family checkpoint's own grid)")
    p.add_argument("--model", type=_model_arg, default=_default_model(), metavar="PATH|none|default", help=f"learned encoder checkpoint, 'default' (bundled) or 'none' (geometric features); default: {_default_model() or 'none'}")
    p.add_argument("--features", default="auto", metavar="LIST", help="comma-separated per-point fields used as features, 'auto' (intensity, colour when present) or 'none'")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.add_argument("--picture", metavar="OUT.png", default=None, help="also write a bird's-eye-view picture")
    p.add_argument("--tile-size", type=_positive_float, default=None, metavar="M", help="segment in square tiles of M metres (scale-out)")
    p.add_argument("--halo", type=_positive_float, default=5.0, metavar="M", help="halo around each tile in metres (default 5)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="with --tile-size: 'processes' (default), 'serial', 'dask' (LocalCluster) or a Dask scheduler address")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="W", help="with --tile-size: pool / LocalCluster size")
    p.add_argument("--overwrite", action="store_true", help="allow OUT to be IN: the input is replaced when the run succeeds")
    p.add_argument("--colorize", action="store_true", help="also write the superpoints as RGB colours (originals kept as orig_red/orig_green/orig_blue), for viewers without scalar fields")
    p.add_argument("--no-seams", dest="seams", action="store_false", help="with --tile-size: skip the pass that re-clusters the tile borders (superpoints stop at them)")
    p.add_argument("--fresh", action="store_true", help="streamed runs: ignore the finished tiles of an earlier run in OUT/.overseg-state")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_segment, check=_check_segment)


def _check_graph_output(graph: str | None, others: list) -> None:
    """``--graph``: a writable .npz path that is none of the run's inputs or outputs."""
    if graph is None:
        return
    if not graph.lower().endswith(".npz"):
        raise CliError(f"--graph: expected a .npz path, got {graph!r}")
    check_output_file(graph, "--graph", inputs=others, superpoints=False)


def _check_streamed_segment(args) -> None:
    """Paths and options of a streamed ``segment`` (several LAS/LAZ inputs, a folder, a glob,
    or one LAS/LAZ file with --tile-size), before any input is read."""
    from .tiles import _expand_inputs

    if args.picture is not None:
        raise CliError("--picture is not available for streamed (tiled LAS/LAZ, folder) inputs")
    if args.colorize:
        raise CliError("--colorize needs one untiled input (streamed tiles write the superpoint fields only)")
    paths = _expand_inputs(args.input)
    _check_graph_output(args.graph, [*paths, args.output])
    if not paths:
        raise CliError(f"IN: no LAS/LAZ files match {' '.join(args.input)}")
    out = Path(args.output)
    if len(paths) == 1 and out.suffix.lower() in (".las", ".laz"):
        check_output_file(out, "-o", inputs=paths, overwrite_inputs=args.overwrite)
    else:
        if out.exists() and not out.is_dir():
            raise CliError(f"-o: {out} is a file; several inputs are written into a folder (one output per input)")
        parent = out if out.is_dir() else out.parent
        if not parent.is_dir():
            raise CliError(f"-o: folder {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise CliError(f"-o: folder {parent} is not writable")
        if any(_same_file(out, Path(q).parent) for q in paths) and not args.overwrite:
            raise CliError(f"-o: {out} is the folder of the inputs; write into another folder (or pass --overwrite)")


def _check_segment(args) -> None:
    """Every path and option of ``segment``, before the input is read."""
    if (not args.seams and args.tile_size is None) or (args.fresh and not _streamed(args)):
        raise CliError("--no-seams needs --tile-size; --fresh needs a streamed LAS/LAZ run")
    if args.tile_size is None and (args.scheduler is not None or args.workers is not None):
        raise CliError("--scheduler/--workers need --tile-size")
    if _streamed(args):
        _check_streamed_segment(args)
        check_scheduler(args.scheduler)
        _check_model_arg(args.model)
        cap_threads(args)
        return
    inp = args.input[0]
    _check_input_file(inp)
    check_output_file(args.output, "-o", inputs=[inp], overwrite_inputs=args.overwrite)
    if args.picture is not None:
        check_output_file(args.picture, "--picture", kind="png", inputs=[inp])
        if _same_file(Path(args.picture), Path(args.output)):
            raise CliError(f"--picture: {args.picture} is also the -o output")
    _check_graph_output(args.graph, [inp, args.output])
    check_scheduler(args.scheduler)
    _check_model_arg(args.model)
    cap_threads(args)


def _tiled_count_note(asked: int | None, got: int, n: int) -> str | None:
    from .validation import count_tolerance

    if asked is None or abs(got - asked) <= count_tolerance(asked):
        return None
    why = "the cloud is empty" if n == 0 else (
        "each tile is clustered on its own and superpoints are cut at the tile borders; "
        "larger tiles come closer"
    )
    return f"asked for {asked} superpoints, returned {got}: {why}"


def _level_counts(text: str) -> int | list[int]:
    """--n-superpoints: one positive integer, or a comma-separated strictly decreasing list."""
    parts = [t.strip() for t in text.split(",")]
    if len(parts) == 1:
        return _positive_int(text)
    counts = [_positive_int(t) for t in parts]
    if any(b >= a for a, b in zip(counts, counts[1:])):
        raise argparse.ArgumentTypeError(f"expected strictly decreasing counts, finest first (e.g. 20000,4000,1000), got {text!r}")
    return counts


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
            graph=args.graph,
        )
    for msg in rep.errors.values():
        print(f"overseg segment: error: {msg}", file=sys.stderr)
    done = "already done, " if rep.skipped else ""
    what = " / ".join(str(c) for c in rep.level_superpoints) + " nested" if rep.level_superpoints else str(rep.n_superpoints)
    print(
        f"{len(rep.outputs)} of {len(paths)} files, {rep.n_points} points -> {what} superpoints "
        f"({rep.n_tiles} tiles, {rep.voxel_size:g} m voxels) {done}in {time.perf_counter() - t0:.2f} s -> {args.output}"
        + (f", graph -> {rep.graph}" if rep.graph else "")
    )
    return EXIT_USAGE if rep.errors else 0


def _cmd_segment(args) -> int:
    import numpy as np

    from . import io
    from ._pipeline import choose_voxel_size, segment

    t0 = time.perf_counter()
    if _streamed(args):
        return _cmd_segment_files(args, t0)
    args.input = args.input[0]
    levels = isinstance(args.n_superpoints, list)
    cloud = _read(args.input)
    feats, feat_names = _features_from(cloud, args.features)
    n = len(cloud.xyz)
    det = None
    with _Warnings():
        voxel = args.voxel_size if args.voxel_size is not None else choose_voxel_size(cloud.xyz, model=args.model)
        if args.tile_size is not None:
            from .tiles import segment_tiles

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
                graph_labels=_labels_from(cloud, "auto") if args.graph is not None else None,
                feature_names=feat_names,
            )
            if args.graph is not None:
                out, tiled_graphs = out
            ids = out[0] if levels else out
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
        if levels:
            for lvl, lab in enumerate(out):
                cloud.attributes[f"superpoint_{lvl}"] = lab.astype(np.uint32)
    if args.colorize:
        from .colorize import colorize

        cloud = colorize(cloud, ids, bits=_color_bits(args.output), threads=args.threads)
    s = int(ids.max()) + 1 if len(ids) else 0
    if args.tile_size is not None and args.n_superpoints is not None:
        note = _tiled_count_note(args.n_superpoints[0] if levels else args.n_superpoints, s, n)
        if note:
            _warn_line(note)
    io.write(args.output, cloud, superpoints=ids)
    if args.graph is not None:
        from .graph import graphs_from_details, save_graphs

        if det is not None:
            graphs = graphs_from_details(det, cloud.xyz, attributes=feats, attribute_names=feat_names,
                                         labels=_labels_from(cloud, "auto"))  # fmt: skip
        else:
            graphs = tiled_graphs
        save_graphs(args.graph, graphs)
    if args.picture:
        from .render import render_bev

        labels = _labels_from(cloud, "auto")
        _save_png(render_bev(cloud.xyz, ids, labels, threads=args.threads), args.picture)
    counts = [int(x.max()) + 1 if len(x) else 0 for x in (out if levels else [ids])]
    what = " / ".join(str(c) for c in counts) + (" nested" if levels else "")
    print(f"{n} points -> {what} superpoints ({voxel:g} m voxels) in {time.perf_counter() - t0:.2f} s -> {args.output}"
          + (f", graph -> {args.graph}" if args.graph is not None else ""))  # fmt: skip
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
    p.add_argument("--superpoints", default="superpoint", metavar="FIELD", help="field with superpoint ids (default 'superpoint'; a level of a nested run: superpoint_1, ...)")
    p.add_argument("--level", type=_nonneg_int, default=None, metavar="L", help="draw level L of a nested run (the field superpoint_L)")
    p.add_argument("--labels", default="auto", metavar="FIELD", help="semantic label field ('classification' is mapped with the ASPRS default map), 'auto' or 'none'")
    p.add_argument("--pixel-size", type=_positive_float, default=None, metavar="M", help="metres per pixel (default: automatic)")
    p.add_argument("--no-boundaries", action="store_true", help="do not draw superpoint boundaries")
    p.set_defaults(func=_cmd_render, check=_check_render)


def _check_render(args) -> None:
    _check_input_file(args.input)
    check_output_file(args.output, "-o", kind="png", inputs=[args.input])


def _cmd_render(args) -> int:
    import numpy as np

    from .render import render_bev

    cloud = _read(args.input)
    if args.level is not None:
        args.superpoints = f"superpoint_{args.level}"
    if args.superpoints not in cloud.attributes:
        raise CliError(f"--superpoints: {args.input} has no field {args.superpoints!r} (fields: {', '.join(sorted(cloud.attributes))})")
    sp = np.asarray(cloud.attributes[args.superpoints]).astype(np.int64)
    labels = _labels_from(cloud, args.labels)
    img = render_bev(cloud.xyz, sp, labels, pixel_size=args.pixel_size, boundaries=not args.no_boundaries)
    _save_png(img, args.output)
    print(f"{args.output}: {img.shape[1]}x{img.shape[0]} pixels")
    return 0


# ------------------------------------------------------------------ demo


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="segment a synthetic urban scene and score it (offline)",
        description="Generate a labeled synthetic urban scan, segment it with the default model, "
        "write DIR/demo.laz (with a 'superpoint' field), DIR/demo.png, DIR/view.html (interactive 3D view) "
        "and DIR/metrics.json (OOA/BR/BP).",
    )
    p.add_argument("-o", "--output", metavar="DIR", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--points", type=_positive_int, default=300_000, metavar="N", help="points in the scene (default 300000)")
    p.add_argument("--n-superpoints", type=_positive_int, default=1000, metavar="N", help="target number of superpoints (default 1000, as in the paper's comparisons)")
    p.add_argument("--model", type=_model_arg, default=_default_model(), metavar="PATH|none|default", help=f"encoder: 'default' (bundled), a checkpoint or 'none' (geometric); default: {_default_model() or 'none'}")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="scene seed")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.add_argument("--no-compare", dest="compare", action="store_false",
                   help="skip the second run in the other mode (geometric <-> bundled encoder) that metrics.json compares")
    p.set_defaults(func=_cmd_demo, check=_check_demo)


_DEMO_FILES = ("demo.laz", "demo.png", "metrics.json", "view.html")


def _check_demo(args) -> None:
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise CliError(f"-o: {out} exists and is not a folder")
    if out.is_dir():
        _check_writable_dir(out, "-o", out / _DEMO_FILES[0])
        for name in _DEMO_FILES:
            remove_stale_partials(out / name)
    else:
        base = out.parent
        while not base.exists() and base != base.parent:
            base = base.parent
        _check_writable_dir(base, "-o", out)
    _check_model_arg(args.model)
    cap_threads(args)


def _cmd_demo(args) -> int:
    import numpy as np

    from . import io, synthetic
    from ._pipeline import segment
    from .render import render_bev

    out = Path(args.output)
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
    other = _demo_other_mode(cloud.xyz, feats, labels, args, det.mode) if args.compare else None
    _save_png(render_bev(cloud.xyz, ids, labels, threads=args.threads), out / "demo.png")
    _demo_view(out / "view.html", cloud, ids, labels, args.threads)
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
    if other is not None:
        metrics["other_mode"] = other
    write_whole(out / "metrics.json", lambda tmp: tmp.write_text(json.dumps(metrics, indent=2) + "\n"))
    print(
        f"{metrics['n_points']} points -> {metrics['n_superpoints']} superpoints ({det.mode}) in {t_seg:.2f} s: "
        f"OOA {metrics['ooa']:.2f}  BR {metrics['br']:.2f}  BP {metrics['bp']:.2f}  -> {out}/demo.laz, demo.png, view.html, metrics.json"
    )
    if other is not None:
        print(f"  same scene, {other['mode']} mode: {other['n_superpoints']} superpoints in {other['segment_seconds']:.2f} s: "
              f"OOA {other['ooa']:.2f}  BR {other['br']:.2f}  BP {other['bp']:.2f}")
    return 0


def _demo_other_mode(xyz, feats, labels, args, mode: str):
    """The demo scene segmented in the other mode (the bundled encoder when the main run was
    geometric, geometric mode otherwise), so metrics.json shows the measured choice of default.
    None when the bundled encoder cannot run here (no torch)."""
    from ._pipeline import segment

    if mode == "geometric":
        try:
            import torch  # noqa: F401
        except ImportError:
            return None
        model = "default"
    else:
        model = None
    with _Warnings():
        det = segment(xyz, args.n_superpoints, model=model, features=feats, threads=args.threads, return_details=True)
    m = superpoint_metrics(xyz, labels, det.labels, threads=args.threads)
    return {"mode": det.mode, "model": model, "n_superpoints": m["n_superpoints"], "ooa": m["ooa"], "br": m["br"],
            "bp": m["bp"], "segment_seconds": round(det.timings["total"], 3)}


def _demo_view(path: Path, cloud, ids, labels, threads: int) -> None:
    from . import labelmaps
    from .view import write_view

    write_view(path, cloud.xyz, {"superpoint": ids}, labels=labels, label_names=labelmaps.get("synthetic").class_names,
               label_field="class", title="overseg demo", threads=threads)


# ------------------------------------------------------------------ colorize


def _read_with_field(path: str, field: str, option: str):
    """The cloud of ``path``, which must have the attribute ``field`` (named by ``option``)."""
    cloud = _read(path)
    if field not in cloud.attributes:
        raise CliError(f"{option}: {path} has no field {field!r} (fields: {', '.join(sorted(cloud.attributes))})")
    return cloud


def _color_bits(path: str) -> int:
    """Colour depth for an output file: 16-bit for LAS/LAZ, 8-bit for the others."""
    return 16 if Path(path).suffix.lower() in (".las", ".laz") else 8


def _add_colorize(sub) -> None:
    p = sub.add_parser(
        "colorize",
        help="write superpoints as RGB colours into a copy of a cloud",
        description="Copy IN to OUT with the superpoints of FIELD as red/green/blue (one colour per superpoint, "
        "touching superpoints in different colours), so any viewer shows them. The input's colours are kept as "
        "orig_red/orig_green/orig_blue; LAS point formats without RGB are upgraded to the matching one with RGB.",
    )
    p.add_argument("input", metavar="IN", help="segmented point cloud (e.g. the output of 'overseg segment')")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output file (format from the extension)")
    p.add_argument("--field", default="superpoint", metavar="FIELD", help="field with superpoint ids (default 'superpoint')")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.set_defaults(func=_cmd_colorize, check=_check_colorize)


def _check_colorize(args) -> None:
    _check_input_file(args.input)
    check_output_file(args.output, "-o", inputs=[args.input])  # KITTI .bin cannot hold the colours either
    cap_threads(args)


def _cmd_colorize(args) -> int:
    from . import io
    from .colorize import colorize

    cloud = _read_with_field(args.input, args.field, "--field")
    out = colorize(cloud, field=args.field, bits=_color_bits(args.output), threads=args.threads)
    io.write(args.output, out)
    print(f"{len(out)} points, superpoints of {args.field!r} as RGB -> {args.output}")
    return 0


# ------------------------------------------------------------------ view


def _add_view(sub) -> None:
    from .view import DEFAULT_BUDGET

    p = sub.add_parser(
        "view",
        help="interactive 3D view (one self-contained HTML file)",
        description="Write OUT.html: a WebGL view of IN (subsampled to --budget points) coloured by superpoint, "
        "hierarchy level (FIELD_* fields), label or error map, with point size control, orbit/zoom and a click "
        "that shows the superpoint's id, size and majority label. The page works offline.",
    )
    p.add_argument("input", metavar="IN", help="segmented point cloud (e.g. the output of 'overseg segment')")
    p.add_argument("-o", "--output", metavar="OUT.html", required=True, help="HTML file to write")
    p.add_argument("--field", default="superpoint", metavar="FIELD", help="field with superpoint ids (default 'superpoint'); FIELD_* fields are shown as further levels")
    p.add_argument("--labels", default="auto", metavar="FIELD", help="semantic label field ('classification' is mapped with the ASPRS default map), 'auto' or 'none'")
    p.add_argument("--budget", type=_positive_int, default=DEFAULT_BUDGET, metavar="N", help=f"most points shown (default {DEFAULT_BUDGET})")
    p.add_argument("--threads", type=_nonneg_int, default=0, metavar="T", help="kernel threads (0 = all cores)")
    p.set_defaults(func=_cmd_view, check=_check_view)


def _check_view(args) -> None:
    _check_input_file(args.input)
    check_output_file(args.output, "-o", kind="html", inputs=[args.input])
    cap_threads(args)


def _cmd_view(args) -> int:
    from . import labelmaps
    from .view import view_cloud

    cloud = _read_with_field(args.input, args.field, "--field")
    labels = _labels_from(cloud, args.labels)
    source = args.labels
    if source == "auto":
        source = None if getattr(cloud, "labels", None) is not None else ("classification" if "classification" in cloud.attributes else None)
    names = labelmaps.get("asprs-default").class_names if source == "classification" else None
    out = view_cloud(cloud, args.output, field=args.field, labels=labels, label_names=names,
                     label_field=source or "", budget=args.budget, title=Path(args.input).name, threads=args.threads)
    shown = min(len(cloud), args.budget)
    print(f"{args.output}: {shown} of {len(cloud)} points, {out.stat().st_size / 1e6:.1f} MB")
    return 0


# ------------------------------------------------------------------ main


OWN_COMMANDS = ("segment", "render", "demo", "colorize", "view")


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
    _add_colorize(sub)
    _add_view(sub)
    for name in CLI_MODULES if discover else ():
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        add = getattr(mod, "add_cli", None)
        if callable(add):
            add(sub)
    return parser


class _Interrupt:
    """SIGINT and SIGTERM handling for one command, installed by :func:`main`.

    The first Ctrl-C raises KeyboardInterrupt in the main thread after (1) marking the run
    interrupted, so that whatever exception it turns into on its way up (a reader or writer
    may wrap it) is reported as ``interrupted`` with exit code 130, (2) terminating the
    worker processes this process started (a process pool would otherwise finish every
    queued job before it shuts down), and (3) silencing stderr and logging, so that shutdown
    noise of pools and Dask clusters cannot add lines to the one this class prints. A second
    Ctrl-C exits at once. Worker processes started during the command are spawned with
    SIGINT blocked: a terminal Ctrl-C reaches the whole process group, and only this
    process should act on it. SIGTERM (``kill PID``, a job scheduler's time limit) takes the
    same path and ends with one ``terminated`` line and exit code 143.
    """

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, prog: str) -> None:
        self.prog = prog
        self.interrupted = False
        self.signum = signal.SIGINT
        self._err_fd: int | None = None
        self._old_handler: Any = None
        self._active = False

    def __enter__(self) -> _Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._old_handler = {sig: signal.signal(sig, self._handle) for sig in self._SIGNALS}
            self._active = True
            _spawn_children_without_sigint()
        return self

    def __exit__(self, *exc) -> bool:
        if self._active:
            for sig, old in self._old_handler.items():
                signal.signal(sig, old)
            self._active = False
        return False

    @property
    def exit_code(self) -> int:
        return EXIT_TERMINATED if self.signum == signal.SIGTERM else EXIT_INTERRUPTED

    def _handle(self, signum, frame) -> None:
        if self.interrupted:
            self.report()
            os._exit(self.exit_code)
        self.interrupted = True
        self.signum = signum
        self._silence()
        _terminate_children()
        raise KeyboardInterrupt

    def _silence(self) -> None:
        import logging

        logging.disable(logging.CRITICAL)
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        try:
            self._err_fd = os.dup(2)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
            os.close(devnull)
        except OSError:
            self._err_fd = None

    def report(self) -> None:
        """Print the one ``interrupted`` / ``terminated`` line (on the real stderr)."""
        word = "terminated" if self.signum == signal.SIGTERM else "interrupted"
        line = f"{self.prog}: {word}\n".encode()
        try:
            os.write(self._err_fd if self._err_fd is not None else 2, line)
        except OSError:
            pass


def _terminate_children() -> None:
    import multiprocessing

    for child in multiprocessing.active_children():
        try:
            child.terminate()
        except (OSError, ValueError, AttributeError):
            pass


_SPAWN_PATCHED = False


def _spawn_children_without_sigint() -> None:
    """Start multiprocessing's spawned children (process pools, Dask workers) with SIGINT
    blocked: the signal mask survives fork and exec, and the child interpreter keeps it."""
    global _SPAWN_PATCHED
    if _SPAWN_PATCHED:
        return
    from multiprocessing import util

    spawn = util.spawnv_passfds

    def spawnv_passfds_sigint_blocked(path, args, passfds):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            return spawn(path, args, passfds)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    util.spawnv_passfds = spawnv_passfds_sigint_blocked
    if hasattr(os, "register_at_fork"):  # fork-started children: ignore it there
        os.register_at_fork(after_in_child=_ignore_sigint_after_fork)
    _SPAWN_PATCHED = True


def _ignore_sigint_after_fork() -> None:
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError):
        pass


def _is_worker_failure(exc: BaseException) -> bool:
    """A process pool broken by a dead worker, or a Dask worker/cluster failure."""
    module = type(exc).__module__ or ""
    return type(exc).__name__ in ("BrokenProcessPool", "KilledWorker") or module.split(".")[0] in (
        "distributed",
        "tornado",
    )


def _error_message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = "overseg"
    guard = _Interrupt(prog)
    try:
        with guard:
            parser = build_parser(discover=_first_command(argv) not in OWN_COMMANDS)
            args = parser.parse_args(argv)
            if not getattr(args, "func", None):
                parser.print_help(sys.stderr)
                return EXIT_USAGE
            prog = guard.prog = f"overseg {args.command}"
            check = getattr(args, "check", None)
            if callable(check):
                check(args)
            rc = int(args.func(args) or 0)
        if guard.interrupted:
            guard.report()
            return guard.exit_code
        return rc
    except SystemExit:
        if guard.interrupted:
            guard.report()
            return guard.exit_code
        raise
    except BaseException as exc:
        if guard.interrupted or isinstance(exc, KeyboardInterrupt):
            guard.interrupted = True
            guard.report()
            return guard.exit_code
        if isinstance(exc, (CliError, InputError, MissingDependencyError, FileNotFoundError, IsADirectoryError, PermissionError)):
            print(f"{prog}: error: {_error_message(exc)}", file=sys.stderr)
            return EXIT_USAGE
        if _is_worker_failure(exc):
            print(f"{prog}: error: a worker process or the Dask cluster failed ({type(exc).__name__}: "
                  f"{_error_message(exc)}); no output was written", file=sys.stderr)
            return EXIT_FAILURE
        if isinstance(exc, MemoryError):
            print(f"{prog}: error: out of memory (try --tile-size for large scans)",
                  file=sys.stderr)
            return EXIT_FAILURE
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
