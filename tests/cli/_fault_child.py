"""Run ``overseg`` with one fault injected at a named point (driven by tests/test_faults.py).

Usage: ``python tests/cli/_fault_child.py ARGS...`` with ``OVERSEG_FAULT=ACTION:POINT``:

ACTION  ``sigint`` (SIGINT to this process group, as a terminal Ctrl-C sends it),
        ``sigterm`` (SIGTERM to the main ``overseg`` process only, as ``kill PID`` or a
        batch scheduler's time limit sends it; from a tile job: to its parent),
        ``sigkill`` (SIGKILL to this process) or ``sigkill-parent`` (SIGKILL to the
        parent process: from a worker, the main ``overseg`` process);
POINT   ``read`` (inside the file reader), ``cluster`` (at the clustering kernel),
        ``write`` (after the first bytes of the output file reached the disk),
        ``tile`` (inside a tile job; with ``sigkill`` only the first job's worker
        process is killed, once: ``OVERSEG_FAULT_MARK`` names the marker file).

Spawned worker processes import this file as ``__mp_main__``, so the tile patch applies
in them as well.
"""

from __future__ import annotations

import os
import signal
import sys

ACTION, _, POINT = os.environ.get("OVERSEG_FAULT", "").partition(":")
SIGNALS = {
    "sigint": signal.SIGINT,
    "sigterm": signal.SIGTERM,
    "sigkill": signal.SIGKILL,
    "sigkill-parent": signal.SIGKILL,
}
_MAIN_PID = int(
    os.environ.setdefault("OVERSEG_FAULT_MAIN_PID", str(os.getpid()))
)  # inherited by workers


def fire() -> None:
    sig = SIGNALS[ACTION]
    if ACTION == "sigkill-parent":
        os.kill(os.getppid(), sig)
    elif ACTION == "sigterm":
        os.kill(_MAIN_PID, sig)
    elif sig == signal.SIGINT:
        os.killpg(os.getpgrp(), sig)  # every process of the group, like a terminal
    else:
        os.kill(os.getpid(), sig)


class _FireOnWrite:
    """A file wrapper that fires after the first ``after`` bytes were written."""

    def __init__(self, f, after: int = 256) -> None:
        self._f, self._after, self._count, self._fired = f, after, 0, False

    def write(self, data) -> int:
        n = self._f.write(data)
        self._count += len(data)
        if not self._fired and self._count >= self._after:
            self._fired = True
            self._f.flush()
            fire()
        return n

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._f.close()

    def __getattr__(self, name):
        return getattr(self._f, name)


def _patch_write() -> None:
    import builtins

    from overseg import io

    real_open = builtins.open

    def wrap(writer):
        def writer_firing(tmp, *args):
            def open_firing(file, mode="r", *a, **k):
                f = real_open(file, mode, *a, **k)
                return _FireOnWrite(f) if str(file) == str(tmp) and "w" in mode else f

            builtins.open = open_firing
            try:
                return writer(tmp, *args)
            finally:
                builtins.open = real_open

        return writer_firing

    for fmt, writer in list(io.dispatch.WRITERS.items()):
        io.dispatch.WRITERS[fmt] = wrap(writer)


def _patch_read() -> None:
    from overseg import io

    def wrap(reader):
        def reader_firing(p):
            fire()
            return reader(p)

        return reader_firing

    for fmt, reader in list(io.dispatch.READERS.items()):
        io.dispatch.READERS[fmt] = wrap(reader)


def _patch_cluster() -> None:
    from overseg import ops

    real = ops.cluster_superpoints

    def cluster_firing(*a, **k):
        fire()
        return real(*a, **k)

    ops.cluster_superpoints = cluster_firing


_REAL_TILE = None


def segment_tile_firing(*a, **k):
    """tiles.pass1.tile_task (a tile job) that fires first (module-level: pickled by name)."""
    mark = os.environ.get("OVERSEG_FAULT_MARK")
    if ACTION == "sigkill" and mark:
        try:
            fd = os.open(mark, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return _REAL_TILE(*a, **k)  # killed once already: this is the retry
        os.close(fd)
    fire()
    return _REAL_TILE(*a, **k)


def _patch_tile() -> None:
    global _REAL_TILE
    from overseg.tiles import pass1

    _REAL_TILE = pass1.tile_task
    pass1.tile_task = segment_tile_firing


PATCHES = {
    "read": _patch_read,
    "cluster": _patch_cluster,
    "write": _patch_write,
    "tile": _patch_tile,
}

if ACTION in SIGNALS and POINT in PATCHES:
    PATCHES[POINT]()

if __name__ == "__main__":
    from overseg.cli import main

    sys.exit(main(sys.argv[1:]))
