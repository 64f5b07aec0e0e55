"""Fault injection: `overseg segment` interrupted (SIGINT), killed (SIGKILL), out of disk
(RLIMIT_FSIZE), writing where it cannot, and losing a worker process, on the serial,
process-pool and Dask executors.

Each scenario runs tests/cli/_fault_child.py (the CLI with one fault injected at a named point)
in its own session, so that SIGINT can go to the whole process group the way a terminal
Ctrl-C does. After each: the exit code is the documented one, stderr is one line, no file
exists under the output name unless it is complete, the input is byte-identical, and the
next run (in this process) leaves no temporary behind and writes a complete output. The
scenarios run concurrently in one module fixture to keep the suite short.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import subprocess_env
from overseg import cli, io, synthetic

CHILD = Path(__file__).with_name("_fault_child.py")
N_POINTS = 3000
TILED = ["--tile-size", "20", "--halo", "2"]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fsize_limit(limit: int):
    def set_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return set_limit


PROCESSES = [*TILED, "--scheduler", "processes", "--workers", "2"]
DASK = [*TILED, "--scheduler", "dask", "--workers", "1"]


def _fault(fault: str, extra: list[str] = ()) -> tuple:
    """A scenario that injects ``fault`` into a run writing out.laz."""
    return (fault, list(extra), "out.laz", {})


# name -> (fault, extra arguments, output name, subprocess options)
SCENARIOS = {
    "sigint-read": _fault("sigint:read"),
    "sigint-cluster": _fault("sigint:cluster"),
    "sigint-write": _fault("sigint:write"),
    "sigterm-cluster": _fault("sigterm:cluster"),
    "sigterm-write": _fault("sigterm:write"),
    "sigterm-processes": _fault("sigterm:tile", PROCESSES),
    "sigkill-write": _fault("sigkill:write"),
    "sigkill-cluster": _fault("sigkill:cluster"),
    "sigint-processes": _fault("sigint:tile", PROCESSES),
    "worker-killed-processes": _fault("sigkill:tile", PROCESSES),
    "sigint-dask": _fault("sigint:tile", DASK),
    "full-disk": ("", [], "out.laz", {"preexec_fn": _fsize_limit(8192)}),
    "unwritable-output": ("", [], "/proc/out.laz", {}),
    "output-is-input": ("", [], "in.las", {}),
}


def _args(output: str, extra: list[str]) -> list[str]:
    return ["segment", "in.las", "-o", output, "-q", "--model", "none", "--threads", "1", *extra]


def _run_child(folder: Path, output: str, extra: list[str], env: dict, **options):
    """The fault child's ``overseg segment`` in ``folder``, in a process group of its own."""
    return subprocess.run(
        [sys.executable, str(CHILD), *_args(output, extra)],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        start_new_session=True,
        **options,
    )


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fault-source")
    cloud = synthetic.generate_scene("urban", n_points=N_POINTS, seed=3)
    return io.write(folder / "in.las", cloud)


def _run_scenario(name: str, folder: Path, source: Path) -> dict:
    fault, extra, output, options = SCENARIOS[name]
    folder.mkdir()
    shutil.copy(source, folder / "in.las")
    env = subprocess_env(OVERSEG_FAULT=fault, OVERSEG_FAULT_MARK=str(folder / "killed-once"))
    env.pop("OVERSEG_MAX_THREADS", None)
    t0 = time.perf_counter()
    proc = _run_child(folder, output, extra, env, **options)
    time.sleep(0.2)  # let a killed process group finish dying before the folder is inspected
    return {
        "rc": proc.returncode,
        "stderr": proc.stderr,
        "stdout": proc.stdout,
        "seconds": time.perf_counter() - t0,
        "files": sorted(p.name for p in folder.iterdir()),
        "folder": folder,
    }


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory, source) -> dict:
    root = tmp_path_factory.mktemp("faults")
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {
            name: pool.submit(_run_scenario, name, root / name, source) for name in SCENARIOS
        }
        return {name: f.result() for name, f in futures.items()}


def _one_line(res: dict) -> str:
    lines = [ln for ln in res["stderr"].splitlines() if ln.strip()]
    assert len(lines) == 1, res["stderr"]
    assert "Traceback" not in res["stderr"]
    return lines[0]


def _partials(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.endswith(".partial")]


def _next_run_is_clean(res: dict, source: Path, capsys) -> None:
    """The input is untouched; a new run removes stale temporaries and writes a whole file."""
    folder = res["folder"]
    assert _sha(folder / "in.las") == _sha(source)
    rc = cli.main(
        [
            "segment",
            str(folder / "in.las"),
            "-o",
            str(folder / "out.laz"),
            "-q",
            "--model",
            "none",
            "--threads",
            "1",
        ]
    )
    capsys.readouterr()
    assert rc == 0
    assert _partials(folder) == []
    back = io.read(folder / "out.laz")
    assert len(back) == N_POINTS and "superpoint" in back.attributes
    assert _sha(folder / "in.las") == _sha(source)


@pytest.mark.parametrize(
    "name", ["sigint-read", "sigint-cluster", "sigint-write", "sigint-processes", "sigint-dask"]
)
def test_sigint_exits_130_with_one_line_and_no_output(outcomes, source, capsys, name):
    res = outcomes[name]
    assert res["rc"] == cli.EXIT_INTERRUPTED, res
    assert _one_line(res) == "overseg segment: interrupted"
    assert "out.laz" not in res["files"]
    assert _partials(res["folder"]) == []  # an interrupted write removes its own temporary
    _next_run_is_clean(res, source, capsys)


@pytest.mark.parametrize("name", ["sigterm-cluster", "sigterm-write", "sigterm-processes"])
def test_sigterm_exits_143_with_one_line_and_no_output(outcomes, source, capsys, name):
    """SIGTERM to the main process only (kill PID, a scheduler's time limit): the same clean
    stop as Ctrl-C, its worker processes terminated, exit 143."""
    res = outcomes[name]
    assert res["rc"] == cli.EXIT_TERMINATED, res
    assert _one_line(res) == "overseg segment: terminated"
    assert "out.laz" not in res["files"]
    assert _partials(res["folder"]) == []
    _next_run_is_clean(res, source, capsys)


@pytest.mark.parametrize("name", ["sigkill-write", "sigkill-cluster"])
def test_sigkill_leaves_no_output_and_the_next_run_removes_the_temporary(
    outcomes, source, capsys, name
):
    res = outcomes[name]
    assert res["rc"] == -signal.SIGKILL, res
    assert "out.laz" not in res["files"]
    if name == "sigkill-write":
        stale = _partials(res["folder"])
        assert len(stale) == 1 and stale[0].startswith(".out.laz.")  # killed mid-write
        assert (res["folder"] / stale[0]).stat().st_size > 0
    _next_run_is_clean(res, source, capsys)


def test_worker_killed_in_a_process_pool(outcomes, source, capsys):
    # the executor rebuilds the pool and reruns the unfinished tiles: the job completes
    # with every point, and the ids equal a run without the fault
    res = outcomes["worker-killed-processes"]
    assert res["rc"] == 0, res
    assert "Traceback" not in res["stderr"]
    assert "out.laz" in res["files"] and _partials(res["folder"]) == []
    back = io.read(res["folder"] / "out.laz")
    assert len(back) == N_POINTS
    folder = res["folder"]
    rc = cli.main(
        [
            "segment",
            str(folder / "in.las"),
            "-o",
            str(folder / "clean.laz"),
            "-q",
            "--model",
            "none",
            "--threads",
            "1",
            *TILED,
            "--scheduler",
            "serial",
            "--fresh",
        ]
    )
    capsys.readouterr()
    assert rc == 0
    np.testing.assert_array_equal(
        io.read(folder / "clean.laz").attributes["superpoint"], back.attributes["superpoint"]
    )
    assert _sha(folder / "in.las") == _sha(source)


def test_full_disk_is_one_line_and_leaves_nothing(outcomes, source, capsys):
    res = outcomes["full-disk"]
    assert res["rc"] == cli.EXIT_USAGE, res
    line = _one_line(res)
    assert "out.laz: cannot write" in line and "File too large" in line
    assert "out.laz" not in res["files"] and _partials(res["folder"]) == []
    _next_run_is_clean(res, source, capsys)


def test_unwritable_output_fails_before_any_work(outcomes):
    res = outcomes["unwritable-output"]
    assert res["rc"] == cli.EXIT_USAGE, res
    assert "cannot write /proc/out.laz" in _one_line(res)
    assert res["stdout"] == ""


def test_output_equal_to_input_is_refused(outcomes, source):
    res = outcomes["output-is-input"]
    assert res["rc"] == cli.EXIT_USAGE, res
    assert "is the input file" in _one_line(res) and "--overwrite" in res["stderr"]
    assert _sha(res["folder"] / "in.las") == _sha(source)


def test_overwrite_replaces_the_input_only_when_complete(tmp_path, source, capsys):
    target = tmp_path / "in.las"
    shutil.copy(source, target)
    before = io.read(target)
    assert (
        cli.main(
            ["segment", str(target), "-o", str(target), "--overwrite", "-q", "--model", "none"]
        )
        == 0
    )
    capsys.readouterr()
    after = io.read(target)
    assert len(after) == len(before) and "superpoint" in after.attributes
    np.testing.assert_array_equal(after.xyz, before.xyz)
    assert _partials(tmp_path) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_fails_before_any_work(tmp_path, source, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert (
            cli.main(["segment", str(source), "-o", str(ro / "out.laz"), "-q", "--model", "none"])
            == cli.EXIT_USAGE
        )
    finally:
        ro.chmod(0o755)
    assert "not writable" in capsys.readouterr().err


def test_stale_temporaries_of_live_processes_and_other_outputs_are_kept(tmp_path):
    dead = _dead_pid()
    mine = tmp_path / f".out.laz.{os.getpid()}.partial"
    stale = tmp_path / f".out.laz.{dead}.partial"
    other = tmp_path / f".other.laz.{dead}.partial"
    for p in (mine, stale, other):
        p.write_bytes(b"x")
    assert cli.remove_stale_partials(tmp_path / "out.laz") == [stale]
    assert mine.exists() and other.exists() and not stale.exists()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# ------------------------------------------------------------------ longer runs (-m slow)


@pytest.mark.slow
@pytest.mark.parametrize("scheduler", ["serial", "processes", "dask"])
def test_sigint_at_random_times_is_always_one_line(tmp_path, source, scheduler):
    """Ctrl-C to the whole process group at random moments of a tiled run: exit 130, one
    line, never a traceback (the Dask case printed several about 1 time in 7)."""
    shutil.copy(source, tmp_path / "in.las")
    rng = np.random.default_rng(0)
    env = subprocess_env()
    env.pop("OVERSEG_MAX_THREADS", None)
    for delay in rng.uniform(
        2.5, 9.0, 6
    ):  # after start-up: a Ctrl-C while Python imports the package is Python's own
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "overseg",
                *_args("out.laz", [*TILED, "--scheduler", scheduler, "--workers", "2"]),
            ],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        time.sleep(delay)
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        out, err = proc.communicate(timeout=120)
        if proc.returncode == 0:  # finished before the signal
            assert io.read(tmp_path / "out.laz").n_points == N_POINTS
            continue
        assert proc.returncode == cli.EXIT_INTERRUPTED, (delay, err)
        assert err.strip() == "overseg segment: interrupted", (delay, err)
        assert _partials(tmp_path) == []


@pytest.mark.slow
def test_worker_killed_in_dask_is_retried_or_one_line(tmp_path, source):
    shutil.copy(source, tmp_path / "in.las")
    env = subprocess_env(
        OVERSEG_FAULT="sigkill:tile", OVERSEG_FAULT_MARK=str(tmp_path / "killed-once")
    )
    proc = _run_child(tmp_path, "out.laz", DASK, env)
    if proc.returncode == 0:
        assert io.read(tmp_path / "out.laz").n_points == N_POINTS
    else:
        assert proc.returncode == cli.EXIT_FAILURE, proc.stderr
        assert "a worker process or the Dask cluster failed" in proc.stderr
        assert not (tmp_path / "out.laz").exists()


@pytest.mark.slow
def test_sigkill_of_a_dask_run_leaves_no_process_behind(tmp_path, source):
    shutil.copy(source, tmp_path / "in.las")
    env = subprocess_env(OVERSEG_FAULT="sigkill-parent:tile")
    proc = subprocess.Popen(
        [
            sys.executable,
            str(CHILD),
            *_args("out.laz", [*TILED, "--scheduler", "dask", "--workers", "1"]),
        ],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    proc.communicate(timeout=240)
    deadline = time.time() + 30
    while time.time() < deadline:
        left = subprocess.run(
            ["ps", "-o", "pid=,stat=", "-g", str(proc.pid)], capture_output=True, text=True
        ).stdout
        alive = [ln for ln in left.splitlines() if ln.strip() and "Z" not in ln.split()[1]]
        if not alive:
            break
        time.sleep(1)
    assert not alive, left
    assert not (tmp_path / "out.laz").exists()


# ------------------------------------------------------------ checks before any work (in process)


def _no_read(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("the input was read before the options were checked")

    monkeypatch.setattr(io, "read", refuse)


@pytest.mark.parametrize(
    "output, picture, extra, message",
    [
        ("out.xyzw", None, [], "unknown output format"),
        ("missing/out.laz", None, [], "does not exist"),
        ("in.las/out.laz", None, [], "is not a folder"),
        ("out.bin", None, [], "cannot store superpoint ids"),
        ("out.laz", "missing/p.png", [], "--picture: cannot write missing/p.png"),
        ("out.laz", "p.jpg", [], "expected a .png"),
        (
            "out.laz",
            None,
            ["--tile-size", "20", "--scheduler", "bogus"],
            "--scheduler: expected 'serial', 'processes', 'dask' or a Dask scheduler address",
        ),
        ("out.laz", None, ["--scheduler", "dask"], "need --tile-size"),
        ("out.laz", None, ["--model", "missing.pt"], "no such checkpoint"),
        ("in.las", None, [], "is the input file"),
    ],
)
def test_outputs_and_options_are_checked_before_the_input_is_read(
    tmp_path, source, monkeypatch, capsys, output, picture, extra, message
):
    shutil.copy(source, tmp_path / "in.las")
    monkeypatch.chdir(tmp_path)
    _no_read(monkeypatch)
    argv = ["segment", "in.las", "-o", output, "-q", *extra] + (
        ["--picture", picture] if picture else []
    )
    assert cli.main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.las"]


def test_empty_las_with_features_segments(tmp_path, capsys):
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(version="1.2", point_format=3))
    las.write(str(tmp_path / "empty.las"))
    rc = cli.main(
        [
            "segment",
            str(tmp_path / "empty.las"),
            "-o",
            str(tmp_path / "out.laz"),
            "-q",
            "--model",
            "none",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    assert "0 points -> 0 superpoints" in capsys.readouterr().out
    assert len(io.read(tmp_path / "out.laz")) == 0


def test_threads_above_the_cores_are_capped_with_one_line(tmp_path, source, monkeypatch, capsys):
    monkeypatch.delenv("OVERSEG_MAX_THREADS", raising=False)
    rc = cli.main(
        [
            "segment",
            str(source),
            "-o",
            str(tmp_path / "out.laz"),
            "-q",
            "--model",
            "none",
            "--threads",
            "1000",
        ]
    )
    assert rc == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        f"overseg: warning: --threads 1000 exceeds the {_cores()} usable cores; using {_cores()}"
    ]


def _cores() -> int:
    from overseg.validation import usable_cores

    return usable_cores()


def test_check_threads_caps_with_a_user_warning(monkeypatch):
    from overseg.validation import check_threads

    monkeypatch.delenv("OVERSEG_MAX_THREADS", raising=False)
    with pytest.warns(UserWarning, match="exceeds the"):
        assert check_threads(10_000) == _cores()
    assert check_threads(0) == 0
    monkeypatch.setenv("OVERSEG_MAX_THREADS", "7")
    assert check_threads(7) == 7


def test_a_count_other_than_asked_warns_with_the_reason(tmp_path, capsys):
    from overseg import segment
    from overseg.errors import ResultCountWarning

    rng = np.random.default_rng(0)
    cases = [
        (rng.random((300, 3)) * 1e-3, {"n_superpoints": 100}, "inside one voxel"),
        (rng.random((50, 3)) * 10, {"n_superpoints": 1000}, "exceeds the"),
        (
            rng.random((2000, 3)) * [40, 40, 1],
            {"n_superpoints": 50, "regularization": 0.5},
            "is ignored because regularization",
        ),
        (np.zeros((0, 3)), {"n_superpoints": 10}, "the cloud is empty"),
    ]
    for xyz, kwargs, why in cases:
        with pytest.warns(ResultCountWarning, match=why):
            segment(xyz, model=None, **kwargs)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", ResultCountWarning)
        segment(rng.random((3000, 3)) * [40, 40, 1], 40, model=None)  # within the tolerance: silent
    tiny = io.PointCloud(xyz=rng.random((300, 3)) * 1e-3)
    io.write(tmp_path / "tiny.npz", tiny)
    assert (
        cli.main(
            [
                "segment",
                str(tmp_path / "tiny.npz"),
                "-o",
                str(tmp_path / "o.npz"),
                "-q",
                "--model",
                "none",
                "--n-superpoints",
                "100",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "asked for 100 superpoints, returned 1" in err[0]
