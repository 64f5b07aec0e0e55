"""Checks run in a Python without torch and Dask (tests/packaging/test_packaging.py starts it).

    python tests/packaging/no_extras_check.py WORKDIR

Geometric segmentation, file I/O, tiles on the serial/process executors, evaluation of the
geometric methods and the CLI must work; the learned default and the Dask scheduler must
say which extra to install. Prints ``no-extras checks passed`` on success.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

OPTIONAL = ("torch", "dask", "distributed")


def _loaded_optional() -> list[str]:
    return sorted(m for m in sys.modules if m.split(".")[0] in OPTIONAL)


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "overseg", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def main(work: Path) -> None:
    for name in OPTIONAL:
        try:
            __import__(name)
        except ImportError:
            continue
        raise SystemExit(f"{name} is importable here: this check needs a Python without it")

    import numpy as np
    import overseg
    import overseg.cli
    import overseg.evaluate
    import overseg.io
    import overseg.tiles
    from overseg.errors import InputError, MissingDependencyError
    from overseg.synthetic import generate_scene

    assert not _loaded_optional(), _loaded_optional()

    cloud = generate_scene("urban", 6000, seed=3)
    xyz = cloud.xyz

    geometric = overseg.segment(xyz, model=None, threads=1)
    assert geometric.shape == (len(xyz),) and geometric.min() == 0 and geometric.max() > 10

    # the default (geometric mode) needs no extra and warns nothing; the bundled learned
    # encoder falls back to geometric mode and says what to install
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        default = overseg.segment(xyz, threads=1)
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [
        str(w.message) for w in caught
    ]
    assert np.array_equal(default, geometric)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fallback = overseg.segment(xyz, model="default", threads=1)
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert any('pip install "overseg[learned]"' in m for m in messages), messages
    assert np.array_equal(fallback, geometric)

    try:
        import overseg.model  # noqa: F401
    except MissingDependencyError as exc:
        assert 'pip install "overseg[learned]"' in str(exc) and isinstance(exc, ImportError), exc
    else:
        raise AssertionError("overseg.model imported without torch")

    from overseg.tiles import segment_tiles

    for scheduler in ("serial", "processes"):
        tiled = segment_tiles(
            xyz, tile_size=40.0, halo=4.0, scheduler=scheduler, workers=2, model=None
        )
        assert tiled.shape == (len(xyz),) and tiled.min() >= 0, scheduler
    try:
        segment_tiles(xyz, tile_size=40.0, scheduler="dask", model=None)
    except InputError as exc:
        assert 'pip install "overseg[dask]"' in str(exc), exc
    else:
        raise AssertionError("scheduler='dask' ran without Dask")

    from overseg.dataset import build_dataset

    try:
        build_dataset([cloud], work / "dataset", workers=2, progress=False)
    except InputError as exc:
        assert 'pip install "overseg[dask]"' in str(exc), exc
    else:
        raise AssertionError("build_dataset(workers=2) ran without Dask")

    res = overseg.evaluate.evaluate(
        [cloud],
        methods=["overseg-geometric", "grid", "vccs"],
        n_superpoints=60,
        label_field=None,
        threads=1,
    )
    assert {r["method"] for r in res["summary"]} == {"overseg-geometric", "grid", "vccs"}, (
        res["summary"]
    )

    # the CLI: --help, geometric segment of a file, --model default falling back, train refused
    overseg.cli.build_parser()  # imports every CLI module
    assert not _loaded_optional(), _loaded_optional()
    r = _cli("--help")
    assert r.returncode == 0, r.stderr
    assert all(c in r.stdout for c in ("segment", "demo", "build-dataset", "train", "evaluate")), (
        r.stdout
    )
    src = work / "scene.laz"
    overseg.io.write(src, cloud)
    out = work / "scene_sp.laz"
    r = _cli("segment", str(src), "-o", str(out), "--model", "none", "--threads", "1")
    assert r.returncode == 0, r.stderr
    back = overseg.io.read(out)
    assert len(back.xyz) == len(xyz) and (
        set(cloud.attributes) | {"superpoint"} <= set(back.attributes)
    )
    ids = back.attributes["superpoint"]
    assert ids.min() == 0 and len(np.unique(ids)) == ids.max() + 1 > 10
    r = _cli("segment", str(src), "-o", str(work / "default_sp.laz"), "--threads", "1")
    # the default is geometric
    assert r.returncode == 0 and "overseg[learned]" not in r.stderr, r.stderr
    r = _cli(
        "segment",
        str(src),
        "-o",
        str(work / "learned_sp.laz"),
        "--model",
        "default",
        "--threads",
        "1",
    )
    assert r.returncode == 0 and 'pip install "overseg[learned]"' in r.stderr, r.stderr
    (work / "empty_dataset").mkdir()  # exists (the CLI's pre-flight check), torch is missing
    r = _cli("train", str(work / "empty_dataset"), "-o", str(work / "run"))
    assert (
        r.returncode == 2
        and 'pip install "overseg[learned]"' in r.stderr
        and "Traceback" not in r.stderr
    ), r.stderr

    assert not _loaded_optional(), _loaded_optional()
    print("no-extras checks passed")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
