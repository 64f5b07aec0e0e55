"""overseg.hierarchy: nested levels equal the continued greedy; nesting, connectivity, counts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import cli_argv, segment_argv
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from overseg.hierarchy import (
    RegionGraph,
    check_counts,
    check_regularizations,
    compose,
    contract,
    nest,
)
from scipy.sparse.csgraph import connected_components


def _graph(n=2500, seed=0, k=6, c=2):
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3)) * np.array([3.0, 3.0, 0.5])
    edges = ops.knn_edges(xyz, k)
    feats = np.concatenate([xyz, rng.random((n, c))], axis=1)
    weights = rng.integers(1, 6, n).astype(np.float64)
    return edges, feats, weights


def contract_ref(edges, labels, feats, weights, edge_weights=None):
    """Region graph written out with loops and dicts."""
    s = int(labels.max()) + 1
    mass = np.zeros(s)
    acc = np.zeros((s, feats.shape[1]))
    for i, r in enumerate(labels):
        mass[r] += weights[i]
        acc[r] += weights[i] * feats[i]
    bnd: dict = {}
    for q, (u, v) in enumerate(edges):
        a, b = labels[u], labels[v]
        if a != b:
            key = (min(a, b), max(a, b))
            bnd[key] = bnd.get(key, 0.0) + (1.0 if edge_weights is None else edge_weights[q])
    keys = sorted(bnd)
    return (
        acc / mass[:, None],
        mass,
        np.array(keys, dtype=np.int64).reshape(-1, 2),
        np.array([bnd[k] for k in keys]),
    )


def _connected(edges, labels, members):
    """Every region of `labels` is connected in the node graph."""
    n = len(labels)
    keep = labels[edges[:, 0]] == labels[edges[:, 1]]
    e = edges[keep]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    # one component per region
    return len(np.unique(comp)) == members


def test_contract_matches_reference():
    edges, feats, w = _graph(n=600)
    lab = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=50)
    ew = np.random.default_rng(1).random(len(edges))
    dup = np.concatenate([edges, edges[:, ::-1]])  # directions and duplicates add up
    g = contract(dup, lab, feats, w, np.concatenate([ew, ew]))
    mean, mass, pairs, bnd = contract_ref(dup, lab, feats, w, np.concatenate([ew, ew]))
    np.testing.assert_allclose(g.features, mean, rtol=1e-12)
    np.testing.assert_allclose(g.weights, mass)
    np.testing.assert_array_equal(g.edges, pairs)
    np.testing.assert_allclose(g.boundary, bnd, rtol=1e-12)


@pytest.mark.parametrize(
    "knobs",
    [{}, {"boundary_exponent": 1.0}, {"boundary_weight": 0.02}, {"size_exponent": 0.5}],
    ids=["ward", "boundary_exponent", "boundary_weight", "size_exponent"],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_contracted_greedy_equals_continued_greedy(knobs, seed):
    """Exact greedy on the nodes to c2 == exact greedy to c1, then on the contracted graph to c2.

    Continuous random features make exact key ties between different pairs (where rounding of
    the means could pick another order) practically impossible; equal ids break ties the
    same way in both runs because region ids are ordered by smallest member node.
    """
    edges, feats, w = _graph(seed=seed)
    c1, c2, c3 = 300, 60, 12
    direct = [
        ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=c, **knobs)
        for c in (c1, c2, c3)
    ]
    g = contract(edges, direct[0], feats, w)
    parents = nest(g, [c2, c3], **knobs)
    levels = compose(direct[0], parents)
    for got, want in zip(levels, direct):
        np.testing.assert_array_equal(got, want)


def test_regularization_levels_equal_continued_greedy():
    edges, feats, w = _graph(seed=4)
    regs = [0.002, 0.02, 0.2]
    direct = [ops.cluster_superpoints(edges, feats, weights=w, regularization=r) for r in regs]
    parents = nest(contract(edges, direct[0], feats, w), regularization=regs[1:])
    for got, want in zip(compose(direct[0], parents), direct):
        np.testing.assert_array_equal(got, want)
    counts = [int(x.max()) + 1 for x in direct]
    assert counts[0] > counts[1] > counts[2]


def test_boundary_weights_carry_over_with_edge_weights():
    """Boundary knobs use s_ab: the contracted boundary (summed edge weights) keeps the order."""
    edges, feats, w = _graph(seed=5)
    ew = np.random.default_rng(0).integers(1, 4, len(edges)).astype(np.float64)
    kw = dict(boundary_exponent=1.0)
    d1 = ops.cluster_superpoints(edges, feats, weights=w, edge_weights=ew, n_superpoints=200, **kw)
    d2 = ops.cluster_superpoints(edges, feats, weights=w, edge_weights=ew, n_superpoints=40, **kw)
    p = nest(contract(edges, d1, feats, w, ew), [40], **kw)[0]
    np.testing.assert_array_equal(p[d1], d2)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(2, 300),
    seed=st.integers(0, 10_000),
    counts=st.lists(st.integers(1, 120), min_size=1, max_size=4, unique=True),
    k=st.integers(1, 5),
    coarsen=st.sampled_from([None, 1.5]),
)
def test_levels_nest_stay_connected_and_hit_counts(n, seed, counts, k, coarsen):
    counts = sorted(counts, reverse=True)
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3))
    if seed % 3 == 0:
        xyz = np.round(xyz * 3) / 3  # many duplicate points: ties everywhere
    edges = ops.knn_edges(xyz, min(k, n - 1))
    feats = xyz if seed % 2 else rng.random((n, 2))
    first = ops.cluster_superpoints(edges, feats, n_superpoints=min(n, counts[0] * 2))
    parents = nest(contract(edges, first, feats), counts, coarsen=coarsen)
    levels = compose(first, parents)
    n_comp = connected_components(
        sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)),
        directed=False,
    )[0]
    for lvl in range(1, len(levels)):
        lab, prev = levels[lvl], levels[lvl - 1]
        s = int(lab.max()) + 1
        assert np.array_equal(np.unique(lab), np.arange(s))
        # nested: every finer region lies inside one coarser region
        assert len(np.unique(np.stack([prev, lab]), axis=1).T) == int(prev.max()) + 1
        assert _connected(edges, lab, s)
        target = counts[lvl - 1]
        prev_count = int(prev.max()) + 1
        # exact count unless the graph has more components (never merged)
        assert s == min(prev_count, max(target, n_comp))


def test_hits_counts_on_a_voxel_graph():
    edges, feats, w = _graph(n=4000, seed=7)
    first = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=800, coarsen=1.5)
    counts = [400, 100, 25]
    levels = compose(first, nest(contract(edges, first, feats, w), counts))
    assert [int(x.max()) + 1 for x in levels] == [800] + counts


def test_region_graph_input_from_tiles():
    """nest() runs on any region statistics, e.g. a superpoint graph stitched from tiles."""
    edges, feats, w = _graph(n=1500, seed=8)
    lab = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=120)
    ref = contract(edges, lab, feats, w)
    g = RegionGraph(
        features=ref.features, weights=ref.weights, edges=ref.edges, boundary=ref.boundary
    )
    p = nest(g, [30])[0]
    np.testing.assert_array_equal(
        p[lab], ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=30)
    )


def test_validation():
    assert check_counts([2000, 400, 100]) == [2000, 400, 100]
    with pytest.raises(InputError, match="strictly decreasing"):
        check_counts([100, 400])
    with pytest.raises(InputError, match="strictly decreasing"):
        check_counts([100, 100])
    with pytest.raises(InputError, match="positive integer"):
        check_counts([100, 0])
    with pytest.raises(InputError, match="positive integer"):
        check_counts([100, 2.5])
    with pytest.raises(InputError, match="empty"):
        check_counts([])
    with pytest.raises(InputError, match="sequence"):
        check_counts("100")
    assert check_regularizations([0.1, 1]) == [0.1, 1.0]
    with pytest.raises(InputError, match="strictly increasing"):
        check_regularizations([1.0, 0.1])
    with pytest.raises(InputError, match="finite"):
        check_regularizations([0.1, float("nan")])
    edges, feats, w = _graph(n=50)
    lab = ops.cluster_superpoints(edges, feats, n_superpoints=10)
    g = contract(edges, lab, feats)
    with pytest.raises(InputError, match="exactly one"):
        nest(g)
    with pytest.raises(InputError, match="exactly one"):
        nest(g, [5], [0.1])
    with pytest.raises(InputError, match="RegionGraph"):
        nest(object(), [5])
    with pytest.raises(InputError, match="labels"):
        contract(edges, lab[:-1], feats)
    with pytest.raises(InputError, match="consecutive"):
        contract(edges, np.where(lab == 0, 1, lab), feats)
    with pytest.raises(InputError, match="weights"):
        contract(edges, lab, feats, -np.ones(len(feats)))
    with pytest.raises(InputError, match="edges"):
        contract(np.array([[0, 99]]), lab, feats)
    with pytest.raises(InputError, match="weights"):
        RegionGraph(
            features=g.features, weights=np.zeros(len(g)), edges=g.edges, boundary=g.boundary
        )
    empty = contract(
        np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    )
    assert len(empty) == 0 and nest(empty, [3])[0].shape == (0,)


def test_feature_scales():
    edges, feats, w = _graph(n=1200, seed=9)
    lab = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=150)
    g = contract(edges, lab, feats, w)
    plain = nest(g, [40, 10])
    c = feats.shape[1]
    # a uniform multiplier scales every key alike: same levels
    same = nest(g, [40, 10], feature_scales=[np.full(c, 3.0), None])
    for a, b in zip(plain, same):
        np.testing.assert_array_equal(a, b)
    # per-column multipliers: level l clusters the scaled means
    scale = np.r_[0.2, 0.2, 0.2, np.ones(c - 3)]
    got = nest(g, [40], feature_scales=[scale])[0]
    scaled = RegionGraph(
        features=g.features * scale, weights=g.weights, edges=g.edges, boundary=g.boundary
    )
    np.testing.assert_array_equal(got, nest(scaled, [40])[0])
    assert not np.array_equal(got, plain[0])
    with pytest.raises(InputError, match="feature_scales"):
        nest(g, [40, 10], feature_scales=[scale])
    with pytest.raises(InputError, match="feature_scales"):
        nest(g, [40], feature_scales=[np.ones(c + 1)])


# ---------------------------------------------------------------- overseg.segment with levels


@pytest.fixture(scope="module")
def scene():
    from overseg import synthetic

    return synthetic.generate_scene("urban", n_points=40_000, seed=3, utm_offset=True)


def _voxel_connected(det, lvl) -> bool:
    lab = det.levels[lvl].voxel_labels
    return _connected(det.edges, lab, int(lab.max()) + 1)


def test_segment_levels_nest_connect_and_hit_counts(scene):
    import overseg

    counts = [800, 200, 50, 12]
    det = overseg.segment(scene.xyz, counts, model=None, threads=1, return_details=True)
    assert isinstance(det, overseg.Hierarchy)
    assert len(det.levels) == 4
    for lvl, (lv, c) in enumerate(zip(det.levels, counts)):
        assert abs(lv.n_superpoints - c) <= 0.1 * c
        assert lv.target == c and lv.regularization is None
        assert lv.labels.shape == (len(scene.xyz),) and lv.labels.dtype == np.int64
        np.testing.assert_array_equal(lv.labels, lv.voxel_labels[det.voxel_inverse])
        assert lv.sizes.sum() == len(scene.xyz)
        np.testing.assert_allclose(
            lv.centroids,
            np.stack([scene.xyz[lv.labels == i].mean(0) for i in range(lv.n_superpoints)]),
            atol=1e-6,
        )
        assert _voxel_connected(det, lvl)
        if lvl + 1 < len(counts):
            nxt = det.levels[lvl + 1]
            np.testing.assert_array_equal(nxt.labels, lv.parent[lv.labels])
            assert lv.parent.shape == (lv.n_superpoints,)
        else:
            assert lv.parent is None
    # the plain result: one (N,) array per level, equal to the details' labels
    labs = overseg.segment(scene.xyz, counts, model=None, threads=1)
    assert isinstance(labs, list) and len(labs) == 4
    for a, lv in zip(labs, det.levels):
        np.testing.assert_array_equal(a, lv.labels)


def test_finest_level_equals_a_single_level_run(scene):
    import overseg

    single = overseg.segment(scene.xyz, 600, model=None, threads=1)
    labs = overseg.segment(scene.xyz, [600, 100], model=None, threads=1)
    np.testing.assert_array_equal(labs[0], single)
    assert isinstance(single, np.ndarray) and single.ndim == 1


def test_regularization_levels(scene):
    import overseg

    labs = overseg.segment(
        scene.xyz[:20000], regularization=[0.01, 0.1, 1.0], model=None, threads=1
    )
    counts = [int(x.max()) + 1 for x in labs]
    assert counts[0] > counts[1] > counts[2] >= 1
    for fine, coarse in zip(labs, labs[1:]):
        assert len(np.unique(np.stack([fine, coarse]), axis=1).T) == int(fine.max()) + 1


def test_segment_level_validation(scene):
    import overseg

    xyz = scene.xyz[:2000]
    with pytest.raises(InputError, match="strictly decreasing"):
        overseg.segment(xyz, [100, 400], model=None)
    with pytest.raises(InputError, match="strictly decreasing"):
        overseg.segment(xyz, [100, 100], model=None)
    with pytest.raises(InputError, match="positive integer"):
        overseg.segment(xyz, [100, -1], model=None)
    with pytest.raises(InputError, match="empty"):
        overseg.segment(xyz, [], model=None)
    with pytest.raises(InputError, match="one of them"):
        overseg.segment(xyz, [100, 10], regularization=0.1, model=None)
    with pytest.raises(InputError, match="strictly increasing"):
        overseg.segment(xyz, regularization=[1.0, 0.1], model=None)
    # one-element list: a list of one level
    out = overseg.segment(xyz, [50], model=None, threads=1)
    assert isinstance(out, list) and len(out) == 1 and int(out[0].max()) + 1 == 50


def test_tiny_clouds_with_levels():
    import overseg

    one = overseg.segment(np.zeros((5, 3)), [3, 1], model=None)
    assert [x.tolist() for x in one] == [[0] * 5, [0] * 5]
    empty = overseg.segment(np.zeros((0, 3)), [3, 1], model=None, return_details=True)
    assert [lv.n_superpoints for lv in empty.levels] == [0, 0]


def test_graphs_from_segment_details(scene):
    import overseg
    from overseg.graph import graphs_from_details

    xyz = scene.xyz[:15000]
    det = overseg.segment(xyz, [300, 60], model=None, threads=1, return_details=True)
    graphs = graphs_from_details(det, xyz, labels=scene.labels[:15000])
    assert [g.n_superpoints for g in graphs] == det.n_superpoints
    np.testing.assert_array_equal(graphs[0].parent, det.levels[0].parent)
    for g, lv in zip(graphs, det.levels):
        np.testing.assert_allclose(g.centroid, lv.centroids, atol=1e-6)
        np.testing.assert_array_equal(g.size, lv.sizes)
        src, dst = g.edge_index
        adjacent = {
            (int(a), int(b))
            for a, b in zip(lv.voxel_labels[det.edges[:, 0]], lv.voxel_labels[det.edges[:, 1]])
            if a != b
        }
        assert {(int(a), int(b)) for a, b in zip(src, dst)} == adjacent | {
            (b, a) for a, b in adjacent
        }
    single = overseg.segment(xyz, 300, model=None, threads=1, return_details=True)
    g1 = graphs_from_details(single, xyz)
    assert len(g1) == 1 and g1[0].n_superpoints == 300


def test_cli_levels_graph_and_render(tmp_path, scene):
    from overseg import io
    from overseg.cli import main
    from overseg.graph import load_graphs

    src = tmp_path / "scene.las"
    cloud = io.PointCloud(
        xyz=scene.xyz[:20000], attributes={"intensity": (np.arange(20000) % 300).astype(np.uint16)}
    )
    io.write(src, cloud)
    out = tmp_path / "out.las"
    graph = tmp_path / "g.npz"
    # issue 21: no attribute columns by default (DEFAULT_ATTRIBUTES), so name the one wanted
    rc = main(segment_argv(src, out, n_superpoints="400,100,25", graph=graph, features="intensity"))
    assert rc == 0
    back = io.read(out)
    assert len(back) == 20000
    for lvl, c in enumerate([400, 100, 25]):
        assert int(back.attributes[f"superpoint_{lvl}"].max()) + 1 == c
    np.testing.assert_array_equal(back.attributes["superpoint"], back.attributes["superpoint_0"])
    np.testing.assert_array_equal(back.attributes["intensity"], cloud.attributes["intensity"])
    graphs = load_graphs(graph)
    assert [g.n_superpoints for g in graphs] == [400, 100, 25]
    assert graphs[0].attribute_names == ("intensity",)
    png = tmp_path / "l1.png"
    assert main(["render", str(out), "-o", str(png), "--level", "1"]) == 0 and png.exists()
    assert main(["render", str(out), "-o", str(png), "--superpoints", "superpoint_2"]) == 0
    assert main(["render", str(out), "-o", str(png), "--level", "7"]) == 2
    with pytest.raises(SystemExit) as exc:  # argparse: the usage error exits with code 2
        main(["segment", str(src), "-o", str(out), "--n-superpoints", "100,400", "--model", "none"])
    assert exc.value.code == 2
    # tiled (streamed) runs make nested levels too (tests/test_tiled_hierarchy.py covers them)
    argv = segment_argv(src, out, n_superpoints="400,100", tile_size=20, scheduler="serial")
    assert main(argv) == 0
    assert int(io.read(out).attributes["superpoint_1"].max()) + 1 == 100
    assert main(cli_argv("segment", src, o=out, graph=tmp_path / "g.txt", model="none")) == 2


def test_evaluate_nested_rows_and_cost():
    from overseg import evaluate as ev

    res = ev.evaluate(
        ["synthetic:urban:20000:1"], ["overseg-geometric"], [300, 80], threads=1, nested=True
    )
    nested = [r for r in res["results"] if r["method"] == "overseg-geometric-nested"]
    assert [r["target"] for r in nested] == [300, 80]
    assert [r["n_superpoints"] for r in nested] == [300, 80]
    for r in nested:
        assert 0 <= r["ooa"] <= 100 and 0 <= r["br"] <= 100 and 0 <= r["bp"] <= 100
    cost = {c["target"]: c for c in res["nesting_cost"]}
    assert set(cost) == {300, 80}
    # the finest level is the same clustering as the separate run at that count
    assert cost[300]["d_ooa"] == 0 and cost[300]["d_br"] == 0 and cost[300]["d_bp"] == 0
    assert "nesting cost" in ev.to_markdown(res)
    with pytest.raises(InputError, match="overseg"):
        ev.evaluate_nested(None, "grid", [10])


def test_region_graph_from_tile_sums_equals_contract():
    """Partial sums per 'tile' (a tiled run's hand-over) rebuild the contracted graph exactly."""
    from overseg.hierarchy import region_graph_from_sums

    edges, feats, w = _graph(n=2000, seed=11)
    lab = ops.cluster_superpoints(edges, feats, weights=w, n_superpoints=150)
    ref = contract(edges, lab, feats, w)
    rng = np.random.default_rng(0)
    tile = rng.integers(0, 4, len(feats))  # arbitrary tiles: regions are cut by them
    ids, ws, sums, pairs, bnd = [], [], [], [], []
    for t in range(4):
        inside = tile == t
        r, inv = np.unique(lab[inside], return_inverse=True)
        ids.append(r)
        ws.append(np.bincount(inv, weights=w[inside]))
        sums.append(
            np.stack(
                [
                    np.bincount(inv, weights=(w * feats[:, c])[inside])
                    for c in range(feats.shape[1])
                ],
                1,
            )
        )
        # each tile reports the edges whose first node it owns, with its label pairs and counts
        own = edges[tile[edges[:, 0]] == t]
        la, lb = lab[own[:, 0]], lab[own[:, 1]]
        pr, cnt = np.unique(
            np.stack([lb, la], 1), axis=0, return_counts=True
        )  # direction does not matter
        pairs.append(pr)
        bnd.append(cnt.astype(float))
    g = region_graph_from_sums(
        np.concatenate(ids),
        np.concatenate(ws),
        np.concatenate(sums),
        np.concatenate(pairs),
        np.concatenate(bnd),
    )
    np.testing.assert_allclose(g.features, ref.features, rtol=1e-12)
    np.testing.assert_allclose(g.weights, ref.weights)
    np.testing.assert_array_equal(g.edges, ref.edges)
    np.testing.assert_allclose(g.boundary, ref.boundary)
    np.testing.assert_array_equal(nest(g, [40])[0], nest(ref, [40])[0])
    with pytest.raises(InputError, match="contribution"):
        region_graph_from_sums([0, 2], [1.0, 1.0], np.ones((2, 1)), np.zeros((0, 2), dtype=int))


@pytest.mark.slow
def test_levels_in_learned_mode(scene):
    """Model mode: the xyz columns appended to the embeddings are the ones rescaled per level."""
    import overseg

    pytest.importorskip("torch")
    det = overseg.segment(scene.xyz[:20000], [200, 50, 10], threads=1, return_details=True)
    assert det.mode == "model" and det.n_superpoints == [200, 50, 10]
    for fine, coarse in zip(det.levels, det.levels[1:]):
        np.testing.assert_array_equal(coarse.voxel_labels, fine.parent[fine.voxel_labels])
    assert all(_voxel_connected(det, lvl) for lvl in range(3))
