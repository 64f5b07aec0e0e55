"""The output folder of a streamed run: one run at a time (a lock file), and a full disk
reported as one clear error naming the file (never as a property of an input)."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = [
    "NoSpaceError",
    "no_space",
    "is_no_space",
    "open_ids",
    "FolderLock",
    "remove_stale_partials",
]

_FULL = (errno.ENOSPC, errno.EDQUOT)


class NoSpaceError(InputError):
    """The disk (or the quota) of an output or scratch file is full. Not a property of an
    input: nothing about the inputs is recorded, a re-run after freeing space goes on."""


def is_no_space(exc: BaseException | None, folder: str | os.PathLike | None = None) -> bool:
    """Whether ``exc`` (or an error among its causes and contexts) is a full disk; with
    ``folder``, also a writer error that hid the OS error while that folder has (almost) no
    free space left."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, NoSpaceError) or isinstance(exc, OSError) and exc.errno in _FULL:
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    if folder is not None:
        try:
            st = os.statvfs(folder)
            return st.f_bavail * st.f_frsize < (1 << 20)
        except (AttributeError, OSError):
            pass
    return False


def _message(path: str | os.PathLike) -> str:
    return f"{os.fspath(path)}: cannot write (no space left on device)"


@contextlib.contextmanager
def no_space(path: str | os.PathLike) -> Iterator[None]:
    """Turn a full disk met while writing ``path`` into one :class:`NoSpaceError`."""
    try:
        yield
    except NoSpaceError:
        raise
    except OSError as exc:
        if exc.errno in _FULL:
            raise NoSpaceError(_message(exc.filename or path)) from None
        raise


def open_ids(path: Path, n_points: int, dtype) -> np.ndarray:
    """A new memory-mapped ``.npy`` of ``n_points`` ids, all -1, with its blocks allocated
    first: a memory map of a sparse file on a full disk dies of SIGBUS at the first write."""
    with no_space(path):
        ids = np.lib.format.open_memmap(
            str(path), mode="w+", dtype=dtype, shape=(max(n_points, 1),)
        )
        size = os.path.getsize(path)
        fd = os.open(path, os.O_RDWR)
        try:
            _allocate(fd, size, path)
        except BaseException:
            del ids
            os.unlink(path)
            raise
        finally:
            os.close(fd)
    ids[:] = -1
    return ids


def _allocate(fd: int, size: int, path: Path) -> None:
    if hasattr(os, "posix_fallocate"):
        try:
            os.posix_fallocate(fd, 0, size)
            return
        except OSError as exc:
            if exc.errno in _FULL:
                raise NoSpaceError(_message(path)) from None
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
    st = os.statvfs(path.parent)  # no preallocation here: check the free space instead
    if st.f_bavail * st.f_frsize < size:
        raise NoSpaceError(_message(path))


class FolderLock:
    """An exclusive lock on an output folder's state (``fcntl.flock`` of a lock file), held
    for a whole run: a second run into the same folder refuses at once (``wait`` False) or
    waits for the first to finish. The lock goes with the process (also on SIGKILL)."""

    def __init__(self, path: Path, *, wait: bool = False, poll: float = 0.5):
        self.path, self.wait, self.poll = path, wait, poll
        self._fd: int | None = None

    def __enter__(self) -> FolderLock:
        import fcntl

        with no_space(self.path):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if not self.wait:
                        raise InputError(self._busy(fd)) from None
                    time.sleep(self.poll)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def _busy(self, fd: int) -> str:
        try:
            pid = os.pread(fd, 32, 0).decode().strip()
        except (OSError, UnicodeDecodeError):
            pid = ""
        who = f"another overseg run (pid {pid})" if pid.isdigit() else "another overseg run"
        return (
            f"{self.path.parent.parent}: {who} is writing into this output folder; "
            "wait for it to finish or choose another output"
        )

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None


_PARTIAL = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.partial$")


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


def remove_stale_partials(folder: Path, name: str | None = None) -> list[Path]:
    """Remove the ``.NAME.PID.partial`` temporaries (:func:`overseg.io.atomic.partial_path`)
    in ``folder`` whose writer process is gone (a run killed while writing): those of the
    file ``name``, or all of them (a folder of overseg's own state). Returns the removed
    paths; a live writer's temporary is kept."""
    removed = []
    try:
        entries = list(folder.iterdir()) if folder.is_dir() else []
    except OSError:
        return removed
    for entry in entries:
        m = _PARTIAL.match(entry.name)
        if m is None or name is not None and m.group("name") != name:
            continue
        if _pid_alive(int(m.group("pid"))):
            continue
        try:
            entry.unlink()
            removed.append(entry)
        except OSError:
            pass
    return removed
