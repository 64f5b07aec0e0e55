"""The attribute rule in tiled and streamed runs: fitted once on the scan, applied per tile."""

from __future__ import annotations

import os

import numpy as np
import pytest
from overseg import io
from overseg.attributes import fit_attributes
from overseg.pipeline import attribute_columns
from overseg.tiles import lasfiles, segment_files, segment_tiles
from tiles.test_streaming import SERIAL, scene_cloud, write_tiles


def rich_cloud():
    """The streaming scene with flight lines of their own intensity calibration, returns and
    16-bit colour (all varying), as a LAS file stores them."""
    cloud = scene_cloud(seed=5)
    n = len(cloud.xyz)
    rng = np.random.default_rng(5)
    line = (np.floor((cloud.xyz[:, 0] - cloud.xyz[:, 0].min()) / 25.0)).astype(np.uint16) + 1
    gain = np.array([0.0, 1.0, 1.7, 0.6])[line]
    nr = rng.integers(1, 4, n)
    cloud.attributes.update(
        intensity=(cloud.attributes["intensity"] * gain).astype(np.uint16),
        point_source_id=line,
        return_number=(1 + (rng.random(n) * nr).astype(int)).astype(np.uint8),
        number_of_returns=nr.astype(np.uint8),
        red=rng.integers(0, 65535, n).astype(np.uint16),
        green=(cloud.xyz[:, 2] * 900).astype(np.uint16),
        blue=rng.integers(0, 65535, n).astype(np.uint16),
    )
    return cloud


@pytest.fixture(scope="module")
def rich_folder(tmp_path_factory):
    return write_tiles(rich_cloud(), tmp_path_factory.mktemp("rich"))


def union(folder):
    """The folder's files read into one cloud, in the streamed run's point order."""
    clouds = [io.read(folder / n) for n in sorted(os.listdir(folder))]
    attrs = {k: np.concatenate([c.attributes[k] for c in clouds]) for k in clouds[0].attributes}
    return io.PointCloud(np.concatenate([c.xyz for c in clouds]), attrs)


def streamed_ids(folder, out):
    return np.concatenate([io.read(out / n).attributes["superpoint"].astype(np.int64)
                           for n in sorted(os.listdir(folder))])  # fmt: skip


@pytest.mark.parametrize("spec", ["auto", "intensity,rgb"])
def test_streamed_equals_in_memory_tiled_run(rich_folder, tmp_path, spec):
    """A folder under the sample cap: the streamed run's labels are those of the in-memory
    tiled run of the same points with the same spec (fitted on the whole cloud)."""
    cloud = union(rich_folder)
    cols = attribute_columns(cloud, spec)
    assert cols.report.per_line and len(cols.names) >= 4
    expect = segment_tiles(cloud, 400, attributes=spec, **SERIAL)
    rep = segment_files(rich_folder, tmp_path / "out", 400, attributes=spec, chunk_size=5000,
                        **SERIAL)  # fmt: skip
    assert rep.ok and rep.attributes == cols.names
    np.testing.assert_array_equal(streamed_ids(rich_folder, tmp_path / "out"), expect)
    # the rule changes the result: raw fields per tile would not give these ids
    assert not np.array_equal(expect, segment_tiles(cloud, 400, **SERIAL))
    again = segment_files(rich_folder, tmp_path / "out", 400, attributes=spec, **SERIAL)
    assert again.skipped and again.attributes == cols.names


def test_in_memory_tiled_run_uses_the_rule(rich_folder):
    cloud = union(rich_folder)
    cols = attribute_columns(cloud, "auto")
    got = segment_tiles(cloud, 400, attributes="auto", **SERIAL)
    np.testing.assert_array_equal(got, segment_tiles(cloud.xyz, 400, features=cols.values,
                                                     **SERIAL))  # fmt: skip
    assert not np.array_equal(got, segment_tiles(cloud.xyz, 400, **SERIAL))


def test_sample_is_deterministic_and_capped(rich_folder, monkeypatch, tmp_path):
    """Over the cap: every k-th point by global index, the fit on it is what the run uses."""
    cloud = union(rich_folder)
    n = len(cloud.xyz)
    s = lasfiles.AttributeSample(n, ("intensity",), cap=n // 3)
    assert s.stride == 4
    s.add(0, 0, cloud.xyz[:10], cloud.attributes["intensity"][:10, None].astype(float))
    s.add(1, 10, cloud.xyz[10:20], cloud.attributes["intensity"][10:20, None].astype(float))
    np.testing.assert_array_equal(s.cloud().xyz, cloud.xyz[[0, 4, 8, 12, 16]])
    s.drop(1)
    assert len(s.cloud().xyz) == 3
    monkeypatch.setattr(lasfiles, "ATTRIBUTE_SAMPLE", n // 3)
    seen = []
    real = fit_attributes

    def spy(c, spec, **kw):
        seen.append(c)
        return real(c, spec, **kw)

    monkeypatch.setattr("overseg.tiles.drivers.fit_attributes", spy)
    rep = segment_files(rich_folder, tmp_path / "out", 400, attributes="auto", **SERIAL)
    assert rep.ok and len(seen) == 1 and len(seen[0].xyz) == -(-n // 4)
    np.testing.assert_array_equal(seen[0].xyz, cloud.xyz[::4])


def test_bad_specs(rich_folder, tmp_path):
    from overseg.errors import InputError

    with pytest.raises(InputError, match="no field 'nir'"):
        segment_files(rich_folder, tmp_path / "a", 400, attributes="intensity,nir", **SERIAL)
    with pytest.raises(InputError, match="exclude each other"):
        segment_files(rich_folder, tmp_path / "b", 400, attributes="auto",
                      features=("intensity",), **SERIAL)  # fmt: skip


def test_copc_streamed_attributes(shared_data, tmp_path):
    """COPC inputs (no scratch copy) are sampled by one sequential read: the same ids as the
    in-memory tiled run with the rule fitted on the whole file."""
    src_path = shared_data / "formats" / "lone-star.copc.laz"
    if not src_path.exists():
        pytest.skip("lone-star.copc.laz absent")
    pytest.importorskip("lazrs")
    kw = {"tile_size": 12.0, "halo": 1.0, "scheduler": "serial", "model": None,
          "voxel_size": 0.2}  # fmt: skip
    rep = segment_files(src_path, tmp_path / "out", 2000, attributes="auto", **kw)
    src = io.read(src_path)
    cols = attribute_columns(src, "auto")
    assert rep.ok and rep.attributes == cols.names and cols.names
    out = io.read(tmp_path / "out" / "lone-star.laz")
    expect = segment_tiles(src, 2000, attributes="auto", **kw)
    np.testing.assert_array_equal(out.attributes["superpoint"].astype(np.int64), expect)


def test_cli_streamed_run_names_the_columns(rich_folder, tmp_path, capsys):
    """overseg segment FOLDER --features auto: the rule (not the raw fields per tile), and the
    summary line says which columns; the default stays geometry only."""
    from conftest import segment_argv
    from overseg.cli import main

    kw = {"tile_size": 30, "halo": 4, "voxel_size": 0.2, "n_superpoints": 400,
          "scheduler": "serial"}  # fmt: skip
    assert main(segment_argv(rich_folder, tmp_path / "cli", features="auto", **kw)) == 0
    line = capsys.readouterr().out
    rep = segment_files(rich_folder, tmp_path / "api", 400, attributes="auto", **SERIAL)
    assert f"attributes: {', '.join(rep.attributes)})" in line and "return_ratio" in line
    np.testing.assert_array_equal(streamed_ids(rich_folder, tmp_path / "cli"),
                                  streamed_ids(rich_folder, tmp_path / "api"))  # fmt: skip
    assert main(segment_argv(rich_folder, tmp_path / "plain", **kw)) == 0  # the default
    assert "geometry only)" in capsys.readouterr().out
    np.testing.assert_array_equal(streamed_ids(rich_folder, tmp_path / "plain"),
                                  segment_tiles(union(rich_folder).xyz, 400, **SERIAL))


def test_process_pool_and_graph_carry_the_rule(rich_folder, tmp_path):
    """Every task of a process pool gets the fitted record (the ids of the serial run), and
    the superpoint graph of a streamed run names and carries the rule's columns."""
    from overseg.graph import load_graphs

    serial = segment_files(rich_folder, tmp_path / "s", 400, attributes="auto",
                           graph=tmp_path / "s.npz", **SERIAL)  # fmt: skip
    pool = segment_files(rich_folder, tmp_path / "p", 400, attributes="auto",
                         **{**SERIAL, "scheduler": "processes"}, workers=2)  # fmt: skip
    assert serial.ok and pool.ok and pool.attributes == serial.attributes
    np.testing.assert_array_equal(streamed_ids(rich_folder, tmp_path / "p"),
                                  streamed_ids(rich_folder, tmp_path / "s"))  # fmt: skip
    (g,) = load_graphs(tmp_path / "s.npz")
    assert g.attribute_names == serial.attributes
