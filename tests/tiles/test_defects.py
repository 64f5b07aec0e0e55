"""Issue 23 regressions of the streamed (folder) runs: full disks, empty inputs, two runs
into one folder, features that are not finite."""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import run_python, segment_argv
from overseg import choose_voxel_size, io
from overseg.tiles import STATE_DIR, segment_files

KW = {"model": None, "scheduler": "serial", "tile_size": 20.0, "halo": 2.0}
CHILD = Path(__file__).with_name("_full_disk_child.py")


def ground(n: int, seed: int, x0: float = 0.0, size: float = 20.0) -> np.ndarray:
    """A bumpy ground patch of ``size`` metres with ``n`` points starting at x0."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, size, (n, 2)) + [x0, 0.0]
    z = np.sin(xy[:, 0] / 3.0) + 0.5 * np.cos(xy[:, 1] / 2.0) + rng.normal(0, 0.02, n)
    return np.column_stack([xy + [500000.0, 4000000.0], z + 50.0])


def write_las(path: Path, xyz: np.ndarray, **attrs) -> Path:
    io.write(path, io.PointCloud(xyz, attrs))
    return path


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """Three adjacent 20 m files of different density."""
    d = tmp_path_factory.mktemp("scan")
    for i, (n, seed) in enumerate([(3000, 1), (3000, 2), (24000, 3)]):
        write_las(d / f"t{i}.las", ground(n, seed, x0=20.0 * i))
    return d


def superpoints(out: Path) -> dict[str, np.ndarray]:
    return {p.name: io.read(p).attributes["superpoint"] for p in sorted(out.glob("*.las"))}


# ------------------------------------------------------------------ defect 12: empty inputs


def test_empty_file_is_skipped_and_the_voxel_size_comes_from_all_files(folder, tmp_path):
    src = tmp_path / "in"
    shutil.copytree(folder, src)
    write_las(src / "a_empty.las", np.zeros((0, 3)))  # sorts first
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = segment_files(src, tmp_path / "out", 200, **KW)
    assert rep.ok, rep.errors
    assert any("a_empty.las" in str(w.message) and "no points" in str(w.message) for w in caught)
    assert sorted(Path(p).name for p in rep.outputs) == ["t0.las", "t1.las", "t2.las"]
    everything = np.concatenate([io.read(p).xyz for p in sorted(folder.glob("*.las"))])
    first = io.read(folder / "t0.las").xyz
    assert choose_voxel_size(first) != choose_voxel_size(everything)  # the scene tells them apart
    assert rep.voxel_size == choose_voxel_size(everything)


def test_empty_file_in_a_folder_does_not_fail_the_cli(folder, tmp_path, capsys):
    from overseg.cli import main

    src = tmp_path / "in"
    shutil.copytree(folder, src)
    write_las(src / "a_empty.las", np.zeros((0, 3)))
    argv = segment_argv(src, tmp_path / "out", tile_size=20, halo=2, scheduler="serial")
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "a_empty.las" in err and "error" not in err


# ------------------------------------------------------------------ defect 19: features


def test_streamed_feature_that_is_not_finite_names_the_file(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    ok = ground(3000, 1)
    write_las(src / "t0.las", ok, temp=np.ones(len(ok), np.float32))
    bad = ground(3000, 2, x0=20.0)
    temp = np.ones(len(bad), np.float32)
    temp[1234] = np.nan
    write_las(src / "t1.las", bad, temp=temp)
    rep = segment_files(src, tmp_path / "out", 200, features=("temp",), voxel_size=0.2, **KW)
    assert list(rep.errors) == [str(src / "t1.las")]
    msg = rep.errors[str(src / "t1.las")]
    assert "t1.las" in msg and "'temp'" in msg and "point 1234" in msg and "nan" in msg
    assert [Path(p).name for p in rep.outputs] == ["t0.las"]


# ------------------------------------------------------------------ defect 13: one run per folder

_SLOW_RUN = """
import sys, time
from overseg.tiles import pass1, segment_files

real = pass1.tile_task


def slow(*a):
    time.sleep(1.0)
    return real(*a)


pass1.tile_task = slow
rep = segment_files(sys.argv[1], sys.argv[2], 200, model=None, scheduler="serial", tile_size=20.0,
                    halo=2.0)
sys.exit(0 if rep.ok else 1)
"""


def _lock_held(lock: Path) -> bool:
    if not lock.exists():
        return False
    fd = os.open(lock, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # also releases a lock this probe took
    return False


def test_second_run_into_the_same_folder_refuses_or_waits(folder, tmp_path):
    from conftest import subprocess_env

    out = tmp_path / "out"
    script = tmp_path / "slow.py"
    script.write_text(_SLOW_RUN)
    first = subprocess.Popen(
        [sys.executable, str(script), str(folder), str(out)],
        env=subprocess_env(),
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lock = out / STATE_DIR / "scan.lock"
        deadline = time.time() + 60
        while not _lock_held(lock):
            assert first.poll() is None and time.time() < deadline, first.stderr.read()
            time.sleep(0.05)
        argv = segment_argv(
            folder, out, tile_size=20, halo=2, n_superpoints=200, scheduler="serial"
        )
        second = run_python("-m", "overseg", *argv, timeout=120)
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and "another overseg run" in lines[0] and str(out) in lines[0]
        # waiting instead: returns once the first run is done, with its (resumed) results
        rep = segment_files(folder, out, 200, wait=True, **KW)
        assert first.wait(timeout=120) == 0
    finally:
        if first.poll() is None:
            first.kill()
    assert rep.ok and rep.skipped
    ref = segment_files(folder, tmp_path / "ref", 200, **KW)
    got, want = superpoints(out), superpoints(tmp_path / "ref")
    assert got.keys() == want.keys() and ref.n_superpoints == rep.n_superpoints
    for name in got:
        np.testing.assert_array_equal(got[name], want[name])


# ------------------------------------------------------------------ defect 5: full disks


def _in_small_tmpfs(tmp_path: Path, when: str, folder: Path) -> dict:
    """Run the child twice in a private mount namespace on a 24 MiB tmpfs: with the disk
    filled at ``when``, then again after the filler is removed (no --fresh)."""
    if shutil.which("unshare") is None or sys.platform != "linux":
        pytest.skip("needs unshare(1) for a private tmpfs")
    from conftest import subprocess_env

    mnt = tmp_path / "mnt"
    mnt.mkdir()
    keep = tmp_path / "kept"
    keep.mkdir()
    py = f"{sys.executable} {CHILD} "
    script = f"""
mount -t tmpfs -o size=24m overseg-test {mnt} || exit 77
{py} {when} {folder} {mnt}/out {mnt}/filler >{keep}/first.out 2>{keep}/first.err
echo $? >{keep}/first.rc
rm -f {mnt}/filler
{py} none {folder} {mnt}/out {mnt}/filler >{keep}/second.out 2>{keep}/second.err
echo $? >{keep}/second.rc
ls -a {mnt}/out >{keep}/listing
cp {mnt}/out/*.las {keep}/ 2>/dev/null
exit 0
"""
    cmd = (
        ["unshare", "-m", "sh", "-c", script]
        if os.geteuid() == 0
        else ["unshare", "-r", "-m", "sh", "-c", script]
    )
    proc = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=600)
    if proc.returncode == 77 or proc.returncode != 0 and not (keep / "first.rc").exists():
        pytest.skip(f"cannot mount a private tmpfs here ({proc.stderr.strip()[:200]})")
    read = {n: (keep / n).read_text() for n in ("first.rc", "first.err", "second.rc", "second.err")}
    return {
        "first": (int(read["first.rc"]), read["first.err"]),
        "second": (int(read["second.rc"]), read["second.err"]),
        "kept": keep,
        "mnt": mnt,
    }


@pytest.mark.parametrize("when", ["spill", "results", "ids"])
def test_full_disk_is_one_line_and_a_rerun_goes_on(folder, tmp_path, when):
    """A full disk while spilling the scratch copy, writing a tile's result (np.savez) or
    allocating the per-point id memory map (SIGBUS before): one line naming the file and
    "no space left on device", exit 2; nothing is recorded against the inputs, so the same
    command succeeds once space is freed, without --fresh."""
    run = _in_small_tmpfs(tmp_path, when, folder)
    rc, err = run["first"]
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no space left on device" in lines[0], err
    assert str(run["mnt"]) in lines[0] and "Traceback" not in err
    rc, err = run["second"]
    assert rc == 0, err
    ref = segment_files(folder, tmp_path / "ref", 150, voxel_size=0.2, **KW)
    assert ref.ok
    got, want = superpoints(run["kept"]), superpoints(tmp_path / "ref")
    assert got.keys() == want.keys() == {"t0.las", "t1.las", "t2.las"}
    for name in got:
        np.testing.assert_array_equal(got[name], want[name])


# ------------------------------------------------------------------ defect 10: literal names


def test_existing_name_with_glob_characters_is_that_file(tmp_path):
    from overseg.tiles import expand_inputs

    a = write_las(tmp_path / "a[1].las", ground(500, 1))
    write_las(tmp_path / "a1.las", ground(500, 2))
    assert expand_inputs(str(a)) == [a]
    assert expand_inputs(str(tmp_path / "a[1]*.las")) == [tmp_path / "a1.las"]  # a pattern


# ------------------------------------------------------------------ one validation vocabulary


def test_counts_follow_segment(folder, tmp_path):
    """n_superpoints=3.0 is refused as segment() refuses it (tiles accepted it), and so is a
    float chunk_size."""
    from overseg import InputError, segment
    from overseg.tiles import segment_tiles

    xyz = ground(500, 1)
    with pytest.raises(InputError, match="n_superpoints"):
        segment(xyz, 3.0)
    with pytest.raises(InputError, match="n_superpoints"):
        segment_tiles(xyz, 3.0, **KW)
    with pytest.raises(InputError, match="n_superpoints"):
        segment_files(folder, tmp_path / "out", 3.0, **KW)
    with pytest.raises(InputError, match="chunk_size"):
        segment_files(folder, tmp_path / "out", 30, chunk_size=1000.0, **KW)


# ------------------------------------------------------------------ defect 16: stale temporaries


@pytest.mark.parametrize("resume", [True, False])
def test_stale_partials_of_dead_runs_are_removed(folder, tmp_path, resume):
    """The temporaries a killed run left next to the outputs and in the state folder are
    removed by the next run (also a fresh one); a live writer's are kept."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    results = out / STATE_DIR / "scan" / "results"
    results.mkdir(parents=True)
    stale = [
        out / f".t0.las.{dead.pid}.partial",
        out / f".graph.npz.{dead.pid}.partial",
        results / f".tile_y0_x0.npz.{dead.pid}.partial",
    ]
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    live = out / f".t1.las.{alive.pid}.partial"  # a writer that is still running
    other = out / f".notes.txt.{dead.pid}.partial"  # not an output of this run
    for p in [*stale, live, other]:
        p.write_bytes(b"partial")
    try:
        rep = segment_files(folder, out, 150, graph=out / "graph.npz", resume=resume, **KW)
    finally:
        alive.kill()
        alive.wait()
    assert rep.ok
    assert not any(p.exists() for p in stale)
    assert live.exists() and other.exists()
