"""Lifting masks to points (Eq. 2) and 3D refinement of the regions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from dataset.test_scenes import toy_scene
from overseg.dataset import block_graph, lift, propagate_labels, refine_regions, render_block
from scipy.sparse.csgraph import connected_components


def lift_ref(label_image, pixel_index):
    """Plain loop: S_j = {p_i | pi(x_i) in M_j}."""
    flat = np.asarray(label_image).reshape(-1)
    out = np.empty(len(pixel_index), np.int64)
    for i, p in enumerate(pixel_index):
        out[i] = -1 if p < 0 else flat[p]
    return out


def assert_pure_and_connected(region, labels, edges, strict=False):
    """strict: unlabeled (-1) counts as a label of its own; else purity over labelled points."""
    n = len(region)
    assert region.dtype == np.int64 and region.min() == 0  # no -1: every point in one region
    k = region.max() + 1
    assert np.array_equal(np.unique(region), np.arange(k))
    # one GT label per region
    sel = np.ones(n, bool) if strict else labels >= 0
    pairs = np.unique(np.stack([region[sel], labels[sel]], 1), axis=0)
    assert len(np.unique(pairs[:, 0])) == len(pairs), "a region mixes ground-truth labels"
    # connected in the 3D graph: restricted to intra-region edges, one component per region
    e = edges[region[edges[:, 0]] == region[edges[:, 1]]]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, comp = connected_components(g, directed=False)
    assert ncomp == k, f"{ncomp} connected pieces for {k} regions"
    assert len(np.unique(np.stack([comp, region], 1), axis=0)) == k


def test_lift_matches_numpy_reference(rng):
    h, w = 37, 23
    img = rng.integers(-1, 9, (h, w)).astype(np.int32)
    pix = rng.integers(-1, h * w, 5000)
    assert np.array_equal(lift(img, pix), lift_ref(img, pix))
    assert lift(img, pix).dtype == np.int64
    assert len(lift(img, np.zeros(0, np.int64))) == 0


def _block(cloud, x1=40.0, y1=40.0):
    sel = (cloud.xyz[:, 0] < x1) & (cloud.xyz[:, 1] < y1)
    local = (cloud.xyz[sel] - [0.0, 0.0, cloud.xyz[sel, 2].min()]).astype(np.float32)
    return local, cloud.labels[sel]


def test_refined_regions_pure_connected_and_complete():
    cloud = toy_scene(0)
    local, labels = _block(cloud)
    img = render_block(local, bounds=(0.0, 0.0, 40.0, 40.0), pixel_size=0.25)
    # a deliberately bad teacher: a few huge square masks that cut across objects, with a hole
    h, w = img.shape
    masks = (np.arange(h)[:, None] // 53) * 4 + (np.arange(w)[None, :] // 53)
    masks = masks.astype(np.int32)
    masks[60:80, 60:80] = -1
    lifted = lift(masks, img.pixel_index)
    assert (lifted == -1).any()
    res = refine_regions(local, lifted, labels, k=10, max_radius=1.0, min_region=20)
    assert_pure_and_connected(res.region, labels, res.edges)
    strict = refine_regions(
        local, lifted, labels, k=10, max_radius=1.0, min_region=20, unlabeled="class"
    )
    assert_pure_and_connected(strict.region, labels, strict.edges, strict=True)
    assert res.n_split >= res.n_regions
    assert np.array_equal(res.lifted, lifted)
    # regions below min_region only survive when no same-label neighbour exists
    sizes = np.bincount(res.region)
    small = np.flatnonzero(sizes < 20)
    e = res.edges
    for r in small:
        touching = np.concatenate(
            [res.region[e[res.region[e[:, 0]] == r, 1]], res.region[e[res.region[e[:, 1]] == r, 0]]]
        )
        lab_r = labels[res.region == r][0]
        others = [t for t in np.unique(touching) if t != r and labels[res.region == t][0] == lab_r]
        assert not others


def test_overhang_roof_and_ground_are_split():
    cloud = toy_scene(0)
    local, labels = _block(cloud)
    # one mask over the whole overhang strip x in [18, 20): roof above, ground below
    lifted = np.where(
        (local[:, 0] >= 18.0) & (local[:, 0] < 20.0) & (local[:, 1] >= 18.0) & (local[:, 1] < 34.0),
        0,
        1,
    )
    res = refine_regions(local, lifted, labels, min_region=1)
    strip = lifted == 0
    roof = strip & (labels == 1) & (local[:, 2] > 5.0)
    ground = strip & (labels == 0)
    assert roof.any() and ground.any()
    assert not set(res.region[roof]) & set(res.region[ground])
    # two trees under one mask, same label but apart in space: split by connectivity
    trees = (labels == 2) & (local[:, 0] < 20)
    one = np.where(trees, 0, -1)
    res2 = refine_regions(local, one, labels, min_region=1)
    left = trees & (local[:, 0] < 10.0)
    right = trees & (local[:, 0] > 10.0)
    assert not set(res2.region[left]) & set(res2.region[right])
    assert_pure_and_connected(res2.region, labels, res2.edges)


def test_min_region_merges_same_label_only():
    cloud = toy_scene(0)
    local, labels = _block(cloud)
    rng = np.random.default_rng(5)
    lifted = rng.integers(0, 3000, len(local))  # salt-and-pepper masks: tiny fragments everywhere
    few = refine_regions(local, lifted, labels, min_region=50)
    many = refine_regions(local, lifted, labels, min_region=1)
    assert few.n_regions < many.n_regions / 5
    assert_pure_and_connected(few.region, labels, few.edges)


def test_unlabeled_points_follow_their_neighbours():
    # a chain 0-1-2-3-4 in one region: labelled ends, unlabeled middle; node 5 unlabeled, alone
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    region = np.array([0, 0, 0, 0, 0, 1])
    labels = np.array([3, -1, -1, -1, 7, -1])
    got = propagate_labels(edges, region, labels)
    # node 2: tie between 3 and 7 -> smaller; node 5 unreached
    assert got.tolist() == [3, 3, 3, 7, 7, -1]
    # not across regions
    assert (
        propagate_labels(
            edges, np.array([0, 1, 1, 1, 1, 1]), np.array([3, -1, -1, -1, -1, -1])
        ).tolist()
        == [3] + [-1] * 5
    )
    pts = np.column_stack([np.arange(6) * 0.5, np.zeros(6), np.zeros(6)]).astype(np.float32)
    res = refine_regions(pts, region, labels, edges=edges, min_region=1)
    assert res.region.tolist() == [0, 0, 0, 1, 1, 2]
    cls = refine_regions(pts, region, labels, edges=edges, min_region=1, unlabeled="class")
    assert cls.region.tolist() == [0, 1, 1, 1, 2, 3]
    with pytest.raises(ValueError, match="unlabeled"):
        refine_regions(pts, region, labels, edges=edges, unlabeled="drop")


def test_small_fragments_join_the_nearest_same_label_region():
    rng = np.random.default_rng(2)
    big = rng.uniform([0, 0, 0], [5, 5, 0.2], (400, 3))
    frag = rng.uniform([6.5, 0, 0], [6.7, 0.2, 0.1], (5, 3))  # 1.5 m away, same label
    other = rng.uniform([0, 0, 3.5], [0.2, 0.2, 3.6], (5, 3))  # 3.4 m above, same label
    pts = np.concatenate([big, frag, other]).astype(np.float32)
    labels = np.zeros(len(pts), np.int64)
    lifted = np.zeros(len(pts), np.int64)
    near = refine_regions(pts, lifted, labels, min_region=20, merge_radius=2.0)
    assert near.n_regions == 2 and len(set(near.region[:405])) == 1
    assert_pure_and_connected(near.region, labels, near.edges)
    assert len(near.edges) > len(block_graph(pts))  # the joining link is part of the graph
    off = refine_regions(pts, lifted, labels, min_region=20, merge_radius=0.0)
    assert off.n_regions == 3
    # never across labels
    lab2 = labels.copy()
    lab2[400:405] = 1
    assert refine_regions(pts, lifted, lab2, min_region=20, merge_radius=2.0).n_regions == 3


def test_graph_and_empty():
    pts = np.array([[0, 0, 0], [0.5, 0, 0], [5, 0, 0]], np.float32)
    e = block_graph(pts, k=2, max_radius=1.0)
    assert e.tolist() == [[0, 1]]
    res = refine_regions(pts, np.array([0, 0, 0]), np.array([1, 1, 1]), edges=e, min_region=1)
    assert res.region.tolist() == [0, 0, 1]
    empty = refine_regions(
        np.zeros((0, 3), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64)
    )
    assert empty.n_regions == 0 and len(empty.region) == 0
    with pytest.raises(ValueError, match="labels"):
        refine_regions(pts, np.array([0, 0, 0]), np.array([1, 1]))


def _sparse_scene(rng, spacing=1.8):
    """A 0.3 pts/m2-like scan: ground plus a roof 6 m up, points ~1.8 m apart."""
    g = np.arange(0.0, 60.0, spacing)
    gx, gy = np.meshgrid(g, g)
    pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
    pts[:, :2] += rng.uniform(-0.2, 0.2, (len(pts), 2))
    roof = (pts[:, 0] > 20) & (pts[:, 0] < 40) & (pts[:, 1] > 20) & (pts[:, 1] < 40)
    pts[roof, 2] = 6.0
    return pts.astype(np.float32), roof.astype(np.int64)


def test_sparse_scan_graph_follows_spacing_and_leaves_no_singletons():
    rng = np.random.default_rng(3)
    pts, labels = _sparse_scene(rng)
    lifted = np.zeros(len(pts), np.int64)
    fixed = refine_regions(pts, lifted, labels, min_region=20, merge_radius=0.0)
    assert fixed.small_share > 0.9  # a 1 m graph over 1.8 m spacing: (almost) all singletons
    res = refine_regions(pts, lifted, labels, min_region=20, spacing_factor=3.0, drop_small=True)
    assert res.radius > 1.0 and res.small_share == 0.0
    assert res.n_regions == 2 and (res.region >= 0).all()
    for value in (0, 1):
        assert len(np.unique(res.region[labels == value])) == 1


def test_unlabeled_points_join_a_neighbouring_region():
    rng = np.random.default_rng(4)
    pts = rng.uniform([0, 0, 0], [10, 10, 0.1], (2000, 3)).astype(np.float32)
    labels = np.zeros(len(pts), np.int64)
    lifted = np.where(pts[:, 0] < 5, 0, 1)
    # the whole of mask 1 is unlabeled (e.g. class 1 "unclassified"): it must not end as
    # singletons or a class of its own, but take the label of the neighbouring region
    labels[lifted == 1] = -1
    res = refine_regions(pts, lifted, labels, min_region=20, spacing_factor=3.0, drop_small=True)
    assert (res.region >= 0).all()
    assert res.small_share == 0.0
    sizes = np.bincount(res.region)
    assert sizes.min() >= 20
    # unlabeled points reached only through another region take its label: one region or
    # two (split by the mask), never a fragment
    assert res.n_regions <= 2
    # with the old behaviour (propagate within the region only) mask 1 is a class of its own
    old = refine_regions(pts, lifted, labels, min_region=20, unlabeled="class")
    assert old.n_regions == 2


def test_fragments_without_a_same_label_neighbour_are_dropped_from_the_loss():
    rng = np.random.default_rng(2)
    big = rng.uniform([0, 0, 0], [5, 5, 0.2], (400, 3))
    lone = rng.uniform([0, 0, 30.0], [0.2, 0.2, 30.1], (5, 3))  # far above: no region to join
    other = rng.uniform([0, 0, 0.5], [0.2, 0.2, 0.6], (5, 3))  # other label, touching the big one
    pts = np.concatenate([big, lone, other]).astype(np.float32)
    labels = np.r_[np.zeros(405, np.int64), np.ones(5, np.int64)]
    lifted = np.zeros(len(pts), np.int64)
    res = refine_regions(pts, lifted, labels, min_region=20, drop_small=True)
    assert (res.region[400:] == -1).all() and (res.region[:400] >= 0).all()
    assert res.n_small_points == 10 and abs(res.small_share - 10 / 410) < 1e-12
    keep = refine_regions(pts, lifted, labels, min_region=20)
    assert (keep.region >= 0).all() and keep.n_small_points == 10
    # no singleton survives where a same-label neighbour exists
    sizes = np.bincount(keep.region)
    e = keep.edges
    for r in np.flatnonzero(sizes < 20):
        nbr = np.r_[
            keep.region[e[keep.region[e[:, 0]] == r, 1]],
            keep.region[e[keep.region[e[:, 1]] == r, 0]],
        ]
        lab_r = labels[keep.region == r][0]
        assert not [t for t in np.unique(nbr) if t != r and labels[keep.region == t][0] == lab_r]


def test_nearby_small_fragments_of_one_label_are_grouped_not_dropped():
    """A sparse stand of small crowns: fragments of 6 points, 1.5 m apart in a chain, no large
    region of their label anywhere; grouped they reach min_region, a far-away one stays out."""
    rng = np.random.default_rng(5)
    ground = rng.uniform([0, 0, 0], [20, 20, 0.1], (800, 3))
    crowns = [rng.uniform([x, 10, 8], [x + 0.1, 10.1, 8.1], (6, 3)) for x in (2.0, 3.5, 5.0, 6.5)]
    lone = rng.uniform([18, 18, 8], [18.1, 18.1, 8.1], (6, 3))
    pts = np.concatenate([ground, *crowns, lone]).astype(np.float32)
    labels = np.r_[np.zeros(800, np.int64), np.ones(30, np.int64)]
    lifted = np.r_[np.zeros(800, np.int64), np.repeat(np.arange(1, 6), 6)]
    res = refine_regions(
        pts, lifted, labels, min_region=20, merge_radius=2.0, max_radius=0.5, drop_small=True
    )
    grouped = res.region[800:824]
    assert (grouped >= 0).all() and len(np.unique(grouped)) == 1
    assert (res.region[824:] == -1).all() and res.n_small_points == 6
    # the grouped region is connected in the returned graph (its joining pairs were added)
    e = res.edges
    inside = (res.region[e[:, 0]] == grouped[0]) & (res.region[e[:, 1]] == grouped[0])
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    ids = np.flatnonzero(res.region == grouped[0])
    remap = {int(v): i for i, v in enumerate(ids)}
    ee = np.array([[remap[int(a)], remap[int(b)]] for a, b in e[inside]])
    ncomp, _ = connected_components(
        coo_matrix((np.ones(len(ee)), (ee[:, 0], ee[:, 1])), shape=(24, 24)), directed=False
    )
    assert ncomp == 1
    # gaps wider than group_radius are not bridged; 0 turns the grouping off
    for g in (1.0, 0.0):
        wide = refine_regions(
            pts,
            lifted,
            labels,
            min_region=20,
            merge_radius=2.0,
            group_radius=g,
            max_radius=0.5,
            drop_small=True,
        )
        assert (wide.region[800:] == -1).all()
    # the default group radius is 1.5 x merge_radius: 0.9 m does not bridge 1.4 m gaps, 1.0 m does
    # (max_radius 0.3: merge_radius is raised to at least 2 x the graph radius)
    assert (refine_regions(pts, lifted, labels, min_region=20, merge_radius=0.9, max_radius=0.3,
                           drop_small=True).region[800:824] == -1).all()
    assert (refine_regions(pts, lifted, labels, min_region=20, merge_radius=1.0, max_radius=0.3,
                           drop_small=True).region[800:824] >= 0).all()
