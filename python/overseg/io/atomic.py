"""Atomic writes: every file overseg writes is first written under a temporary name next to
its target and renamed onto it only when complete, so a reader (or a rerun after a crash,
a full disk or Ctrl-C) never sees a partial file. This module holds the one rename."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "partial_path", "commit", "discard", "atomic_path", "atomic_write", "failure_reason",
]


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


def failure_reason(exc: BaseException, tmp: str | os.PathLike) -> str | None:
    """Why a write of the temporary ``tmp`` failed, in words, when the cause is the file
    system: the OS error among ``exc``'s causes (``No space left on device``, ``Permission
    denied``...), else, when a backend swallowed it (the LAZ compressor, numpy's short
    writes), a full disk or the file size limit (``ulimit -f``) found after the fact; None
    when the failure is not the file system's. Call it before :func:`discard`."""
    os_error = _os_error_in(exc)
    if os_error is not None and os_error.errno is not None:
        return os_error.strerror or str(os_error)
    found = _disk_limit_reached(Path(tmp))
    if found is None and os_error is not None:
        return str(os_error)
    return found


def _disk_limit_reached(tmp: Path) -> str | None:
    """Why writing ``tmp`` failed when a backend swallowed the OS error: the file size
    limit (``ulimit -f``) reached, or the disk full; None when neither."""
    try:
        size = tmp.stat().st_size
    except OSError:
        size = 0
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if limit != resource.RLIM_INFINITY and size + (1 << 16) >= limit:
            return f"File too large: the file size limit (ulimit -f) of {limit} bytes was reached"
    except (ImportError, OSError, ValueError):
        pass
    try:
        st = os.statvfs(tmp.parent)
        if st.f_bavail * st.f_frsize < (1 << 20):
            return "No space left on device"
    except (AttributeError, OSError):
        pass
    return None


def _os_error_in(exc: BaseException) -> OSError | None:
    """The OSError among ``exc``'s causes and contexts (backends wrap the file's own error)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None
