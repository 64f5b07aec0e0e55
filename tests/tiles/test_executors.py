"""overseg.executors: the same results in task order on every scheduler, retries, errors."""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import pytest
from overseg import InputError
from overseg.executors import Scatter, TaskFailure, check_scheduler, default_workers, run_tasks


def square(x):
    return x * x


def flaky(marker, x):
    """Fails on the first call for a marker file that does not exist yet, then succeeds."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        raise RuntimeError("transient failure")
    return x + 1


def die_once(marker, x):
    """Kills its own worker process the first time (a lost worker), then succeeds."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(3)
    return -x


def bad_input(x):
    raise InputError(f"bad {x}")


def sum_array(a):
    return int(sum(a))


@pytest.mark.parametrize("scheduler", ["serial", "processes"])
def test_results_in_task_order(scheduler):
    done = []
    out = run_tasks(
        square,
        [(i,) for i in range(7)],
        scheduler=scheduler,
        workers=2,
        on_done=lambda i, v: done.append(i),
    )
    assert out == [i * i for i in range(7)]
    assert sorted(done) == list(range(7))
    assert run_tasks(square, [], scheduler=scheduler) == []
    assert run_tasks(sum_array, [(Scatter([1, 2, 3]),)], scheduler=scheduler) == [6]


@pytest.mark.parametrize("scheduler", ["serial", "processes"])
def test_failed_task_is_retried(tmp_path, scheduler):
    out = run_tasks(
        flaky,
        [(str(tmp_path / f"m{i}"), i) for i in range(3)],
        scheduler=scheduler,
        workers=2,
        retries=1,
    )
    assert out == [1, 2, 3]
    for p in tmp_path.iterdir():
        p.unlink()
    with pytest.raises(RuntimeError, match="transient"):
        run_tasks(flaky, [(str(tmp_path / "m"), 0)], scheduler=scheduler, retries=0)


def test_lost_pool_worker_is_replaced(tmp_path):
    # only task 1 kills its worker; the tasks the broken pool took down with it rerun too
    for i in (0, 2, 3):
        (tmp_path / f"m{i}").touch()
    tasks = [(str(tmp_path / f"m{i}"), i) for i in range(4)]
    assert run_tasks(die_once, tasks, scheduler="processes", workers=2, retries=1) == [
        0,
        -1,
        -2,
        -3,
    ]


def test_input_errors_are_not_retried_and_can_be_returned(tmp_path):
    calls = tmp_path / "calls"

    out = run_tasks(bad_input, [(1,), (2,)], scheduler="serial", errors="return", retries=5)
    assert all(isinstance(o, TaskFailure) for o in out)
    assert [o.index for o in out] == [0, 1] and "bad 2" in str(out[1])
    with pytest.raises(InputError, match="bad 1"):
        run_tasks(bad_input, [(1,)], scheduler="processes")
    assert not calls.exists()


def test_bad_scheduler_and_workers():
    for bad in ("nonsense", "tcp://", "http//x", ""):
        with pytest.raises(InputError, match="scheduler"):
            check_scheduler(bad)
    with pytest.raises(InputError, match="scheduler"):
        run_tasks(square, [(1,)], scheduler=42)
    assert check_scheduler("tcp://10.0.0.1:8786") == "address"
    assert check_scheduler("localhost:8786") == "address"
    assert check_scheduler(None) == "processes"
    with pytest.raises(InputError, match="workers"):
        default_workers(3, 0)
    assert default_workers(1) == 1 and default_workers(5, 3) == 3
    with pytest.raises(InputError, match="retries"):
        run_tasks(square, [(1,)], scheduler="serial", retries=-1)
    # one vocabulary (overseg.validation): a count that is a float is refused, also 3.0
    for name, call in (
        ("workers", lambda: default_workers(3, 2.0)),
        ("retries", lambda: run_tasks(square, [(1,)], scheduler="serial", retries=1.0)),
    ):
        with pytest.raises(InputError, match=name):
            call()
    with pytest.raises(InputError, match="scheduler"):
        check_scheduler("tcp://host")  # no port
    with pytest.raises(InputError, match="errors"):
        run_tasks(square, [(1,)], scheduler="serial", errors="ignore")


def test_dask_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(InputError, match=r"overseg\[dask\]"):
        run_tasks(square, [(1,)], scheduler="dask")
    assert run_tasks(square, [(3,)], scheduler="serial") == [9]


def test_unreachable_scheduler_is_an_input_error(monkeypatch):
    pytest.importorskip("distributed")
    import overseg.executors as ex

    monkeypatch.setattr(ex, "DEFAULTS", ex.ExecutorDefaults(connect_timeout=1.0))
    with pytest.raises(InputError, match="cannot connect"):
        run_tasks(square, [(1,)], scheduler="tcp://127.0.0.1:9")


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            assert run_tasks(square, [(i,) for i in range(5)], scheduler=client) == [0, 1, 4, 9, 16]
            assert run_tasks(flaky, [(str(tmp_path / "m"), 1)], scheduler=client, retries=1) == [2]
            out = run_tasks(bad_input, [(1,)], scheduler=client, retries=3, errors="return")
            assert isinstance(out[0], TaskFailure) and isinstance(out[0].error, InputError)
            assert run_tasks(sum_array, [(Scatter([4, 5]),)], scheduler=client) == [9]


def slow_square(x):
    import time

    time.sleep(0.5)
    return x * x


def test_interrupt_shuts_the_pool_down():
    import multiprocessing as mp

    def stop(i, v):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tasks(
            slow_square, [(i,) for i in range(8)], scheduler="processes", workers=2, on_done=stop
        )
    deadline = time.monotonic() + 10.0  # terminated workers exit asynchronously
    while [p for p in mp.active_children() if p.is_alive()] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [p for p in mp.active_children() if p.is_alive()] == []  # no worker left behind


_DRIVER = """
import os, sys, time
from overseg.executors import run_tasks


def hold(folder, i):
    open(os.path.join(folder, f"worker{i}.{os.getpid()}"), "w").close()
    time.sleep(120)
    return i


if __name__ == "__main__":
    run_tasks(hold, [(sys.argv[1], i) for i in range(2)], scheduler="processes", workers=2)
"""


def _gone(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_pool_workers_exit_when_the_driver_is_killed(tmp_path):
    """Issue 23 defect 8: after SIGKILL of the driver, its pool workers (and the
    multiprocessing resource tracker) notice and exit within seconds instead of running on
    as orphans."""
    import signal
    import subprocess

    psutil = pytest.importorskip("psutil")
    from conftest import subprocess_env

    script = tmp_path / "driver.py"
    script.write_text(_DRIVER)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path)],
        env=subprocess_env(),
        cwd=tmp_path,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 90
        while len(list(tmp_path.glob("worker*"))) < 2:
            assert time.time() < deadline and proc.poll() is None, "the workers did not start"
            time.sleep(0.2)
        workers = [int(p.name.split(".")[1]) for p in tmp_path.glob("worker*")]
        children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        assert set(workers) <= set(children)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.time() + 10
        while not all(_gone(p) for p in children) and time.time() < deadline:
            time.sleep(0.2)
        left = [p for p in children if not _gone(p)]
        assert not left, f"processes left running after the driver was killed: {left}"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of the test's session
        except (ProcessLookupError, PermissionError):
            pass


def test_unreachable_scheduler_is_refused_before_any_work(tmp_path):
    """Issue 23 defect 22: a Dask address where nothing listens fails at once, before the
    streamed run spills its scratch copy (not after distributed's 30 s connect timeout)."""
    import socket

    from overseg import io
    from overseg.executors import check_scheduler_reachable
    from overseg.tiles import STATE_DIR, segment_files

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(InputError, match="no Dask scheduler answers"):
        check_scheduler_reachable(address)
    check_scheduler_reachable("serial")
    rng = np.random.default_rng(0)
    io.write(tmp_path / "a.las", io.PointCloud(rng.uniform(0, 30, (2000, 3)), {}))
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="no Dask scheduler answers"):
        segment_files(
            tmp_path / "a.las", tmp_path / "out", 50, tile_size=10.0, scheduler=address, model=None
        )
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "out" / STATE_DIR / "scan" / "points").exists()
