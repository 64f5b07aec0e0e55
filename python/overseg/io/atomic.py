"""Atomic writes: every file overseg writes is first written under a temporary name next to
its target and renamed onto it only when complete, so a reader (or a rerun after a crash,
a full disk or Ctrl-C) never sees a partial file. This module holds the one rename."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["partial_path", "commit", "discard", "atomic_path", "atomic_write"]


def partial_path(path: str | os.PathLike) -> Path:
    """The temporary name a write of ``path`` goes to: ``.NAME.PID.partial`` in the same
    folder (same file system, so the final rename is atomic; the PID tells a later run
    whether the writer is still alive)."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}.partial")


def commit(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Rename the finished temporary ``tmp`` onto ``path`` (atomic on POSIX)."""
    os.replace(tmp, path)


def discard(tmp: str | os.PathLike) -> None:
    """Remove a temporary left by a failed write; a missing file is fine."""
    try:
        os.unlink(tmp)
    except OSError:
        pass


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """``with atomic_path(target) as tmp:`` write ``tmp``; on a normal exit it becomes
    ``target``, on any exception (KeyboardInterrupt included) it is removed."""
    p = Path(path)
    tmp = partial_path(p)
    try:
        yield tmp
        commit(tmp, p)
    except BaseException:
        discard(tmp)
        raise


def atomic_write(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` on the temporary of ``path`` and rename it onto ``path`` when it
    returns; ``path`` is never a partial file. Returns ``path`` as a Path."""
    p = Path(path)
    with atomic_path(p) as tmp:
        write(tmp)
    return p
