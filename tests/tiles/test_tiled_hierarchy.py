"""Nested levels and the superpoint graph of tiled runs: global ids, global agglomeration,
cross-border edges, against an untiled numpy reference over the same finest labels."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import segment_argv
from overseg import SegmentConfig, io, ops, synthetic
from overseg.graph import load_graphs, superpoint_graphs
from overseg.tiles import segment_files, segment_tiles
from scipy.sparse.csgraph import connected_components

TILE = 20.0
HALO = 3.0
VOXEL = 0.2
COUNTS = [600, 150, 40]
# no height column: the local ground estimate looks 25 m around, beyond any halo, so only its
# column may differ between a tile and the whole scan
CFG = SegmentConfig().replace(weights={"height": 0.0})
KW = {
    "tile_size": TILE,
    "halo": HALO,
    "voxel_size": VOXEL,
    "model": None,
    "config": CFG,
    "scheduler": "serial",
}


@pytest.fixture(scope="module")
def scene():
    """A 40 m x 40 m urban scene (four 20 m tiles), at UTM-like coordinates."""
    return synthetic.generate_scene(
        "urban", n_points=30_000, seed=5, extent=(500000.0, 5000000.0, 500040.0, 5000040.0)
    )


@pytest.fixture(scope="module")
def tiled(scene):
    return segment_tiles(scene.xyz, COUNTS, return_graphs=True, graph_labels=scene.labels, **KW)


def tile_key(xyz):
    t = np.floor(xyz[:, :2] / TILE).astype(np.int64)
    return t[:, 1] * (1 << 20) + t[:, 0]


def voxel_graph(xyz, labels):
    """The untiled reference: voxels of the whole scan, their k-NN graph (as segment() builds
    it) and the finest id of each voxel (that of its first point)."""
    grid = ops.voxelize(xyz, VOXEL)
    local = (grid.means - grid.origin).astype(np.float32)
    _, edges = ops.knn_graph(local, max(CFG.k, CFG.feature_k), CFG.k)
    first = np.full(grid.n_voxels, len(xyz))
    np.minimum.at(first, grid.inverse, np.arange(len(xyz)))
    return grid, edges, labels[first]


def region_graph_ref(grid, edges, vlab):
    """Region pairs and boundary counts, weights and centroids by plain numpy."""
    a, b = vlab[edges[:, 0]], vlab[edges[:, 1]]
    cross = a != b
    key = np.stack([np.minimum(a, b)[cross], np.maximum(a, b)[cross]], axis=1)
    pairs, bnd = np.unique(key, axis=0, return_counts=True)
    s = int(vlab.max()) + 1
    w = np.bincount(vlab, weights=grid.counts, minlength=s)
    cen = np.stack(
        [np.bincount(vlab, weights=grid.counts * grid.means[:, c], minlength=s) for c in range(3)],
        axis=1,
    )
    return pairs, bnd.astype(float), w, cen / w[:, None]


def connected(edges, labels):
    n = len(labels)
    keep = labels[edges[:, 0]] == labels[edges[:, 1]]
    e = edges[keep]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    return len(np.unique(comp)) == int(labels.max()) + 1


def test_levels_are_global_nested_connected_and_hit_counts(scene, tiled):
    levels, _ = tiled
    assert len(levels) == len(COUNTS)
    grid, edges, _ = voxel_graph(scene.xyz, levels[0])
    for lvl, (lab, c) in enumerate(zip(levels, COUNTS)):
        assert lab.shape == (len(scene.xyz),) and lab.dtype == np.int64
        np.testing.assert_array_equal(np.unique(lab), np.arange(lab.max() + 1))  # global, no gaps
        if lvl:
            assert abs(int(lab.max()) + 1 - c) <= 0.1 * c
            # nested: every finer superpoint lies in exactly one coarser one
            fine = levels[lvl - 1]
            pairs = np.unique(np.stack([fine, lab], axis=1), axis=0)
            assert len(pairs) == int(fine.max()) + 1
            first = np.full(grid.n_voxels, len(lab))
            np.minimum.at(first, grid.inverse, np.arange(len(lab)))
            assert connected(edges, lab[first]), f"level {lvl} has a disconnected superpoint"


def test_region_graph_equals_the_untiled_reference(scene, monkeypatch):
    """The key check: the region graph pass 3 assembles from tiles is the one built from all
    voxels at once (same edges, boundary weights, weights, xyz and descriptor means)."""
    from overseg import hierarchy, pipeline
    from overseg.pipeline import spatial_scale

    seen = {}
    real_nest = hierarchy.nest

    def spy(graph, *args, **kwargs):
        seen["graph"] = graph
        return real_nest(graph, *args, **kwargs)

    monkeypatch.setattr(hierarchy, "nest", spy)
    levels = segment_tiles(scene.xyz, COUNTS, **KW)
    rg = seen["graph"]
    grid, edges, vlab = voxel_graph(scene.xyz, levels[0])
    pairs, bnd, w, cen = region_graph_ref(grid, edges, vlab)
    np.testing.assert_array_equal(rg.edges, pairs)
    np.testing.assert_array_equal(rg.boundary, bnd)
    np.testing.assert_allclose(rg.weights, w)
    # cross-border pairs are present (each exactly once, as the boundary counts show)
    tk = tile_key(cen)
    assert (tk[pairs[:, 0]] != tk[pairs[:, 1]]).any()
    # xyz columns: centroids in one frame, at segment()'s spatial scale for the whole scan
    ac = CFG.area_cell
    area = len(np.unique(np.floor(grid.means / ac).astype(np.int64), axis=0)) * ac * ac
    scale = spatial_scale(area, COUNTS[0], CFG)
    t = np.floor(scene.xyz[:, :2] / TILE).astype(np.int64)
    iy, ix = min(zip(t[:, 1].tolist(), t[:, 0].tolist()))  # the frame: the corner of the first tile
    origin = np.array([ix * TILE, iy * TILE, 0.0])
    np.testing.assert_allclose(
        rg.features[:, :3], (cen - origin) * CFG.weights.xyz / scale, atol=1e-9
    )
    # the other columns: region means of the descriptors of the whole scan
    vd = pipeline.voxelize(scene.xyz, voxel_size=VOXEL, threads=1)
    vd = pipeline.neighbours(vd, config=CFG, threads=1)
    vd = pipeline.describe(vd, spatial_scale=1.0, config=CFG, threads=1)
    ref = (
        np.stack(
            [
                np.bincount(vlab, weights=grid.counts * vd.descriptors[:, c], minlength=len(w))
                for c in range(vd.descriptors.shape[1])
            ],
            axis=1,
        )
        / w[:, None]
    )
    np.testing.assert_allclose(rg.features[:, 3:], ref[:, 3:], atol=1e-4)


def test_graph_equals_the_untiled_graph_and_crosses_borders(scene, tiled):
    levels, graphs = tiled
    assert [g.n_superpoints for g in graphs] == [int(lab.max()) + 1 for lab in levels]
    grid, edges, vlab = voxel_graph(scene.xyz, levels[0])
    parents = [g.parent for g in graphs[:-1]]
    ref = superpoint_graphs(
        scene.xyz,
        vlab,
        edges,
        node_of_point=grid.inverse,
        node_xyz=grid.means,
        parents=parents,
        labels=scene.labels,
    )
    for g, r in zip(graphs, ref):
        np.testing.assert_array_equal(g.edge_index, r.edge_index)
        np.testing.assert_array_equal(g.boundary_size, r.boundary_size)
        np.testing.assert_array_equal(g.size, r.size)
        np.testing.assert_array_equal(g.majority_label, r.majority_label)
        for name in (
            "centroid",
            "extent",
            "eigenvalues",
            "offset_mean",
            "offset_std",
            "centroid_offset",
            "size_ratio",
        ):
            np.testing.assert_allclose(
                getattr(g, name), getattr(r, name), rtol=1e-7, atol=1e-7, err_msg=name
            )
        # symmetric, only between adjacent superpoints, edges across tile borders present
        src, dst = g.edge_index
        fwd = set(zip(src.tolist(), dst.tolist()))
        assert fwd == set(zip(dst.tolist(), src.tolist()))
    g0 = graphs[0]
    tk = tile_key(g0.centroid)
    assert (tk[g0.edge_index[0]] != tk[g0.edge_index[1]]).any()


def test_a_coarse_superpoint_spans_tile_borders():
    """A flat ground plane cut into four tiles: at 4 superpoints, some must cross a border."""
    rng = np.random.default_rng(0)
    n = 20_000
    xyz = np.column_stack(
        [rng.uniform(0, 40, n), rng.uniform(0, 40, n), rng.normal(0, 0.01, n)]
    ) + [300000.0, 0.0, 10.0]
    levels = segment_tiles(xyz, [400, 40, 4], **KW)
    tk = tile_key(xyz)
    coarse = levels[-1]
    assert int(coarse.max()) + 1 == 4
    spans = [len(np.unique(tk[coarse == c])) for c in range(4)]
    assert max(spans) > 1
    # the finest level is the plain tiled partition
    np.testing.assert_array_equal(levels[0], segment_tiles(xyz, 400, **KW))


def test_serial_and_process_pool_give_identical_ids(scene, tiled):
    kw = dict(KW, scheduler="processes", workers=2)
    levels, graphs = segment_tiles(
        scene.xyz, COUNTS, return_graphs=True, graph_labels=scene.labels, **kw
    )
    for a, b in zip(levels, tiled[0]):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(graphs[1].edge_index, tiled[1][1].edge_index)
    np.testing.assert_array_equal(graphs[1].offset_std, tiled[1][1].offset_std)


def _tiled_argv(src, out, counts: str, gpath, **options) -> list[str]:
    """``overseg segment`` of ``src`` tiled as the in-memory runs here, levels and graph."""
    return segment_argv(
        src, out, tile_size=TILE, halo=HALO, voxel_size=VOXEL, n_superpoints=counts, graph=gpath,
        scheduler="serial", **options
    )


def test_streamed_files_through_the_cli(scene, tmp_path, capsys):
    import laspy
    from overseg.cli import main

    cloud = io.PointCloud(scene.xyz, {"classification": scene.labels.astype(np.uint8) + 2})
    folder = tmp_path / "in"
    folder.mkdir()
    tk = tile_key(scene.xyz)
    for i, t in enumerate(np.unique(tk)):
        io.write(folder / f"t{i}.las", cloud.subset(np.flatnonzero(tk == t)))
    out, gpath = tmp_path / "out", tmp_path / "graph.npz"
    argv = _tiled_argv(folder, out, ",".join(map(str, COUNTS)), gpath)
    assert main(argv) == 0
    assert "nested" in capsys.readouterr().out
    files = sorted(out.glob("*.las"))
    assert len(files) == len(np.unique(tk)) > 1
    cols = {f"superpoint_{lvl}": [] for lvl in range(3)}
    n = 0
    for f in files:
        las = laspy.read(f)
        n += len(las.points)
        np.testing.assert_array_equal(las["superpoint"], las["superpoint_0"])
        for name in cols:
            cols[name].append(np.asarray(las[name], np.int64))
    assert n == len(scene.xyz)
    lab = [np.concatenate(cols[f"superpoint_{lvl}"]) for lvl in range(3)]
    for lvl in range(3):
        np.testing.assert_array_equal(
            np.unique(lab[lvl]), np.arange(lab[lvl].max() + 1)
        )  # one id space over the files
    for lvl in (1, 2):
        assert (
            len(np.unique(np.stack([lab[lvl - 1], lab[lvl]], axis=1), axis=0))
            == lab[lvl - 1].max() + 1
        )
    graphs = load_graphs(gpath)
    assert [g.n_superpoints for g in graphs] == [int(x.max()) + 1 for x in lab]
    assert graphs[0].size.sum() == n and graphs[0].majority_label is not None
    # a re-run finds the job done
    assert main(argv) == 0
    assert "already done" in capsys.readouterr().out


def test_in_memory_tiled_cli_run_with_graph(scene, tmp_path):
    """A non-LAS input with --tile-size goes through segment_tiles: levels and graph too."""
    from overseg.cli import main

    src, out, gpath = tmp_path / "scan.npz", tmp_path / "out.npz", tmp_path / "g.npz"
    io.write(src, io.PointCloud(scene.xyz, {"intensity": scene.attributes["intensity"]}))
    # issue 21: no attribute columns by default, so name the one the graph should carry
    assert main(_tiled_argv(src, out, "600,150", gpath, features="intensity")) == 0
    back = io.read(out)
    graphs = load_graphs(gpath)
    assert [g.n_superpoints for g in graphs] == [
        int(back.attributes[f"superpoint_{lvl}"].max()) + 1 for lvl in (0, 1)
    ]
    assert graphs[0].attribute_names == ("intensity",)


def test_streamed_resume_reuses_level_results(scene, tmp_path, monkeypatch):
    from overseg.tiles import levels

    src = tmp_path / "scan.las"
    io.write(src, io.PointCloud(scene.xyz, {}))
    kw = {k: v for k, v in KW.items() if k != "config"}
    first = segment_files(src, tmp_path / "a", COUNTS, keep_state=True, **kw)
    (tmp_path / "a" / "scan.las").unlink()
    calls = []
    real = levels.levels_task
    monkeypatch.setattr(levels, "levels_task", lambda *a: calls.append(a) or real(*a))
    again = segment_files(src, tmp_path / "a", COUNTS, keep_state=True, **kw)
    assert not calls and again.level_superpoints == first.level_superpoints
    a = laspy_ids(tmp_path / "a" / "scan.las")
    mem = segment_tiles(
        io.read(src).xyz, COUNTS, **kw
    )  # the coordinates as stored (LAS scales them)
    for lvl in range(3):
        np.testing.assert_array_equal(a[lvl], mem[lvl])


def laspy_ids(path):
    import laspy

    las = laspy.read(path)
    return [np.asarray(las[f"superpoint_{lvl}"], np.int64) for lvl in range(3)]


def test_validation(scene):
    from overseg import InputError

    with pytest.raises(InputError, match="strictly decreasing"):
        segment_tiles(scene.xyz, [100, 400], **KW)
    with pytest.raises(InputError, match="regularization"):
        segment_tiles(scene.xyz, None, regularization=[0.1, 0.5], **KW)
    with pytest.raises(InputError, match="graph_labels"):
        segment_tiles(scene.xyz, 100, return_graphs=True, graph_labels=np.zeros(3, int), **KW)


def test_quality_close_to_untiled(scene):
    """Coarse levels of the tiled run score about like the untiled nested run (loose check;
    the numbers are printed for the record)."""
    from overseg import segment
    from overseg.protocol import evaluate_partition, sample

    kw = {k: v for k, v in KW.items() if k not in ("tile_size", "halo", "scheduler")}
    untiled = segment(scene.xyz, COUNTS, threads=1, **kw)
    tiled = segment_tiles(scene.xyz, COUNTS, **KW)
    s = sample(scene.xyz, scene.labels)
    for lvl in (1, 2):
        u = evaluate_partition(scene.xyz, scene.labels, untiled[lvl], sampled=s)
        t = evaluate_partition(scene.xyz, scene.labels, tiled[lvl], sampled=s)
        print(
            f"level {lvl}: untiled OOA/BR/BP {u['ooa']:.1f}/{u['br']:.1f}/{u['bp']:.1f} "
            f"({u['n_superpoints']}), "
            f"tiled {t['ooa']:.1f}/{t['br']:.1f}/{t['bp']:.1f} ({t['n_superpoints']})"
        )
        assert t["ooa"] > u["ooa"] - 10.0
