"""overseg.pipeline: the stages compose to segment() exactly, share one VoxelGraph, and the
former overseg._pipeline names keep working with a DeprecationWarning."""

from __future__ import annotations

import importlib
import warnings

import numpy as np
import overseg
import pytest
from overseg import InputError, SegmentConfig, pipeline
from overseg.voxel_graph import DescriptorLayout, VoxelGraph


def scene(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    g = np.c_[rng.random((n // 2, 2)) * 30.0, rng.normal(0.0, 0.02, n // 2)]
    box = np.c_[rng.random((n - n // 2, 2)) * 6.0 + 10.0, rng.random(n - n // 2) * 5.0]
    xyz = np.r_[g, box] + [600000.0, 5000000.0, 30.0]
    feats = np.c_[rng.random(n), rng.integers(0, 255, n)].astype(np.float64)
    return xyz, feats


def by_stages(xyz, feats, count, *, threads=1, config=None):
    cfg = config or SegmentConfig()
    vs = pipeline.choose_voxel_size(xyz)
    g = pipeline.voxelize(xyz, feats, voxel_size=vs, threads=threads)
    g = pipeline.neighbours(g, config=cfg, threads=threads)
    target, scale = pipeline.target_and_scale(g, count, None, cfg.resolution, cfg, threads)
    g = pipeline.describe(g, spatial_scale=scale, config=cfg, threads=threads)
    return g, pipeline.cluster(g, target, config=cfg, threads=threads)


def test_stages_compose_to_segment_bit_identically():
    xyz, feats = scene()
    for f in (None, feats):
        g, vlab = by_stages(xyz, f, 150)
        np.testing.assert_array_equal(
            pipeline.propagate(g, vlab), overseg.segment(xyz, 150, features=f, threads=1)
        )
    g, vlab = by_stages(xyz, None, 400)
    levels, parents = pipeline.nest(g, vlab, [400, 100, 30], config=SegmentConfig(), threads=1)
    want = overseg.segment(xyz, [400, 100, 30], threads=1)
    for lab, ref in zip(levels, want):
        np.testing.assert_array_equal(pipeline.propagate(g, lab), ref)
    assert len(parents) == 2


def test_stages_do_not_modify_their_input_graph():
    xyz, feats = scene(5000)
    g0 = pipeline.voxelize(xyz, feats, voxel_size=0.3)
    assert isinstance(g0, VoxelGraph) and g0.edges is None and g0.descriptors is None
    assert g0.xyz_columns is None and g0.xyz_weight == 0.0 and g0.feature_weight == 0.0
    g1 = pipeline.neighbours(g0)
    assert g0.edges is None and g1.edges is not None and g1.neighbors is not None
    assert g1.centroids is g0.centroids  # shared, not copied
    g2 = pipeline.describe(g1, spatial_scale=5.0)
    assert g1.descriptors is None and g2.descriptors.shape == (g2.n_voxels, g2.layout.width)
    assert g2.layout.spatial_scale == 5.0 and g2.layout.xyz_columns == slice(0, 3)
    assert g2.layout.feature_columns == slice(g2.layout.width - 2, g2.layout.width)
    # the former VoxelDescriptors names read the graph
    assert g2.means is g2.centroids and g2.xyz_columns == g2.layout.xyz_columns
    assert g2.feature_weight == SegmentConfig().weights.features


def test_stage_inputs_are_checked():
    xyz, _ = scene(2000)
    with pytest.raises(InputError, match="voxel_size"):
        pipeline.voxelize(xyz, voxel_size=0)
    with pytest.raises(InputError, match="features"):
        pipeline.voxelize(xyz, np.zeros((3, 1)), voxel_size=0.3)
    g = pipeline.voxelize(xyz, voxel_size=0.3)
    with pytest.raises(InputError, match="neighbours"):
        pipeline.describe(g, spatial_scale=1.0)  # geometric descriptors need the k-NN table
    with pytest.raises(InputError, match="k:"):
        pipeline.neighbours(g, 0)


def test_tiny_graphs():
    g = pipeline.voxelize(np.zeros((4, 3)), voxel_size=0.3)
    assert g.n_voxels == 1
    g = pipeline.describe(pipeline.neighbours(g), spatial_scale=1.0)
    assert g.edges.shape == (0, 2) and g.descriptors.shape == (1, g.layout.width)
    assert pipeline.cluster(g, 5).tolist() == [0]
    assert pipeline.propagate(g, np.zeros(1, np.int64)).tolist() == [0, 0, 0, 0]
    e = pipeline.voxelize(np.zeros((0, 3)), voxel_size=0.3)
    assert e.n_voxels == 0 and pipeline.propagate(e, np.zeros(0, np.int64)).shape == (0,)


def test_segmentation_and_hierarchy_hold_one_voxel_graph():
    xyz, _ = scene(8000)
    det = overseg.segment(xyz, 60, return_details=True, threads=1)
    assert isinstance(det.graph, VoxelGraph) and isinstance(det.graph.layout, DescriptorLayout)
    assert det.voxel_inverse is det.graph.inverse and det.voxel_counts is det.graph.counts
    assert det.voxel_centroids is det.graph.centroids and det.edges is det.graph.edges
    assert det.voxel_size == det.graph.voxel_size and det.origin is det.graph.origin
    assert det.edges.dtype == np.int64 and det.voxel_inverse.dtype == np.int64
    assert det.graph.descriptors is None and det.graph.neighbors is None  # not kept
    h = overseg.segment(xyz, [60, 20], return_details=True, threads=1)
    assert isinstance(h, overseg.Hierarchy) and h.voxel_inverse is h.graph.inverse
    assert h.edges is h.graph.edges and h.voxel_size == det.voxel_size and len(h) == len(xyz)


def test_package_reexports_every_stage():
    from overseg.pipeline import stages

    for name in stages.__all__:
        assert name in pipeline.__all__ and getattr(pipeline, name) is getattr(stages, name)
    assert len(set(pipeline.__all__)) == len(pipeline.__all__)


def test_graph_fields_are_read_only():
    det = overseg.segment(scene(3000)[0], 20, return_details=True, threads=1)
    with pytest.raises(AttributeError):
        det.voxel_inverse = None
    assert "voxel id" in type(det).voxel_inverse.__doc__


def test_area_cells_count_the_occupied_cubes():
    xyz, _ = scene(6000)
    cfg = SegmentConfig()
    cells = pipeline.area_cell_keys(xyz, cfg)
    ref = len(np.unique(np.floor(xyz / cfg.area_cell).astype(np.int64), axis=0))
    assert pipeline.count_distinct_cells(cells) == ref
    assert pipeline.count_distinct_cells(cells[:0]) == 0
    local = (xyz - np.floor(xyz.min(0) / cfg.area_cell) * cfg.area_cell).astype(np.float32)
    assert pipeline.surface_area(local, config=cfg) == pytest.approx(ref * cfg.area_cell**2)
    assert pipeline.spatial_scale(100.0, 4, cfg) == cfg.spatial_alpha * 5.0


def test_voxel_descriptors_is_deprecated_and_equals_the_stages():
    xyz, feats = scene(6000)
    with pytest.warns(DeprecationWarning, match="voxelize, neighbours and describe"):
        vd = pipeline.voxel_descriptors(xyz, feats, voxel_size=0.3, threads=1)
    g = pipeline.describe(
        pipeline.neighbours(pipeline.voxelize(xyz, feats, voxel_size=0.3)), spatial_scale=1.0
    )
    np.testing.assert_array_equal(vd.descriptors, g.descriptors)
    np.testing.assert_array_equal(vd.edges, g.edges)
    assert vd.edges.dtype == np.int64 and vd.inverse.dtype == np.int64


def test_former_pipeline_names_warn_and_resolve():
    old = importlib.import_module("overseg._pipeline")
    for name, (module, new) in old.MOVED.items():
        with pytest.warns(DeprecationWarning, match=f"_pipeline.{name} is deprecated"):
            got = getattr(old, name)
        assert got is getattr(importlib.import_module(module), new)
    with pytest.raises(AttributeError):
        old.no_such_name  # noqa: B018
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert overseg.segment is pipeline.segment  # the public path does not warn


def _tiny_graphs():
    xyz, _ = scene(2000)
    g = pipeline.voxelize(xyz, voxel_size=0.5)
    return g, pipeline.neighbours(g)


NOT_A_GRAPH = [
    lambda bad: pipeline.neighbours(bad),
    lambda bad: pipeline.describe(bad, spatial_scale=1.0),
    lambda bad: pipeline.cluster(bad, 5),
    lambda bad: pipeline.nest(bad, np.zeros(3, np.int64), [5, 2]),
    lambda bad: pipeline.propagate(bad, np.zeros(3, np.int64)),
    lambda bad: pipeline.target_and_scale(bad, 5, None, 1.0),
]


@pytest.mark.parametrize("call", NOT_A_GRAPH)
@pytest.mark.parametrize("bad", [None, np.zeros((4, 3)), "cloud.las", {}])
def test_stages_name_what_is_not_a_graph(call, bad):
    want = r"^graph: expected an overseg.voxel_graph.VoxelGraph \(from pipeline.voxelize\), got "
    with pytest.raises(InputError, match=want):
        call(bad)


def test_stages_name_the_stage_to_run_first():
    g, gn = _tiny_graphs()
    with pytest.raises(InputError, match=r"cluster: graph has no edges \(run pipeline.neighbours"):
        pipeline.cluster(g, 5)
    with pytest.raises(InputError, match=r"cluster: graph has no descriptors \(run pipeline.desc"):
        pipeline.cluster(gn, 5)
    with pytest.raises(InputError, match=r"nest: graph has no descriptors \(run pipeline.describe"):
        pipeline.nest(gn, np.zeros(gn.n_voxels, np.int64), [5, 2])
    with pytest.raises(InputError, match=r"neighbours: graph has no local \(run pipeline.voxelize"):
        pipeline.neighbours(g.replace(local=None))
    # a graph of one voxel needs none of them (every stage answers without)
    one = pipeline.voxelize(np.zeros((4, 3)), voxel_size=0.3).replace(local=None)
    assert pipeline.cluster(pipeline.neighbours(one), 3).tolist() == [0]


def test_stage_arguments_are_named():
    g, gn = _tiny_graphs()
    d = pipeline.describe(gn, spatial_scale=1.0)
    m = g.n_voxels
    cases = [
        (lambda: pipeline.propagate(g, np.zeros(m + 1, np.int64)), r"voxel_labels: expected len"),
        (lambda: pipeline.propagate(g, "labels"), r"voxel_labels: expected"),
        (lambda: pipeline.cluster(d, 3.5), r"n_superpoints: expected a positive integer"),
        (lambda: pipeline.cluster(d, 5, edge_weights=np.ones(3)), r"edge_weights: expected a \("),
        (lambda: pipeline.nest(d, np.zeros(m - 1, np.int64), [5, 2]), r"finest: expected len"),
        (lambda: pipeline.nest(d, np.zeros(m, np.int64), [2, 5]), r"n_superpoints: expected st"),
        (lambda: pipeline.count_distinct_cells(np.zeros((4, 2))), r"cells: expected shape \(N, 3"),
        (lambda: pipeline.area_cell_keys("x"), r"centroids: expected"),
        (lambda: pipeline.spatial_scale(-1.0, 5), r"area: expected a finite number >= 0"),
        (lambda: pipeline.spatial_scale(10.0, [5]), r"target: expected a positive integer"),
        (lambda: pipeline.surface_area(None), r"local_xyz: expected an array, got None"),
        (lambda: pipeline.default_n_superpoints(3.5), r"voxel_xyz: expected shape \(N, 3\)"),
        (lambda: pipeline.target_and_scale(gn, 5, None, "1"), r"resolution: expected a positive"),
        (lambda: pipeline.check_k("3", None), r"k: expected a positive integer"),
    ]
    for call, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            call()
    assert pipeline.check_k(None, None) == SegmentConfig().k
