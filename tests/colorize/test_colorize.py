"""overseg.colorize: superpoints as RGB, neighbour-aware palette colouring."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_overseg, segment_argv
from hypothesis import given
from hypothesis import strategies as st
from overseg import colorize as cz
from overseg import io
from overseg.errors import InputError


def _grid_cloud(nx=12, ny=10, per=30, seed=0):
    """Points on a plane, superpoints = 1 m cells (known adjacency: 8-neighbour cells)."""
    rng = np.random.default_rng(seed)
    xy = rng.random((nx * ny * per, 2)) * [nx, ny]
    xyz = np.column_stack([xy, 0.01 * rng.random(len(xy))])
    ids = (np.floor(xy[:, 0]).astype(np.int64) * ny + np.floor(xy[:, 1]).astype(np.int64)) * 7 + 3
    return xyz, ids


def test_palette_is_well_separated():
    assert cz.PALETTE.shape == (cz.PALETTE_SIZE, 3) and cz.PALETTE.dtype == np.uint8
    d = cz._PALETTE_DIST[~np.eye(cz.PALETTE_SIZE, dtype=bool)]
    assert d.min() > 25  # CIELAB distance between any two entries
    assert len(np.unique(cz.PALETTE, axis=0)) == cz.PALETTE_SIZE


def test_adjacency_of_grid_cells():
    xyz, ids = _grid_cloud()
    e = cz.superpoint_adjacency(xyz, ids, voxel_size=0.25, threads=1)
    cell = (e - 3) // 7
    ny = 10
    dx = np.abs(cell[:, 0] // ny - cell[:, 1] // ny)
    dy = np.abs(cell[:, 0] % ny - cell[:, 1] % ny)
    assert np.all((dx <= 1) & (dy <= 1))  # only touching cells
    pairs = {tuple(p) for p in cell.tolist()}
    for i in range(11):  # every pair of side-sharing cells is found
        for j in range(ny):
            a = i * ny + j
            assert (a, a + ny) in pairs
            if j + 1 < ny:
                assert (a, a + 1) in pairs
    assert np.all(e[:, 0] < e[:, 1])


def test_neighbours_get_different_colours_and_colours_are_stable():
    xyz, ids = _grid_cloud()
    e = cz.superpoint_adjacency(xyz, ids, voxel_size=0.25, threads=1)
    uniq, index = cz.superpoint_palette(ids, e)
    np.testing.assert_array_equal(uniq, np.unique(ids))
    a, b = np.searchsorted(uniq, e[:, 0]), np.searchsorted(uniq, e[:, 1])
    assert np.all(index[a] != index[b])
    # stable: the same input gives the same colours; without conflicts an id keeps its hash colour
    _, again = cz.superpoint_palette(ids, e)
    np.testing.assert_array_equal(index, again)
    _, alone = cz.superpoint_palette(ids)
    assert np.mean(index == alone) > 0.5
    # a superpoint keeps its colour when an unrelated far-away one is added
    far_xyz = np.vstack([xyz, [[500.0, 500.0, 0.0]]])
    far_ids = np.append(ids, 10**6)
    rgb1 = cz.superpoint_rgb(xyz, ids, threads=1)
    rgb2 = cz.superpoint_rgb(far_xyz, far_ids, threads=1)[:-1]
    assert np.mean(np.all(rgb1 == rgb2, axis=1)) > 0.95


@given(st.integers(1, 40), st.integers(0, 200), st.integers(0, 2**32 - 1))
def test_palette_colouring_property(n_sp, n_edges, seed):
    rng = np.random.default_rng(seed)
    ids = rng.choice(np.arange(0, 10 * n_sp + 1), size=n_sp, replace=False)
    e = rng.choice(ids, size=(n_edges, 2)) if n_edges else np.zeros((0, 2), np.int64)
    e = e[e[:, 0] != e[:, 1]]
    uniq, index = cz.superpoint_palette(ids, e)
    assert index.dtype == np.uint8 and index.max(initial=0) < cz.PALETTE_SIZE
    # a superpoint shares a colour with a neighbour only when its neighbours use every colour
    a, b = np.searchsorted(uniq, e[:, 0]), np.searchsorted(uniq, e[:, 1])
    for i, j in zip(a[index[a] == index[b]], b[index[a] == index[b]]):
        nb_i = set(index[np.concatenate([b[a == i], a[b == i]])].tolist())
        nb_j = set(index[np.concatenate([b[a == j], a[b == j]])].tolist())
        assert len(nb_i) == cz.PALETTE_SIZE or len(nb_j) == cz.PALETTE_SIZE


def test_colorize_ply_keeps_original_colours(tmp_path):
    xyz, ids = _grid_cloud()
    rgb = np.random.default_rng(1).integers(0, 256, (len(xyz), 3)).astype(np.uint8)
    cloud = io.PointCloud(
        xyz,
        {
            "red": rgb[:, 0],
            "green": rgb[:, 1],
            "blue": rgb[:, 2],
            "superpoint": ids.astype(np.uint32),
        },
    )
    out = cz.colorize(cloud, threads=1)
    np.testing.assert_array_equal(out.attributes["orig_red"], rgb[:, 0])
    np.testing.assert_array_equal(out.attributes["orig_blue"], rgb[:, 2])
    assert out.attributes["red"].dtype == np.uint8
    col = np.stack([out.attributes[c] for c in ("red", "green", "blue")], 1)
    # one colour per superpoint, all from the palette
    for s in np.unique(ids)[:20]:
        assert len(np.unique(col[ids == s], axis=0)) == 1
    assert {tuple(c) for c in np.unique(col, axis=0)} <= {tuple(c) for c in cz.PALETTE}
    # colourising again keeps the first originals
    again = cz.colorize(out, threads=1)
    np.testing.assert_array_equal(again.attributes["orig_red"], rgb[:, 0])
    io.write(tmp_path / "c.ply", again)
    back = io.read(tmp_path / "c.ply")
    for k in ("red", "orig_red", "superpoint"):
        np.testing.assert_array_equal(back.attributes[k], again.attributes[k])
    assert cloud.attributes["red"] is not out.attributes["red"] and np.array_equal(
        cloud.attributes["red"], rgb[:, 0]
    )


def test_colorize_upgrades_las_point_format(tmp_path):
    xyz, ids = _grid_cloud()
    import laspy

    header = laspy.LasHeader(version="1.2", point_format=1)
    header.scales = [0.001] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.intensity = np.arange(len(xyz)) % 1000
    las.write(tmp_path / "in.las")
    cloud = io.read(tmp_path / "in.las")
    out = cz.colorize(cloud, ids, threads=1)
    io.write(tmp_path / "out.las", out, superpoints=ids)
    back = laspy.read(tmp_path / "out.las")
    assert back.header.point_format.id == 3  # format 1 + RGB
    assert not any(n.startswith("orig_") for n in back.point_format.extra_dimension_names)
    got = np.stack([back.red, back.green, back.blue], 1)
    want = cz.superpoint_rgb(xyz, ids, threads=1).astype(np.uint16) * 257
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(back.intensity, las.intensity)
    np.testing.assert_array_equal(back.superpoint, ids)


def test_colorize_errors():
    xyz, ids = _grid_cloud()
    with pytest.raises(InputError, match="no field 'superpoint'"):
        cz.colorize(io.PointCloud(xyz))
    with pytest.raises(InputError, match="superpoints"):
        cz.colorize(io.PointCloud(xyz), ids[:-1])
    with pytest.raises(InputError, match="PointCloud"):
        cz.colorize(xyz, ids)


def test_cli_colorize_and_segment_colorize(tmp_path):
    xyz, ids = _grid_cloud()
    src = io.write(tmp_path / "in.laz", io.PointCloud(xyz, {"superpoint": ids.astype(np.uint32)}))
    out = tmp_path / "col.laz"
    r = run_overseg("colorize", src, "-o", out, "--threads", "1")
    assert r.returncode == 0, r.stderr
    c = io.read(out)
    assert c.meta["point_format"] in (7, 8) and {"red", "green", "blue", "superpoint"} <= set(
        c.attributes
    )
    r = run_overseg("colorize", src, "-o", out, "--field", "nope")
    assert r.returncode == 2 and "no field 'nope'" in r.stderr
    seg = tmp_path / "seg.ply"
    r = run_overseg(*segment_argv(src, seg, n_superpoints=20, colorize=True, threads=1))
    assert r.returncode == 0, r.stderr
    s = io.read(seg)
    sp = s.attributes["superpoint"]
    col = np.stack([s.attributes[k] for k in ("red", "green", "blue")], 1)
    # the superpoint, not the input field, is what is coloured
    first = np.flatnonzero(sp == sp[0])
    assert len(np.unique(col[first], axis=0)) == 1
    assert len(np.unique(col, axis=0)) > 5


def test_colour_depth():
    xyz, ids = _grid_cloud()
    cloud = io.PointCloud(
        xyz,
        {
            "red": np.zeros(len(xyz), np.uint16),
            "green": np.zeros(len(xyz), np.uint16),
            "blue": np.zeros(len(xyz), np.uint16),
        },
    )
    wide = cz.colorize(cloud, ids, threads=1)  # uint16 input colours -> 16-bit
    narrow = cz.colorize(cloud, ids, bits=8, threads=1)
    assert wide.attributes["red"].dtype == np.uint16 and narrow.attributes["red"].dtype == np.uint8
    np.testing.assert_array_equal(
        wide.attributes["red"], narrow.attributes["red"].astype(np.uint16) * 257
    )
    assert narrow.attributes["orig_red"].dtype == np.uint16
    with pytest.raises(InputError, match="bits"):
        cz.colorize(cloud, ids, bits=12)
