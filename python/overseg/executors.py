"""Run independent tasks serially, on a local process pool or on Dask: :func:`run_tasks`.

One executor layer for every pipeline that fans work out (tiles of a scan, scenes of a
dataset). A task is ``fn(*args)``; results come back in task order whatever the completion
order, so callers stay deterministic.

Schedulers (the ``scheduler`` argument):

======================  ======================================================================
``"serial"``            in this process, one task after the other
``None``/"processes"    a ``concurrent.futures`` pool of spawned processes on this machine
``"dask"``              a ``distributed.LocalCluster`` of worker processes started here
``"tcp://HOST:PORT"``   a running Dask scheduler (also ``tls://``, ``inproc://``, ``HOST:PORT``)
``distributed.Client``  that client, used as is and left open
======================  ======================================================================

Defaults (:data:`DEFAULTS`): one worker per CPU core but never more workers than tasks, one
thread per worker, ``retries`` reruns of a failed task, a connect timeout for remote
schedulers. A task that raises :class:`overseg.errors.InputError` is not retried (bad input
fails the same way again); any other failure, including a worker process that dies, reruns
the task up to ``retries`` times. Dask is an optional dependency (``pip install
overseg[dask]``) imported only when a Dask scheduler is asked for.

Ctrl-C (KeyboardInterrupt) in the driver cancels the pending tasks and shuts the pool or
cluster down quietly before the interrupt propagates; pool workers ignore SIGINT so that they
print no tracebacks of their own.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from .errors import InputError
from .validation import SCHEDULER_WORDS, check_count, check_scheduler_address

__all__ = [
    "ExecutorDefaults",
    "DEFAULTS",
    "TaskFailure",
    "Scatter",
    "run_tasks",
    "check_scheduler",
    "check_scheduler_reachable",
    "default_workers",
]


@dataclass(frozen=True)
class ExecutorDefaults:
    """The settings every pipeline shares.

    Attributes
    ----------
    retries: reruns of a failed task (worker lost or an unexpected exception).
    connect_timeout: seconds to wait for a remote Dask scheduler.
    threads_per_worker: Dask / pool threads per worker process (kernels get their own
        ``threads`` argument from the caller).
    close_timeout: seconds allowed for a LocalCluster to shut down.
    """

    retries: int = 2
    connect_timeout: float = 30.0
    threads_per_worker: int = 1
    close_timeout: float = 30.0


DEFAULTS = ExecutorDefaults()


@dataclass
class TaskFailure:
    """What a task left when it failed for good (``errors="return"``): its index and error."""

    index: int
    error: BaseException

    def __str__(self) -> str:
        return f"{type(self.error).__name__}: {self.error}"


class Scatter:
    """Wrap a large task argument: Dask sends it to the workers once as data (``scatter``)
    instead of inside the task graph; the other executors pass the object itself."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value


def default_workers(n_tasks: int, workers: int | None = None) -> int:
    """``workers`` if given, else one per CPU core; never more than the tasks (at least 1)."""
    if workers is not None:
        return check_count(workers, "workers")
    return max(1, min(int(n_tasks), os.cpu_count() or 1))


def check_scheduler(scheduler: Any) -> str:
    """The kind of ``scheduler`` ("serial", "processes", "dask", "address", "client"), or an
    InputError naming what is accepted. Checks the form only: nothing is started."""
    if scheduler is None:
        return "processes"
    if isinstance(scheduler, str):
        s = check_scheduler_address(scheduler, "scheduler", words=SCHEDULER_WORDS)
        return s if s in SCHEDULER_WORDS else "address"
    try:
        from distributed import Client
    except ImportError:
        Client = None  # noqa: N806
    if Client is not None and isinstance(scheduler, Client):
        return "client"
    raise InputError(
        f"scheduler: expected None, 'serial', 'processes', 'dask', a Dask scheduler address or a "
        f"distributed.Client, got {type(scheduler).__name__}"
    )


def check_scheduler_reachable(scheduler: Any, timeout: float | None = None) -> None:
    """For a Dask scheduler address (``tcp://HOST:PORT``, ``tls://...``, ``HOST:PORT``):
    InputError at once when nothing answers on HOST:PORT, before any work is done (a
    connect that fails is otherwise retried by ``distributed`` for ``connect_timeout``
    seconds, after the caller's preparation ran). Other schedulers pass; ``inproc://`` and
    the ``ucx``/``ws`` transports are not probed. ``timeout``: seconds for the TCP connect
    (default ``DEFAULTS.connect_timeout``)."""
    import socket

    if check_scheduler(scheduler) != "address":
        return
    s = scheduler.strip()
    scheme, _, rest = s.rpartition("://")
    if scheme not in ("", "tcp", "tls"):
        return
    hostport = rest.split("/", 1)[0]
    host, _, port = hostport.rpartition(":")
    host = host.strip("[]")
    wait = DEFAULTS.connect_timeout if timeout is None else float(timeout)
    try:
        socket.create_connection((host, int(port)), timeout=wait).close()
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise InputError(
            f"scheduler: no Dask scheduler answers at {scheduler!r} ({reason})"
        ) from None


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise InputError(
            f"scheduler: Dask is not installed ({exc}); "
            'install it with pip install "overseg[dask]" '
            "or use scheduler='processes'"
        ) from None
    return distributed


def _retryable(exc: BaseException) -> bool:
    return not isinstance(exc, (InputError, KeyboardInterrupt, SystemExit))


def _unwrap(args: Sequence[Any]) -> tuple:
    return tuple(a.value if isinstance(a, Scatter) else a for a in args)


#: seconds between two checks of a pool worker that its driver is still alive
PARENT_POLL = 0.5


def _exit_when_orphaned(parent: int, poll: float) -> None:
    """Watch the driver process: when it is gone (SIGKILL, OOM killer) this worker is
    re-parented and ends itself at once, without cleanup (the task it runs is abandoned)."""
    while True:
        time.sleep(poll)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(parent: int, poll: float = PARENT_POLL) -> None:
    """Pool worker set-up: ignore SIGINT (the driver handles Ctrl-C and ends the pool) and
    exit when the driver dies. The multiprocessing resource tracker then exits as well: it
    stops when the last process holding its pipe (the driver and the workers) is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if os.getppid() != parent:  # the driver died before this worker started
        os._exit(1)
    threading.Thread(
        target=_exit_when_orphaned, args=(parent, poll), daemon=True, name="overseg-parent-watch"
    ).start()


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[Sequence[Any]],
    *,
    scheduler: Any = None,
    workers: int | None = None,
    retries: int | None = None,
    progress: bool = False,
    desc: str = "tasks",
    unit: str = "task",
    errors: str = "raise",
    on_done: Callable[[int, Any], None] | None = None,
) -> list:
    """Run ``fn(*task)`` for every task; the results in task order.

    Parameters
    ----------
    fn : a module-level function (it is pickled for the process pool and Dask).
    tasks : one argument tuple per task (wrap large arguments in :class:`Scatter`).
    scheduler : see the module docstring.
    workers : pool / LocalCluster size (default :func:`default_workers`).
    retries : reruns of a failed task (default ``DEFAULTS.retries``).
    progress : a tqdm bar of tasks done, on the driver.
    errors : "raise" (the first task that fails for good raises its error, after the other
        running tasks are cancelled) or "return" (its slot holds a :class:`TaskFailure`).
    on_done : called as ``on_done(index, result)`` in the driver as each task completes
        (a :class:`TaskFailure` with ``errors="return"``), e.g. to record progress on disk.
    """
    kind = check_scheduler(scheduler)
    if errors not in ("raise", "return"):
        raise InputError(f"errors: expected 'raise' or 'return', got {errors!r}")
    retries = check_count(DEFAULTS.retries if retries is None else retries, "retries", minimum=0)
    tasks = [tuple(t) for t in tasks]
    n_workers = default_workers(len(tasks), workers)
    results: list = [None] * len(tasks)
    if not tasks:
        return results

    from tqdm.auto import tqdm

    bar = tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress, leave=False)

    def finish(i: int, value: Any) -> None:
        if isinstance(value, TaskFailure) and errors == "raise":
            raise value.error
        results[i] = value
        if on_done is not None:
            on_done(i, value)
        bar.update(1)

    try:
        if kind == "serial":
            _run_serial(fn, tasks, int(retries), finish)
        elif kind == "processes":
            _run_pool(fn, tasks, int(retries), n_workers, finish)
        else:
            _run_dask(fn, tasks, int(retries), n_workers, scheduler, kind, finish)
    finally:
        bar.close()
    return results


def _run_serial(fn, tasks, retries, finish) -> None:
    for i, args in enumerate(tasks):
        for attempt in range(retries + 1):
            try:
                value = fn(*_unwrap(args))
                break
            except Exception as exc:  # noqa: BLE001 - recorded or re-raised by finish
                if attempt == retries or not _retryable(exc):
                    value = TaskFailure(i, exc)
                    break
        finish(i, value)


def _run_pool(fn, tasks, retries, n_workers, finish) -> None:
    import multiprocessing as mp

    attempts = [0] * len(tasks)
    pending = list(range(len(tasks)))
    while pending:
        # a worker process that dies breaks the whole pool: every unfinished task is charged
        # one attempt and resubmitted to a fresh pool
        ex = ProcessPoolExecutor(
            max_workers=n_workers,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(),),
        )
        futures = {}
        try:
            for i in pending:
                futures[ex.submit(fn, *_unwrap(tasks[i]))] = i
            waiting = set(futures)
            retry: list[int] = []
            broken = False
            while waiting:
                done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=lambda f: futures[f]):
                    i = futures[f]
                    exc = f.exception()
                    if exc is None:
                        finish(i, f.result())
                        continue
                    attempts[i] += 1
                    if isinstance(exc, BrokenProcessPool):
                        broken = True
                    if attempts[i] <= retries and _retryable(exc):
                        retry.append(i)
                    else:
                        finish(i, TaskFailure(i, exc))
                if broken:
                    for f in waiting:  # the pool is gone: everything still queued reruns
                        retry.append(futures[f])
                    waiting = set()
            pending = sorted(retry)
        except BaseException:
            _abandon_pool(ex)
            raise
        ex.shutdown(wait=True)


def _abandon_pool(ex: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel the queue and end its worker processes."""
    seen = dict(getattr(ex, "_processes", None) or {})
    ex.shutdown(wait=False, cancel_futures=True)
    seen.update(getattr(ex, "_processes", None) or {})  # a worker the pool started meanwhile
    procs = list(seen.values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


class _NotRetried:
    """An InputError a Dask task returned instead of raising, so that Dask does not rerun it."""

    def __init__(self, error: InputError) -> None:
        self.error = error


def _dask_call(fn, *args):
    try:
        return fn(*args)
    except InputError as exc:
        return _NotRetried(exc)


def _run_dask(fn, tasks, retries, n_workers, scheduler, kind, finish) -> None:
    import logging

    distributed = _import_distributed()
    cluster = client = None
    if kind == "client":
        client = scheduler
    elif kind == "dask":
        cluster = distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=DEFAULTS.threads_per_worker,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(scheduler.strip(), timeout=f"{DEFAULTS.connect_timeout}s")
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"scheduler: cannot connect to a Dask scheduler at {scheduler!r} ({exc})"
            ) from None
    futures: dict = {}
    try:
        tag = uuid.uuid4().hex[:8]
        name = getattr(fn, "__name__", "task")
        for i, args in enumerate(tasks):
            # a list of one: scatter would split a dict or list into one future per item
            sent = tuple(
                client.scatter([a.value], hash=False)[0] if isinstance(a, Scatter) else a
                for a in args
            )
            # Dask reruns a task whose worker died (up to distributed.scheduler.allowed-failures)
            # and, with retries=, one that raised
            fut = client.submit(
                _dask_call, fn, *sent, key=f"overseg-{name}-{tag}-{i}", pure=False, retries=retries
            )
            futures[fut] = i
        for fut in distributed.as_completed(list(futures)):
            i = futures[fut]
            try:
                value = fut.result()
            except Exception as exc:  # noqa: BLE001 - task error or worker lost for good
                value = TaskFailure(i, exc)
            if isinstance(value, _NotRetried):
                value = TaskFailure(i, value.error)
            finish(i, value)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        if kind != "client":
            try:
                client.close(timeout=DEFAULTS.close_timeout)
            except Exception:  # noqa: BLE001 - teardown of a cluster that is going away anyway
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=DEFAULTS.close_timeout)
            except Exception:  # noqa: BLE001
                pass
