"""overseg.graph: superpoint graph features against a plain per-superpoint numpy reference."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from overseg.graph import (
    EDGE_FEATURES,
    NODE_FEATURES,
    SuperpointGraph,
    load_graphs,
    save_graphs,
    superpoint_graph,
    superpoint_graphs,
)
from overseg.hierarchy import compose, contract, nest

HAS_PYG = importlib.util.find_spec("torch_geometric") is not None


# ---------------------------------------------------------------- reference


def eigen_ref(pts: np.ndarray):
    """Per-superpoint covariance features, written out with np.cov as geometric_features
    defines them."""
    if len(pts) < 2 or not (np.abs(pts - pts[0]).max() > 0):
        return 0.0, 0.0, 1.0, 0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3)
    cov = np.cov(pts.T, bias=True)
    lam, vec = np.linalg.eigh(cov)
    order = np.argsort(lam)[::-1]
    lam = np.maximum(lam[order], 0)
    vec = vec[:, order]
    s1, s2, s3 = np.sqrt(lam)
    u = sum(lam[i] * np.abs(vec[:, i]) for i in range(3))
    n = vec[:, 2] / np.linalg.norm(vec[:, 2])
    if n[2] < 0 or (n[2] == 0 and (n[1] < 0 or (n[1] == 0 and n[0] < 0))):
        n = -n
    return (s1 - s2) / s1, (s2 - s3) / s1, s3 / s1, abs(u[2]) / np.linalg.norm(u), n, lam


def graph_ref(xyz, sp, node_of_point, node_xyz, edges, attributes=None, labels=None):
    """Dict of node and edge features computed superpoint by superpoint and pair by pair."""
    s = int(sp.max()) + 1
    node_sp = np.full(len(node_xyz), -1)
    node_sp[node_of_point] = sp
    nodes = {}
    for i in range(s):
        p = xyz[sp == i]
        lin, pla, sca, ver, n, lam = eigen_ref(p)
        d = dict(
            centroid=p.mean(0),
            size=len(p),
            extent=p.max(0) - p.min(0),
            lin=lin,
            pla=pla,
            sca=sca,
            ver=ver,
            normal=n,
            lam=lam,
        )
        if attributes is not None:
            d["attr"] = attributes[sp == i].mean(0)
        if labels is not None:
            lab = labels[(sp == i) & (labels >= 0)]
            if len(lab):
                vals, cnt = np.unique(lab, return_counts=True)
                d["maj"] = vals[np.argmax(cnt)]  # argmax: first of the largest = smallest label
                d["share"] = cnt.max() / len(lab)
            else:
                d["maj"], d["share"] = -1, 0.0
        nodes[i] = d
    # boundary node pairs, each unordered pair once
    pairs = {}
    seen = set()
    for u, v in edges:
        u, v = int(u), int(v)
        key = (min(u, v), max(u, v))
        if u == v or key in seen or node_sp[u] == node_sp[v]:
            continue
        seen.add(key)
        a, b = node_sp[u], node_sp[v]
        for src, dst, nu, nv in ((a, b, u, v), (b, a, v, u)):
            pairs.setdefault((src, dst), []).append(node_xyz[nv] - node_xyz[nu])
    edges_out = {}
    for (src, dst), offs in pairs.items():
        offs = np.array(offs)
        cosang = abs(float(nodes[src]["normal"] @ nodes[dst]["normal"]))
        edges_out[(src, dst)] = dict(
            boundary=len(offs),
            coff=nodes[dst]["centroid"] - nodes[src]["centroid"],
            omean=offs.mean(0),
            ostd=offs.std(0),
            ratio=nodes[dst]["size"] / nodes[src]["size"],
            angle=np.arccos(min(cosang, 1.0)),
        )
    return nodes, edges_out


def check_against_ref(g: SuperpointGraph, nodes, edges_ref, attributes=False, labels=False):
    s = len(nodes)
    assert g.n_superpoints == s
    for i in range(s):
        r = nodes[i]
        np.testing.assert_allclose(
            g.centroid[i], r["centroid"], rtol=0, atol=1e-6
        )  # UTM: ulp ~1e-9
        assert g.size[i] == r["size"]
        np.testing.assert_allclose(g.extent[i], r["extent"], atol=1e-9)
        np.testing.assert_allclose(g.eigenvalues[i], r["lam"], atol=1e-9)
        for name, key in (
            ("linearity", "lin"),
            ("planarity", "pla"),
            ("scattering", "sca"),
            ("verticality", "ver"),
        ):
            np.testing.assert_allclose(
                getattr(g, name)[i], r[key], atol=1e-6, err_msg=f"{name} of superpoint {i}"
            )
        # the normal is defined up to the tie-break orientation; near-isotropic ones are not
        # compared
        if r["lam"][1] - r["lam"][2] > 1e-6 * max(r["lam"][0], 1e-12):
            np.testing.assert_allclose(g.normal[i], r["normal"], atol=1e-5)
        if attributes:
            np.testing.assert_allclose(g.attributes[i], r["attr"], atol=1e-9)
        if labels:
            assert g.majority_label[i] == r["maj"]
            np.testing.assert_allclose(g.majority_share[i], r["share"])
    got = {(int(a), int(b)): k for k, (a, b) in enumerate(g.edge_index.T)}
    assert set(got) == set(edges_ref)
    for key, r in edges_ref.items():
        k = got[key]
        assert g.boundary_size[k] == r["boundary"]
        np.testing.assert_allclose(
            g.centroid_offset[k], r["coff"], atol=1e-6
        )  # reference: UTM differences
        np.testing.assert_allclose(g.offset_mean[k], r["omean"], atol=1e-9)
        np.testing.assert_allclose(g.offset_std[k], r["ostd"], atol=1e-6)
        np.testing.assert_allclose(g.size_ratio[k], r["ratio"])
        a, b = key
        well_defined = all(
            nodes[x]["lam"][1] - nodes[x]["lam"][2] > 1e-6 * max(nodes[x]["lam"][0], 1e-12)
            for x in (a, b)
        )
        if well_defined:
            np.testing.assert_allclose(g.normal_angle[k], r["angle"], atol=1e-5)


def _cloud(n=600, seed=0, n_sp=25, voxel=0.08):
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3)) * np.array([4.0, 3.0, 1.0]) + np.array([770000.0, 6277000.0, 50.0])
    grid = ops.voxelize(xyz, voxel)
    local = (grid.means - grid.origin).astype(np.float32)
    edges = ops.knn_edges(local, 6)
    desc = np.concatenate(
        [local, rng.random((grid.n_voxels, 2)).astype(np.float32)], axis=1
    ).astype(np.float64)
    vlab = ops.cluster_superpoints(
        edges, desc, weights=grid.counts.astype(float), n_superpoints=n_sp
    )
    return xyz, grid, edges, desc, vlab


def _hierarchy_graphs(cloud, counts, **kwargs):
    """The parents of a ``_cloud`` nested to ``counts`` and the graphs of every level, the
    voxels as the graph's nodes."""
    xyz, grid, edges, desc, vlab = cloud
    parents = nest(contract(edges, vlab, desc, grid.counts.astype(float)), counts)
    graphs = superpoint_graphs(
        xyz,
        vlab,
        edges,
        node_of_point=grid.inverse,
        node_xyz=grid.means,
        parents=parents,
        **kwargs,
    )
    return parents, graphs


# ---------------------------------------------------------------- tests


def test_single_level_matches_reference():
    xyz, grid, edges, _, vlab = _cloud()
    rng = np.random.default_rng(1)
    attrs = rng.random((len(xyz), 2))
    labels = rng.integers(-1, 4, len(xyz))
    g = superpoint_graphs(
        xyz,
        vlab,
        edges,
        node_of_point=grid.inverse,
        node_xyz=grid.means,
        attributes=attrs,
        attribute_names=["i", "r"],
        labels=labels,
    )[0]
    nodes, er = graph_ref(xyz, vlab[grid.inverse], grid.inverse, grid.means, edges, attrs, labels)
    check_against_ref(g, nodes, er, attributes=True, labels=True)
    assert g.attribute_names == ("i", "r")
    assert g.parent is None


def test_every_level_of_a_hierarchy_matches_reference():
    cloud = _cloud(n=900, n_sp=40)
    xyz, grid, edges, _, vlab = cloud
    labels = np.random.default_rng(2).integers(0, 3, len(xyz))
    parents, graphs = _hierarchy_graphs(cloud, [15, 5], labels=labels, attributes=xyz[:, 2])
    assert [g.n_superpoints for g in graphs] == [40, 15, 5]
    for lvl, (g, vl) in enumerate(zip(graphs, compose(vlab, parents))):
        assert g.level == lvl
        nodes, er = graph_ref(
            xyz, vl[grid.inverse], grid.inverse, grid.means, edges, xyz[:, 2:3], labels
        )
        check_against_ref(g, nodes, er, attributes=True, labels=True)
        if lvl < 2:
            np.testing.assert_array_equal(g.parent, parents[lvl])


def test_graph_is_symmetric_and_only_joins_adjacent_superpoints():
    xyz, grid, edges, _, vlab = _cloud(n=800, n_sp=30, seed=3)
    g = superpoint_graphs(xyz, vlab, edges, node_of_point=grid.inverse, node_xyz=grid.means)[0]
    src, dst = g.edge_index
    assert (src != dst).all()
    fwd = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(src, dst))}
    adjacent = {(int(vlab[u]), int(vlab[v])) for u, v in edges if vlab[u] != vlab[v]}
    adjacent |= {(b, a) for a, b in adjacent}
    assert set(fwd) == adjacent
    for (a, b), k in fwd.items():
        r = fwd[(b, a)]
        assert g.boundary_size[k] == g.boundary_size[r]
        np.testing.assert_allclose(g.centroid_offset[k], -g.centroid_offset[r])
        np.testing.assert_allclose(g.offset_mean[k], -g.offset_mean[r])
        np.testing.assert_allclose(g.offset_std[k], g.offset_std[r])
        np.testing.assert_allclose(g.size_ratio[k] * g.size_ratio[r], 1.0)
        assert g.normal_angle[k] == g.normal_angle[r]
    assert np.all(np.diff(src) >= 0)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 60),
    n_sp=st.integers(1, 12),
    seed=st.integers(0, 10_000),
    degenerate=st.sampled_from(["none", "duplicates", "plane", "line"]),
)
def test_point_graph_property(n, n_sp, seed, degenerate):
    """Random and degenerate clouds (repeated points, planes, lines) on a point k-NN graph."""
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3))
    if degenerate == "duplicates":
        xyz = xyz[rng.integers(0, max(1, n // 3), n)]
    elif degenerate == "plane":
        xyz[:, 2] = 0.5
    elif degenerate == "line":
        xyz[:, 1:] = xyz[:, :1] * 2
    edges = ops.knn_edges(xyz, min(4, n - 1)) if n > 1 else np.zeros((0, 2), dtype=np.int64)
    sp = ops.cluster_superpoints(edges, xyz, n_superpoints=min(n_sp, n))
    g = superpoint_graph(xyz, sp, edges, labels=rng.integers(0, 3, n))
    nodes, er = graph_ref(xyz, sp, np.arange(n), xyz, edges, None, rng.integers(0, 3, n) * 0 - 1)
    check_against_ref(g, nodes, er)
    for arr in (
        g.linearity,
        g.planarity,
        g.scattering,
        g.verticality,
        g.normal,
        g.normal_angle,
        g.offset_std,
    ):
        assert np.isfinite(arr).all()
    np.testing.assert_allclose(g.linearity + g.planarity + g.scattering, 1.0, atol=1e-9)


def test_feature_matrices_and_npz_round_trip(tmp_path):
    cloud = _cloud(n=700, n_sp=30)
    _, graphs = _hierarchy_graphs(cloud, [8], labels=np.zeros(len(cloud[0]), dtype=int))
    x, names = graphs[0].node_features()
    assert x.shape == (30, len(NODE_FEATURES)) and x.dtype == np.float32 and names == NODE_FEATURES
    assert np.isfinite(x).all() and abs(x[:, :3].mean()) < 1  # centred, not UTM
    ea, en = graphs[0].edge_features()
    assert ea.shape == (graphs[0].n_edges, len(EDGE_FEATURES)) and en == EDGE_FEATURES
    path = tmp_path / "g.npz"
    save_graphs(path, graphs)
    back = load_graphs(path)
    assert len(back) == 2
    for a, b in zip(graphs, back):
        for k, v in a.to_dict().items():
            np.testing.assert_array_equal(v, b.to_dict()[k])
    assert back[1].parent is None and back[0].parent is not None
    with pytest.raises(InputError, match="not a superpoint graph"):
        np.savez(tmp_path / "other.npz", a=np.zeros(2))
        load_graphs(tmp_path / "other.npz")


def test_bad_inputs_raise_input_error():
    xyz = np.random.default_rng(0).random((10, 3))
    edges = ops.knn_edges(xyz, 3)
    with pytest.raises(InputError, match="node_labels"):
        superpoint_graph(xyz, np.zeros(9, dtype=int), edges)
    with pytest.raises(InputError, match="edges"):
        superpoint_graph(xyz, np.zeros(10, dtype=int), np.array([[0, 11]]))
    with pytest.raises(InputError, match="attributes"):
        superpoint_graph(xyz, np.zeros(10, dtype=int), edges, attributes=np.zeros((9, 1)))
    with pytest.raises(InputError, match="labels"):
        superpoint_graph(xyz, np.zeros(10, dtype=int), edges, labels=np.zeros(10))
    with pytest.raises(InputError, match="has no point"):
        superpoint_graph(xyz, np.r_[np.zeros(5, dtype=int), np.full(5, 2)], edges)
    with pytest.raises(InputError, match="parents"):
        superpoint_graphs(xyz, np.zeros(10, dtype=int), edges, parents=[np.zeros(2, dtype=int)])


@pytest.mark.skipif(
    not HAS_PYG, reason="torch_geometric not installed (optional extra overseg[pyg])"
)
def test_to_pyg_data():
    import torch

    cloud = _cloud(n=700, n_sp=30)
    labels = np.random.default_rng(0).integers(0, 3, len(cloud[0]))
    parents, graphs = _hierarchy_graphs(cloud, [8], labels=labels)
    data = graphs[0].to_pyg()
    assert data.num_nodes == 30 and data.x.dtype == torch.float32
    assert data.edge_index.shape == (2, graphs[0].n_edges)
    assert torch.equal(data.y, torch.from_numpy(graphs[0].majority_label))
    assert torch.equal(data.parent, torch.from_numpy(parents[0]))
    from torch_geometric.utils import is_undirected

    assert is_undirected(data.edge_index, num_nodes=data.num_nodes)  # edge_attr: offsets flip sign
    data.validate(raise_on_error=True)


def test_to_pyg_without_torch_geometric_names_the_extra(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name.startswith("torch_geometric"):
            raise ImportError("No module named 'torch_geometric'")
        return real_import(name, *args, **kwargs)

    xyz, grid, edges, _, vlab = _cloud()
    g = superpoint_graphs(xyz, vlab, edges, node_of_point=grid.inverse, node_xyz=grid.means)[0]
    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match=r"overseg\[pyg\]"):
        g.to_pyg()


def test_guide_example():
    """The PyTorch example of the levels-and-graph guide runs and its loss goes down."""
    import re

    from conftest import REPO

    pytest.importorskip("torch")
    text = (REPO / "docs" / "guide" / "hierarchy.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- hierarchy-example -->\n```python\n(.*?)```", text, re.S)
    assert m, "docs/guide/hierarchy.md: the hierarchy example block is missing"
    ns: dict = {}
    exec(compile(m.group(1), "docs/guide/hierarchy.md:hierarchy-example", "exec"), ns)
    assert ns["losses"][-1] < 0.7 * ns["losses"][0]


def test_edge_order_direction_and_duplicates_do_not_matter():
    xyz, grid, edges, _, vlab = _cloud(n=500, n_sp=20, seed=5)
    ref = superpoint_graphs(xyz, vlab, edges, node_of_point=grid.inverse, node_xyz=grid.means)[0]
    rng = np.random.default_rng(0)
    messy = np.concatenate([edges, edges[:, ::-1], edges[rng.integers(0, len(edges), 50)]])[
        rng.permutation(2 * len(edges) + 50)
    ]
    got = superpoint_graphs(xyz, vlab, messy, node_of_point=grid.inverse, node_xyz=grid.means)[0]
    for k, v in ref.to_dict().items():
        if v.dtype.kind == "f":
            np.testing.assert_allclose(got.to_dict()[k], v, rtol=1e-12, atol=1e-12)
        else:
            np.testing.assert_array_equal(got.to_dict()[k], v)


def test_save_graphs_is_atomic_and_keeps_the_npz_suffix_rule(tmp_path):
    import overseg
    from overseg.graph import graphs_from_details, load_graphs, save_graphs

    xyz = np.random.default_rng(0).random((400, 3)) * 5
    (g,) = graphs_from_details(overseg.segment(xyz, 8, return_details=True, threads=1), xyz)
    save_graphs(tmp_path / "plain", [g])  # np.savez_compressed's rule: ".npz" is added
    save_graphs(tmp_path / "named.npz", [g, g])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["named.npz", "plain.npz"]
    assert len(load_graphs(tmp_path / "plain.npz")) == 1
    assert len(load_graphs(tmp_path / "named.npz")) == 2
    with open(tmp_path / "file.npz", "wb") as fh:  # an open file is written as given
        save_graphs(fh, [g])
    assert len(load_graphs(tmp_path / "file.npz")) == 1
