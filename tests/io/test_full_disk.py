"""Issue 23 item 17: a full disk (a tiny tmpfs in a user namespace) or the file size limit
(RLIMIT_FSIZE) while writing says so in one InputError naming the file: no LazrsError, no
"unclosed file" warnings, no temporary left behind."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap

import pytest
from conftest import subprocess_env

pytest.importorskip("laspy")

CHILD = textwrap.dedent(
    """
    import json, os, resource, signal, sys, warnings
    warnings.simplefilter("always")
    import numpy as np
    from overseg import io
    from overseg.errors import InputError

    folder, fsize = sys.argv[1], int(sys.argv[2])
    if fsize:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
    rng = np.random.default_rng(0)
    out = {}

    def cloud(n):
        attrs = {"intensity": rng.integers(0, 60000, n).astype(np.uint16)}
        return io.PointCloud(rng.normal(size=(n, 3)) * 100, attrs)

    def attempt(name, fn):
        try:
            fn()
            out[name] = "written"
        except InputError as exc:
            out[name] = str(exc)
        out[name + " left"] = os.listdir(folder)

    big = cloud(200_000)
    for ext in ("laz", "las", "ply", "npz", "npy", "csv", "bin"):
        ids = None if ext == "bin" else np.arange(len(big))
        attempt(f"write {ext}", lambda: io.write(f"{folder}/out.{ext}", big, ids))

    def stream(ext, c, step):
        def run():
            with io.LasWriter(f"{folder}/s.{ext}", c.subset(slice(0, step))) as w:
                for s in range(0, len(c), step):
                    w.write(c.subset(slice(s, s + step)), np.arange(s, min(len(c), s + step)))
        return run

    for ext in ("laz", "las"):
        attempt(f"stream {ext}", stream(ext, big, 50_000))
        attempt(f"stream small chunks {ext}", stream(ext, cloud(40_000), 10_000))
    print(json.dumps(out))
    """
)


def _check(result, folder, expected):
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    for name, message in out.items():
        if name.endswith(" left"):
            assert message == [], (name, message)
            continue
        assert message != "written", name
        assert message.startswith(f"{folder}/"), (name, message)
        assert expected in message.lower(), (name, message)
        assert "lazrs" not in message.lower() and "requested and" not in message, (name, message)
    for bad in ("unclosed", "Exception ignored", "Traceback", "ResourceWarning"):
        assert bad not in result.stderr, result.stderr


def test_full_disk_says_no_space_left_on_device(tmp_path):
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("unshare/mount not available")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    (tmp_path / "child.py").write_text(CHILD)
    script = (f"mount -t tmpfs -o size=256k tmpfs {mnt} || exit 77; "
              f"exec {sys.executable} -X dev {tmp_path / 'child.py'} {mnt} 0")
    result = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True,
                            text=True, env=subprocess_env(), timeout=300)
    if result.returncode == 77 or "unshare failed" in result.stderr:
        pytest.skip(f"cannot mount a tmpfs in a user namespace: {result.stderr.strip()[:200]}")
    _check(result, mnt, "no space left on device")


def test_file_size_limit_says_so(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (tmp_path / "child.py").write_text(CHILD)
    result = subprocess.run([sys.executable, "-X", "dev", str(tmp_path / "child.py"),
                             str(folder), str(256 * 1024)], capture_output=True, text=True,
                            env=subprocess_env(), timeout=300)
    _check(result, folder, "file too large")
