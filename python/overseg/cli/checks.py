"""Pre-flight checks of the paths a command reads and writes, before any work starts.

:func:`check_outputs` is run by :func:`overseg.cli.main` on the :class:`~overseg.cli.command.Output`
list every command declares: a known format for the kind of file, a writable folder, no
output that is one of the inputs (unless ``--overwrite``), and no two outputs on the same
path. Outputs are written under a temporary ``.NAME.PID.partial`` name and renamed when
complete (:mod:`overseg.io.atomic`); the temporaries a killed run left are removed here.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import io
from ..errors import InputError
from ..executors import check_scheduler_reachable
from ..io import atomic
from ..io.atomic import atomic_write, partial_path
from ..render import save_png as write_png
from ..validation import SCHEDULER_WORDS, check_scheduler_address, usable_cores
from .command import Input, Output
from .common import CliError, warn_line

__all__ = [
    "remove_stale_partials",
    "same_file",
    "check_writable_dir",
    "check_output_file",
    "check_output_folder",
    "check_input_file",
    "check_input_folder",
    "check_inputs",
    "check_outputs",
    "check_model_arg",
    "check_scheduler",
    "check_scheduler_answers",
    "cap_threads",
    "write_whole",
    "save_png",
]

_PICTURE_EXTENSIONS = (".png",)


def remove_stale_partials(path: str | os.PathLike) -> list[Path]:
    """Remove the ``.NAME.PID.partial`` temporaries of output ``path`` whose writer process
    is gone (a run that was killed while writing); returns the removed paths
    (:func:`overseg.io.atomic.remove_stale_partials` for the file's folder and name)."""
    p = Path(path)
    return atomic.remove_stale_partials(p.parent, p.name)


def same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name the same file (existing or not)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _require(p: Path, is_dir: bool, mode: int, missing: str, other_kind: str, denied: str):
    """CliError with the first message that applies: ``p`` does not exist, is a folder where
    a file is wanted or the reverse, or lacks ``mode`` access (:func:`os.access`)."""
    if not p.exists():
        raise CliError(missing)
    if p.is_dir() != is_dir:
        raise CliError(other_kind)
    if not os.access(p, mode):
        raise CliError(denied)


def check_writable_dir(folder: Path, option: str, target: Path) -> None:
    """``folder`` exists, is a folder and a file can be created in it (for ``target``)."""
    why = f"{option}: cannot write {target}:"
    _require(folder, True, os.W_OK | os.X_OK, f"{why} folder {folder} does not exist",
             f"{why} {folder} is not a folder", f"{why} folder {folder} is not writable")
    # access() says yes to root on read-only mounts: create (and remove) the temporary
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


def _check_cloud_format(p: Path, option: str, superpoints: bool) -> None:
    try:
        fmt = io.detect_format(p, head=b"")
    except InputError:
        known = ", ".join(sorted(io.FORMATS))
        ext = p.suffix or "(no extension)"
        raise CliError(
            f"{option}: {p}: unknown output format {ext!r}; expected one of {known}"
        ) from None
    if superpoints and fmt == "kitti":
        raise CliError(
            f"{option}: {p}: KITTI .bin holds only x, y, z, intensity and cannot store "
            "superpoint ids; write .laz, .ply, .npz or .csv"
        )


def check_output_file(
    path: str | os.PathLike,
    option: str,
    *,
    kind: str = "cloud",
    inputs: Sequence[str | os.PathLike] = (),
    overwrite_inputs: bool = False,
    superpoints: bool = True,
    make_parents: bool = False,
) -> Path:
    """Validate an output file before any work: its format is known (``kind`` "cloud": a
    point cloud extension, "png": a picture, "html": a page, "npz": a NumPy archive, "file":
    any), its folder exists (``make_parents``: its nearest existing ancestor) and is
    writable, it is not a folder and not one of ``inputs`` (unless ``overwrite_inputs``).
    Removes the stale temporaries a killed earlier run left for it."""
    p = Path(path)
    if kind == "png":
        if p.suffix.lower() not in _PICTURE_EXTENSIONS:
            raise CliError(
                f"{option}: {p}: a picture is written as PNG; expected a .png file name"
            )
    elif kind == "html":
        if p.suffix.lower() not in (".html", ".htm"):
            raise CliError(
                f"{option}: {p}: the view is one HTML page; expected a .html file name"
            )
    elif kind == "npz":
        if p.suffix.lower() != ".npz":
            raise CliError(f"{option}: expected a .npz path, got {str(path)!r}")
    elif kind == "cloud":
        _check_cloud_format(p, option, superpoints)
    if p.is_dir():
        raise CliError(f"{option}: {p} is a folder; expected a file name")
    folder = p.parent if str(p.parent) else Path(".")
    if make_parents:
        folder = _existing_ancestor(folder)
    check_writable_dir(folder, option, p)
    for src in inputs:
        if same_file(p, Path(src)) and not overwrite_inputs:
            raise CliError(
                f"{option}: {p} is the input file; refusing to replace it (pass --overwrite "
                "to replace it when the run succeeds)"
            )
    remove_stale_partials(p)
    return p


def _existing_ancestor(folder: Path) -> Path:
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def check_output_folder(
    path: str | os.PathLike,
    option: str,
    *,
    inputs: Sequence[str | os.PathLike] = (),
    overwrite_inputs: bool = False,
    files: Sequence[str] = (),
    make_parents: bool = False,
) -> Path:
    """Validate an output folder before any work: not a file; it or (``make_parents``: its
    nearest existing ancestor; else its parent) is a writable folder; not the folder of one
    of ``inputs`` (unless ``overwrite_inputs``). Removes the stale temporaries of ``files``
    (names inside it) that a killed earlier run left."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        if make_parents:
            raise CliError(f"{option}: {out} exists and is not a folder")
        raise CliError(
            f"{option}: {out} is a file; several inputs are written into a folder "
            "(one output per input)"
        )
    if make_parents:
        if out.is_dir():
            check_writable_dir(out, option, out / (files[0] if files else "x"))
        else:
            check_writable_dir(_existing_ancestor(out.parent), option, out)
    else:
        parent = out if out.is_dir() else out.parent
        missing = f"{option}: folder {parent} does not exist"
        _require(parent, True, os.W_OK, missing, missing,
                 f"{option}: folder {parent} is not writable")
    if any(same_file(out, Path(q).parent) for q in inputs) and not overwrite_inputs:
        raise CliError(
            f"{option}: {out} is the folder of the inputs; write into another folder "
            "(or pass --overwrite)"
        )
    if out.is_dir():
        for name in files:
            remove_stale_partials(out / name)
    return out


def check_input_file(path: str, option: str = "IN") -> None:
    """``path`` is an existing, readable file (not a folder)."""
    _require(Path(path), False, os.R_OK, f"{path}: no such file",
             f"{path}: is a folder, expected a point cloud file",
             f"{path}: not readable (permission denied)")


def check_input_folder(path: str, option: str = "DIR") -> None:
    """``path`` is an existing, readable folder."""
    _require(Path(path), True, os.R_OK | os.X_OK, f"{path}: no such folder",
             f"{path}: is not a folder", f"{path}: not readable (permission denied)")


def check_inputs(inputs: Sequence[Input]) -> None:
    """Every declared input exists and is readable: kind "file" a file, "dir" a folder;
    "any" is not checked here (the command or the library reports it)."""
    for item in inputs:
        if item.kind == "file":
            check_input_file(item.path, item.option)
        elif item.kind == "dir":
            check_input_folder(item.path, item.option)


def _target(out: Output) -> Path:
    return Path(out.path)


def check_outputs(outputs: Sequence[Output], inputs: Sequence[Input] = ()) -> None:
    """The declared outputs of one run, the same way for every command: no two on one path,
    then each checked with :func:`check_output_file` / :func:`check_output_folder` against
    the run's inputs."""
    seen: list[Output] = []
    for out in outputs:
        for earlier in seen:
            if same_file(_target(out), _target(earlier)):
                raise CliError(
                    f"{out.option}: {out.path} is also the {earlier.option} output; "
                    "the two outputs would collide"
                )
        seen.append(out)
    sources = [i.path for i in inputs]
    for out in outputs:
        if out.kind == "dir":
            check_output_folder(out.path, out.option, inputs=sources,
                                overwrite_inputs=out.overwrite_inputs, files=out.files,
                                make_parents=out.make_parents)
        else:
            check_output_file(out.path, out.option, kind=out.kind, inputs=sources,
                              overwrite_inputs=out.overwrite_inputs,
                              superpoints=out.superpoints, make_parents=out.make_parents)


def check_model_arg(model: Any) -> None:
    if isinstance(model, str) and model != "default" and not os.path.exists(model):
        raise CliError(
            f"--model: {model}: no such checkpoint (use 'default', 'none' or a checkpoint path)"
        )


def check_scheduler(value: str | None, option: str = "--scheduler") -> str | None:
    """``--scheduler``: None, processes, serial, dask or a Dask scheduler address
    (:func:`overseg.validation.check_scheduler_address`; the form only)."""
    if value is None:
        return None
    try:
        return check_scheduler_address(value, option, words=SCHEDULER_WORDS)
    except InputError as exc:
        raise CliError(str(exc)) from None


def check_scheduler_answers(value: str | None, option: str = "--scheduler") -> None:
    """A ``--scheduler`` address must answer before any work starts
    (:func:`overseg.executors.check_scheduler_reachable`: a TCP connect, refused at once
    where nothing listens); scheduler words pass."""
    if value is None:
        return
    try:
        check_scheduler_reachable(value)
    except InputError as exc:
        raise CliError(f"{option}: {str(exc).removeprefix('scheduler: ')}") from None


def cap_threads(args, option: str = "--threads") -> None:
    """Cap ``args.threads`` at the usable core count, with one warning line."""
    threads = getattr(args, "threads", None)
    if isinstance(threads, int) and threads > usable_cores():
        cores = usable_cores()
        warn_line(f"{option} {threads} exceeds the {cores} usable cores; using {cores}")
        args.threads = cores


def write_whole(path: str | os.PathLike, write: Any) -> Path:
    """Call ``write(tmp)`` on a temporary ``.NAME.PID.partial`` next to ``path`` and rename
    it to ``path`` when it returns, so ``path`` is never a partial file."""
    return atomic_write(path, write)


def save_png(image, path: str | os.PathLike) -> Path:
    """Write an RGB image as PNG, whole or not at all."""

    def write(tmp: Path) -> None:
        try:
            write_png(image, tmp)
        except OSError as exc:
            raise CliError(f"{path}: cannot write ({exc.strerror or exc})") from None

    return write_whole(path, write)
