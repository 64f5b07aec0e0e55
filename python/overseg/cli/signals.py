"""SIGINT and SIGTERM during a command: one line, exit code 130 / 143, no worker left.

:class:`Interrupt` is installed by :func:`overseg.cli.main` around every command.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
from typing import Any

__all__ = ["Interrupt", "EXIT_FAILURE", "EXIT_USAGE", "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


class Interrupt:
    """SIGINT and SIGTERM handling for one command, installed by :func:`overseg.cli.main`.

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

    def __enter__(self) -> Interrupt:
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
    from multiprocessing import util  # a submodule: loaded when first used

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
