"""Issue 23 item 9: under an address-space limit the libraries the work needs are loaded in
the pre-flight, and a failure is one line and exit code 1 (not a 40-line ImportError after
the work started, nor a spin in OpenBLAS's start-up that ignores SIGTERM)."""

from __future__ import annotations

import resource
import subprocess
import sys

import numpy as np
import pytest
from conftest import subprocess_env
from overseg.cli import preload as pl

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS, /proc")

_PROBE = ("import overseg.cli.app; print(next(int(l.split()[1]) for l in "
          "open('/proc/self/status') if l.startswith('VmPeak:')))")


def _base_kib(env) -> int:
    """Address space of `python -m overseg` before any work library is loaded."""
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    return int(out.stdout)


def _segment_under(tmp_path, extra_mib: int, model: str = "none"):
    rng = np.random.default_rng(0)
    np.save(tmp_path / "s.npy", (rng.random((5000, 3)) * [30, 30, 2]).astype(np.float32))
    env = subprocess_env()
    limit = (_base_kib(env) << 10) + (extra_mib << 20)

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return subprocess.run(
        [sys.executable, "-m", "overseg", "segment", str(tmp_path / "s.npy"), "-o",
         str(tmp_path / "o.npz"), "-q", "--model", model],
        env=env, capture_output=True, text=True, timeout=90, preexec_fn=cap)


@pytest.mark.parametrize("extra_mib", [20, 60])
def test_a_memory_limit_fails_in_one_line_before_the_work(tmp_path, extra_mib):
    # the learned mode's torch (~3 GiB of address space) is refused before it is tried: an
    # import under the limit may fail or spin in OpenBLAS's start-up
    pytest.importorskip("torch")
    r = _segment_under(tmp_path, extra_mib, model="default")
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        "overseg segment: error: out of memory while loading torch "
        "(address-space limit?)"], r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o.npz").exists()


def test_a_normal_memory_limit_still_works(tmp_path):
    r = _segment_under(tmp_path, 1024)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o.npz").exists()


def test_preload_skips_a_module_that_is_not_installed():
    assert pl.preload(["json", "overseg_no_such_module"]) == ["json"]


def test_preload_names_a_memory_failure(monkeypatch):
    def boom(name):
        raise ImportError("libx.so: failed to map segment from shared object")

    monkeypatch.setattr(pl.importlib, "import_module", boom)
    with pytest.raises(pl.PreloadError, match=r"^out of memory while loading json "):
        pl.preload(["json"])


def test_the_work_commands_preload_scipy_and_the_las_readers():
    from overseg.cli import registry

    by_name = {c.name: c for c in registry.COMMANDS}
    for name in ("segment", "render", "demo", "evaluate", "build-dataset", "train",
                 "colorize", "view"):
        assert by_name[name].imports is not None, name
    assert pl.las_imports(["a.npy", "b.LAZ"]) == ["laspy", "lazrs"]
    assert pl.las_imports(["a.npy"]) == []
