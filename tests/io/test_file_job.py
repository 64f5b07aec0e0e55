"""Issue 22 item 6: the LAS writer starts from the records read from the file (only the
fields that differ are written) and gives the same bytes as the writer that rebuilds every
field from zeros; issue 22 item 2: the eigen and |normal| groups smoothed in one pass."""

import dataclasses

import laspy
import numpy as np
import overseg
import pytest
from conftest import random_las
from overseg import io, ops, providers
from overseg.io import las as las_mod
from overseg.io import las_write
from overseg.synthetic import generate_scene


def _source(path, pf, n=2000, seed=0, waveform=True, extra=True):
    random_las(path, pf, n, seed=seed, waveform=waveform, extra=extra)


def _rebuilt(cloud):
    """The same cloud without the source records: the writer rebuilds every field."""
    out = io.PointCloud(xyz=cloud.xyz.copy(), labels=cloud.labels,
                        attributes={k: np.array(v) for k, v in cloud.attributes.items()},
                        meta=dict(cloud.meta), las_xyz=cloud.las_xyz)
    assert las_mod.las_records(out) is None
    return out


def _same_file(tmp_path, cloud, ext, ids, name="x"):
    fast = io.write(tmp_path / f"{name}_fast.{ext}", cloud, ids)
    slow = io.write(tmp_path / f"{name}_slow.{ext}", _rebuilt(cloud), ids)
    assert fast.read_bytes() == slow.read_bytes()
    return fast


@pytest.mark.parametrize("ext", ["las", "laz"])
@pytest.mark.parametrize("pf", range(11))
def test_records_writer_gives_the_bytes_of_the_rebuilding_writer(tmp_path, pf, ext, monkeypatch):
    src = tmp_path / f"src.{ext}"
    _source(src, pf, waveform=not (ext == "laz" and pf in (9, 10)))
    cloud = io.read(src)
    raw = las_mod.las_records(cloud)
    assert raw is not None and raw.dtype == laspy.read(str(src)).points.array.dtype
    ids = (np.arange(len(cloud)) * 7919) % 101
    out = _same_file(tmp_path, cloud, ext, ids)
    back = laspy.read(str(out))
    ref = laspy.read(str(src)).points.array
    for name in ref.dtype.names:
        np.testing.assert_array_equal(back.points.array[name], ref[name], err_msg=name)
    np.testing.assert_array_equal(np.asarray(back["superpoint"]), ids)
    # the records path is the one taken: the rebuilding writer is not called
    monkeypatch.setattr(las_write, "_las_data", None)
    io.write(tmp_path / f"again.{ext}", cloud, ids)
    assert (tmp_path / f"again.{ext}").read_bytes() == out.read_bytes()


@pytest.mark.parametrize("pf", [1, 3, 6, 8])
def test_changed_attributes_and_coordinates_are_written(tmp_path, pf):
    src = tmp_path / "src.laz"
    _source(src, pf)
    ids = np.arange(2000) % 13
    # a whole field changed in place (a view of the records) and one replaced
    c = io.read(src)
    c.attributes["intensity"][:10] = 7
    c.attributes["point_source_id"] = np.zeros(len(c), np.uint16)
    back = laspy.read(str(_same_file(tmp_path, c, "laz", ids, "whole")))
    assert (back.intensity[:10] == 7).all() and (back.point_source_id == 0).all()
    # sub-byte fields changed in place, and one given as int64 / bool
    c = io.read(src)
    c.attributes["return_number"][:5] = 1
    c.attributes["synthetic"] = c.attributes["synthetic"].astype(bool)
    c.attributes["scan_direction_flag"] = 1 - c.attributes["scan_direction_flag"].astype(np.int64)
    back = laspy.read(str(_same_file(tmp_path, c, "laz", ids, "bits")))
    assert (np.asarray(back.return_number)[:5] == 1).all()
    # float bytes: -0.0 against 0.0, a NaN
    c = io.read(src)
    h = c.attributes["height"]
    h[0], h[1], h[2] = 0.0, -0.0, np.nan
    hb = np.array(h)
    hb[0], hb[1] = -0.0, 0.0
    c.attributes["height"] = hb
    back = laspy.read(str(_same_file(tmp_path, c, "laz", ids, "float")))
    assert np.signbit(back.height[0]) and not np.signbit(back.height[1])
    # moved coordinates, a dropped attribute (the rebuilding writer zeroes its field), labels
    c = io.read(src)
    c.xyz[:3, 2] += 1.0
    back = laspy.read(str(_same_file(tmp_path, c, "laz", ids, "moved")))
    np.testing.assert_allclose(back.z[:3], c.xyz[:3, 2])
    c = io.read(src)
    del c.attributes["user_data"]
    c.labels = np.arange(len(c)) % 5
    back = laspy.read(str(_same_file(tmp_path, c, "laz", ids, "dropped")))
    assert (back.user_data == 0).all()


def test_whole_fields_are_views_of_the_records(tmp_path):
    src = tmp_path / "src.las"
    _source(src, 6)
    c = io.read(src)
    raw = las_mod.las_records(c)
    assert np.shares_memory(c.attributes["gps_time"], raw)
    assert not np.shares_memory(c.attributes["return_number"], raw)
    assert las_mod.las_records(c.subset(np.arange(10))) is None


def test_cli_file_job_output_equals_the_rebuilding_writer(tmp_path):
    cloud = generate_scene("urban", n_points=20_000, seed=0, utm_offset=True)
    src = tmp_path / "scene.laz"
    overseg.save(src, cloud)
    from overseg.cli.app import main

    assert main(["segment", str(src), "-o", str(tmp_path / "out.laz"), "--n-superpoints",
                 "50", "--quiet"]) == 0
    read = io.read(src)
    ids = np.asarray(laspy.read(str(tmp_path / "out.laz"))["superpoint"])
    slow = io.write(tmp_path / "slow.laz", _rebuilt(read), ids)
    fast, ref = (tmp_path / "out.laz").read_bytes(), slow.read_bytes()
    assert len(fast) == len(ref)
    # the same bytes but the new descriptor's min and max in the extra-bytes VLR: the layered
    # writer (io.laz_append) gives the true range, laspy 2.7 a wrong one
    at = fast.index(b"superpoint\0") - 4
    rng = slice(at + 64, at + 112)
    assert fast[: rng.start] == ref[: rng.start] and fast[rng.stop :] == ref[rng.stop :]
    lo, hi = np.frombuffer(fast[rng], "<u8")[[0, 3]]
    assert (lo, hi) == (ids.min(), ids.max())


def test_geometric_descriptors_smooth_both_groups_in_one_pass(monkeypatch):
    rng = np.random.default_rng(3)
    xyz = (rng.normal(size=(4000, 3)) * [20, 20, 3]).astype(np.float32)
    nb = ops.knn(xyz, 12)[0].astype(np.int32)
    base = overseg.SegmentConfig()  # the default gives |normal| the weight 0: one call
    cfg = dataclasses.replace(base, weights=dataclasses.replace(base.weights, normal=0.5))
    calls = []
    real = ops.smooth_rows

    def counting(values, *a, **k):
        calls.append(np.shape(values))
        return real(values, *a, **k)

    monkeypatch.setattr(ops, "smooth_rows", counting)
    out = providers.geometric_descriptors(xyz, nb, spatial_scale=5.0, config=cfg)
    assert calls == [(4000, 7)]
    calls.clear()
    providers.geometric_descriptors(xyz, nb, spatial_scale=5.0, config=base)
    assert calls == [(4000, 4)]
    # bit-identical to the two separate smoothings
    gf = ops.geometric_features(xyz, nb)
    eig = real(gf.as_array(), nb, cfg.smoothing)
    nrm = real(np.abs(np.asarray(gf.normals, dtype=np.float32)), nb, cfg.smoothing)
    col = providers.descriptor_offsets(cfg, 0)
    w = cfg.weights
    np.testing.assert_array_equal(out[:, col[1] : col[2]], eig * np.float32(w.eigen))
    np.testing.assert_array_equal(out[:, col[2] : col[3]], nrm * np.float32(w.normal))


@pytest.mark.parametrize("pf", range(11))
def test_sub_byte_fields_unpack_as_laspy_does(pf):
    h = laspy.LasHeader(version="1.4", point_format=pf)
    las = laspy.LasData(h)
    las.points = laspy.ScaleAwarePointRecord.zeros(3000, header=h)
    a = las.points.array
    rng = np.random.default_rng(pf)
    for name in a.dtype.names:
        if a.dtype[name].kind in "iu" and a.dtype[name].shape == ():
            a[name] = rng.integers(0, 256, 3000).astype(a.dtype[name])
    got = las_mod._sub_fields(a, pf)
    assert got and set(got) <= set(las.point_format.dimension_names)
    for name, v in got.items():
        ref = np.array(las[name])
        assert v.dtype == ref.dtype and v.flags.c_contiguous
        np.testing.assert_array_equal(v, ref, err_msg=name)
