"""overseg.tiles.segment_files: streamed LAS/LAZ/COPC input and output, folders, resume, errors."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
from conftest import segment_argv
from overseg import io, segment
from overseg.errors import InputError
from overseg.tiles import STATE_DIR, plan_tiles, segment_files, segment_tiles
from pipeline.test_segment import toy_scene

TILE = 30.0
HALO = 4.0
VOXEL = 0.2
KW = {"model": None, "voxel_size": VOXEL}
SERIAL = {"tile_size": TILE, "halo": HALO, "scheduler": "serial", **KW}  # a serial tiled run


def scene_cloud(seed=3):
    """A 60 m x 60 m scene of four shifted toy scenes with intensity and classification."""
    xyz, lab = toy_scene(12000, seed=seed)
    keep = (xyz[:, 0] < 30.0) & (xyz[:, 1] < 30.0)
    xyz, lab = xyz[keep], lab[keep]
    parts = [xyz + [dx, dy, 0.0] for dx in (0.0, 30.0) for dy in (0.0, 30.0)]
    pts = np.concatenate(parts) + [699900.0, 4999920.0, 30.0]  # 30 m aligned, inside one 1 km cell
    rng = np.random.default_rng(seed)
    attrs = {
        "intensity": rng.integers(0, 4000, len(pts)).astype(np.uint16),
        "classification": np.tile(lab, 4).astype(np.uint8),
    }
    return io.PointCloud(pts, attrs)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "scene.laz"
    io.write(p, scene_cloud())
    return p


def write_tiles(cloud, folder):
    """``cloud`` cut into its 30 m tiles, one LAS file each (names sort in row-major order)."""
    idx = np.floor(cloud.xyz[:, :2] / TILE).astype(np.int64)
    for iy in np.unique(idx[:, 1]):
        for ix in np.unique(idx[:, 0]):
            sel = np.flatnonzero((idx[:, 0] == ix) & (idx[:, 1] == iy))
            io.write(folder / f"t_{iy}_{ix}.las", cloud.subset(sel))
    return folder


@pytest.fixture(scope="module")
def tile_folder(tmp_path_factory):
    """The scene cut into its four 30 m tiles, one LAS file each."""
    return write_tiles(scene_cloud(), tmp_path_factory.mktemp("tiles"))


def read_all(paths):
    clouds = [io.read(p) for p in paths]
    xyz = np.concatenate([c.xyz for c in clouds])
    return clouds, xyz


def test_one_tile_streamed_equals_in_memory(scene_file, tmp_path):
    """The acceptance check: a file smaller than one tile gives the ids of the untiled run."""
    out = tmp_path / "out.laz"
    rep = segment_files(
        scene_file,
        out,
        300,
        tile_size=1000.0,
        halo=HALO,
        scheduler="serial",
        chunk_size=20000,
        **KW,
    )
    assert rep.ok and rep.n_tiles == 1 and rep.n_windows == 0
    src = io.read(scene_file)
    got = io.read(out)
    expect = segment(src.xyz, 300, **KW)
    np.testing.assert_array_equal(got.attributes["superpoint"].astype(np.int64), expect)
    np.testing.assert_array_equal(got.xyz, src.xyz)  # every point, in order
    for k, v in src.attributes.items():
        np.testing.assert_array_equal(got.attributes[k], v)
    # the scratch state is gone after a complete run, only the manifest stays
    assert sorted(os.listdir(tmp_path / STATE_DIR / "out.laz")) == ["manifest.json"]
    # a re-run with the same settings has nothing to do
    again = segment_files(
        scene_file, out, 300, tile_size=1000.0, halo=HALO, scheduler="serial", **KW
    )
    assert again.skipped and again.n_superpoints == rep.n_superpoints


def test_folder_is_one_scan(tile_folder, tmp_path):
    """Four adjacent tile files give the ids of the in-memory tiled run on their union."""
    rep = segment_files(
        tile_folder,
        tmp_path / "out",
        400,
        features=("intensity",),
        chunk_size=7000,
        **SERIAL,
    )
    names = sorted(os.listdir(tile_folder))
    src, xyz = read_all([tile_folder / n for n in names])
    assert (
        rep.ok
        and rep.n_tiles == len(plan_tiles(xyz, TILE, HALO, voxel_size=VOXEL))
        and len(rep.outputs) == 4
    )
    outs = [io.read(tmp_path / "out" / n) for n in names]
    ids = np.concatenate([o.attributes["superpoint"].astype(np.int64) for o in outs])
    inten = np.concatenate([c.attributes["intensity"] for c in src]).astype(np.float64)
    expect = segment_tiles(xyz, 400, features=inten, **SERIAL)
    np.testing.assert_array_equal(ids, expect)
    assert rep.n_superpoints == ids.max() + 1
    np.testing.assert_array_equal(np.unique(ids), np.arange(ids.max() + 1))  # unique over all files
    crossing = [
        np.isin(outs[0].attributes["superpoint"], o.attributes["superpoint"]).any()
        for o in outs[1:]
    ]
    assert any(crossing)  # superpoints continue into the neighbouring files
    for c, o in zip(src, outs):
        np.testing.assert_array_equal(o.xyz, c.xyz)
        np.testing.assert_array_equal(
            o.attributes["classification"], c.attributes["classification"]
        )


def test_resume_skips_finished_tiles(tile_folder, tmp_path, monkeypatch):
    from overseg.tiles import pass1, seams

    def broken(*args):
        raise RuntimeError("window failed")

    monkeypatch.setattr(seams, "window_task", broken)
    with pytest.raises(RuntimeError, match="window failed"):
        segment_files(tile_folder, tmp_path / "out", 400, **SERIAL)
    results = tmp_path / "out" / STATE_DIR / "scan" / "results"
    first = {p.name: p.stat().st_mtime_ns for p in results.iterdir()}
    assert len(first) >= 4 and not any(p.suffix == ".laz" for p in (tmp_path / "out").iterdir())
    monkeypatch.undo()
    calls = []
    real = pass1.tile_task
    monkeypatch.setattr(pass1, "tile_task", lambda *a: calls.append(a) or real(*a))
    rep = segment_files(
        tile_folder,
        tmp_path / "out",
        400,
        keep_state=True,
        **SERIAL,
    )
    assert rep.ok and calls == []  # no tile redone
    assert all(results.joinpath(n).stat().st_mtime_ns == t for n, t in first.items())
    fresh = segment_files(tile_folder, tmp_path / "fresh", 400, **SERIAL)
    for n in rep.outputs.values():
        a = io.read(n).attributes["superpoint"]
        b = io.read(tmp_path / "fresh" / os.path.basename(n)).attributes["superpoint"]
        np.testing.assert_array_equal(a, b)
    assert fresh.n_superpoints == rep.n_superpoints


def test_bad_files_are_reported_and_the_others_finish(tile_folder, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for n in sorted(os.listdir(tile_folder))[:3]:
        (folder / n).write_bytes((tile_folder / n).read_bytes())
    good = (tile_folder / sorted(os.listdir(tile_folder))[3]).read_bytes()
    (folder / "t_9_truncated.las").write_bytes(good[: len(good) // 2])
    (folder / "t_9_garbage.laz").write_bytes(b"not a las file at all" * 20)
    rep = segment_files(
        [folder, tmp_path / "missing.las"],
        tmp_path / "out",
        300,
        **SERIAL,
    )
    assert set(map(os.path.basename, rep.errors)) == {
        "t_9_truncated.las",
        "t_9_garbage.laz",
        "missing.las",
    }
    assert "truncated" in rep.errors[str(folder / "t_9_truncated.las")]
    assert "no such file" in rep.errors[str(tmp_path / "missing.las")]
    assert len(rep.outputs) == 3
    written = sorted(n for n in os.listdir(tmp_path / "out") if not n.startswith("."))
    assert written == sorted(os.listdir(tile_folder))[:3]  # nothing half-written under a final name
    for p in rep.outputs.values():
        assert len(io.read(p)) > 0


def test_failed_output_leaves_no_file(scene_file, tmp_path, monkeypatch):
    def fail(self, cloud, superpoints=None):
        raise InputError("disk full")

    monkeypatch.setattr(io.LasWriter, "write", fail)
    # a LAZ 1.4 input takes the layered writer
    monkeypatch.setattr(io.laz_append, "append_fields",
                        lambda *a, **k: fail(None, None))
    rep = segment_files(
        scene_file, tmp_path / "o.laz", 100, tile_size=1000.0, halo=HALO, scheduler="serial", **KW
    )
    assert "disk full" in rep.errors[str(scene_file)]
    assert not (tmp_path / "o.laz").exists()
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".partial")]


def test_bad_arguments(scene_file, tmp_path):
    with pytest.raises(InputError, match="no .las or .laz"):
        segment_files(tmp_path, tmp_path / "o", scheduler="serial", **KW)
    with pytest.raises(InputError, match="scheduler"):
        segment_files(scene_file, tmp_path / "o", scheduler="bogus", **KW)
    with pytest.raises(InputError, match="chunk_size"):
        segment_files(scene_file, tmp_path / "o", chunk_size=0, **KW)
    rep = segment_files(
        scene_file, tmp_path / "o", features=("nonexistent",), scheduler="serial", **KW
    )
    assert "nonexistent" in rep.errors[str(scene_file)] and not rep.outputs


def test_copc_spatial_queries(shared_data, tmp_path):
    """A COPC file read tile by tile by spatial query matches the in-memory tiled run."""
    src_path = shared_data / "formats" / "lone-star.copc.laz"
    if not src_path.exists():
        pytest.skip("lone-star.copc.laz absent")
    pytest.importorskip("lazrs")
    rep = segment_files(
        src_path, tmp_path / "out", 2000, tile_size=12.0, halo=1.0, scheduler="serial", **KW
    )
    assert rep.ok and rep.n_tiles >= 6
    out = io.read(tmp_path / "out" / "lone-star.laz")
    src = io.read(src_path)
    np.testing.assert_array_equal(out.xyz, src.xyz)
    expect = segment_tiles(src.xyz, 2000, tile_size=12.0, halo=1.0, scheduler="serial", **KW)
    np.testing.assert_array_equal(out.attributes["superpoint"].astype(np.int64), expect)


def test_dask_worker_killed_mid_job(tile_folder, tmp_path):
    """Two worker processes, one killed while tiles run: the job completes, no point lost."""
    distributed = pytest.importorskip("distributed")
    expect_rep = segment_files(tile_folder, tmp_path / "serial", 400, **SERIAL)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            client.wait_for_workers(2)
            pids = list(client.run(os.getpid).values())
            results = tmp_path / "dask" / STATE_DIR / "scan" / "results"
            killed = []

            def killer():
                deadline = time.time() + 120
                while time.time() < deadline and not killed:
                    if results.is_dir() and any(p.suffix == ".npz" for p in results.iterdir()):
                        os.kill(pids[0], 9)
                        killed.append(pids[0])
                    time.sleep(0.02)

            t = threading.Thread(target=killer)
            t.start()
            rep = segment_files(
                tile_folder,
                tmp_path / "dask",
                400,
                tile_size=TILE,
                halo=HALO,
                scheduler=client,
                **KW,
            )
            t.join()
    assert killed and rep.ok
    for n in sorted(os.listdir(tile_folder)):
        a = io.read(tmp_path / "dask" / n)
        b = io.read(tmp_path / "serial" / n)
        assert len(a) == len(b) == len(io.read(tile_folder / n))
        np.testing.assert_array_equal(a.attributes["superpoint"], b.attributes["superpoint"])
    assert rep.n_superpoints == expect_rep.n_superpoints


def test_cli_folder_command(tile_folder, tmp_path, capsys):
    from overseg.cli import main

    folder = tmp_path / "in"
    folder.mkdir()
    for n in os.listdir(tile_folder):
        (folder / n).write_bytes((tile_folder / n).read_bytes())
    (folder / "zz_bad.laz").write_bytes(b"garbage" * 100)
    argv = segment_argv(
        folder, tmp_path / "out", tile_size=30, halo=4, voxel_size=0.2, n_superpoints=400,
        scheduler="serial", features="none"
    )
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "zz_bad.laz" in err and err.count("error:") == 1
    assert sorted(n for n in os.listdir(tmp_path / "out") if not n.startswith(".")) == sorted(
        os.listdir(tile_folder)
    )
    (folder / "zz_bad.laz").unlink()
    assert main(argv) == 0
    assert "already done" in capsys.readouterr().out
    rep = segment_files(tile_folder, tmp_path / "api", 400, **SERIAL)
    for n in os.listdir(tile_folder):
        np.testing.assert_array_equal(
            io.read(tmp_path / "out" / n).attributes["superpoint"],
            io.read(tmp_path / "api" / n).attributes["superpoint"],
        )
    assert rep.ok
    one = str(tile_folder / sorted(os.listdir(tile_folder))[0])
    assert (
        main(["segment", one, "-o", str(tmp_path / "x.las"), "--fresh"]) == 2
    )  # --fresh needs a streamed run


def test_copc_levels_and_graph_carry_majority_labels(shared_data, tmp_path, monkeypatch):
    """COPC tile reads carry the labels too: the graph of a COPC run equals the graph of the
    same points streamed from a plain LAZ copy, majority labels included. lone-star is all
    class 0 (never classified, unlabelled), so the label of a chunk is derived from its
    intensity here, the same way for both readers."""
    src_path = shared_data / "formats" / "lone-star.copc.laz"
    if not src_path.exists():
        pytest.skip("lone-star.copc.laz absent")
    pytest.importorskip("lazrs")
    from overseg.graph import load_graphs
    from overseg.tiles import lasfiles

    monkeypatch.setattr(
        lasfiles,
        "chunk_labels",
        lambda pts, header: (np.asarray(pts["intensity"]).astype(np.int64) // 64) % 4,
    )
    src = io.read(src_path)
    plain = tmp_path / "plain.laz"
    io.write(plain, src)
    counts = [2000, 400]
    a, b = (
        segment_files(
            path, tmp_path / name, counts, tile_size=12.0, halo=1.0, scheduler="serial",
            graph=tmp_path / f"{name}.npz", **KW
        )
        for path, name in ((src_path, "copc"), (plain, "plain"))
    )
    assert a.ok and b.ok
    ga, gb = load_graphs(tmp_path / "copc.npz"), load_graphs(tmp_path / "plain.npz")
    assert len(ga) == len(gb) == 2
    for x, y in zip(ga, gb):
        assert x.majority_label is not None and len(np.unique(x.majority_label)) > 1
        np.testing.assert_array_equal(x.majority_label, y.majority_label)
        np.testing.assert_array_equal(x.edge_index, y.edge_index)


@pytest.mark.parametrize("counts", [100, [100, 25]])
def test_layered_laz_inputs_keep_their_layers(scene_file, tmp_path, monkeypatch, counts):
    """A LAZ 1.4 input's output is written by adding the fields to its compressed layers:
    the same points and fields as the chunk-by-chunk writer gives."""
    import laspy
    from overseg.tiles import writing

    assert io.laz_append.layered_laz(scene_file) is not None
    calls = []
    real = io.laz_append.append_fields
    monkeypatch.setattr(io.laz_append, "append_fields",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    kw = dict(tile_size=1000.0, halo=HALO, scheduler="serial", **KW)
    segment_files(scene_file, tmp_path / "a.laz", counts, **kw)
    assert calls == [1]
    monkeypatch.setattr(writing, "_layered_source", lambda *a: None)
    segment_files(scene_file, tmp_path / "b.laz", counts, **kw)
    assert calls == [1]
    a, b = (laspy.read(str(tmp_path / n)) for n in ("a.laz", "b.laz"))
    assert a.points.array.dtype == b.points.array.dtype
    assert a.points.array.tobytes() == b.points.array.tobytes()
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".overseg-ids")]
