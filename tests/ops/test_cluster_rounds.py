"""The coarsening rounds' fast paths of ``ops.cluster_superpoints`` against the general ones.

Edges in the form of ``symmetric_edges`` (u < v, strictly increasing, no edge weights) take
the unit path: the first round's best partners come from the edge list (one key per edge,
``cluster_edge_best.cpp``) and its contraction counts the boundaries in float. The same graph
given in any other order takes the general path (radix-sorted weighted rows, one key per
row entry, double sums). Both must give the same labels for every thread count.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from reference import is_connected_partition


def shuffled_same_graph(edges, rng):
    """The same undirected edges, shuffled and with random directions (the general path)."""
    e = edges[rng.permutation(len(edges))].copy()
    flip = rng.random(len(e)) < 0.5
    e[flip] = e[flip][:, ::-1]
    return e


def unique_pairs(raw, n):
    """Sorted unique u < v pairs of a raw edge list (self-loops dropped)."""
    raw = np.asarray(raw, dtype=np.int64).reshape(-1, 2)
    raw = raw[raw[:, 0] != raw[:, 1]]
    if not len(raw):
        return np.zeros((0, 2), np.int64)
    lo, hi = raw.min(1), raw.max(1)
    key = np.unique(lo * n + hi)
    return np.stack([key // n, key % n], 1)


def knn_edges(xyz, k):
    from scipy.spatial import cKDTree

    _, nn = cKDTree(xyz).query(xyz, k + 1)
    return ops.symmetric_edges(nn[:, 1:])


KNOBS = [
    dict(),
    dict(size_exponent=0.5),
    dict(boundary_weight=0.2),
    dict(boundary_exponent=1.0, size_exponent=-0.3),
]


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    e=st.integers(0, 120),
    seed=st.integers(0, 2**31 - 1),
    target=st.integers(1, 12),
    levels=st.integers(1, 3),
    coarsen=st.sampled_from([1.0, 1.5, 4.0]),
    knob=st.integers(0, len(KNOBS) - 1),
    weighted=st.booleans(),
)
def test_property_unit_path_matches_general_path(
    n, e, seed, target, levels, coarsen, knob, weighted
):
    """Tiny random graphs (duplicate pairs and self-loops in the raw list, isolated nodes,
    one node), features with many exact ties (a few integer levels): identical labels."""
    rng = np.random.default_rng(seed)
    edges = unique_pairs(rng.integers(0, n, (e, 2)), n)
    feats = rng.integers(0, levels + 1, (n, 3)).astype(np.float64)
    w = rng.integers(1, 4, n).astype(np.float64) if weighted else None
    kw = dict(weights=w, n_superpoints=target, coarsen=coarsen, **KNOBS[knob])
    a = ops.cluster_superpoints(edges, feats, threads=1, **kw)
    b = ops.cluster_superpoints(shuffled_same_graph(edges, rng), feats, threads=1, **kw)
    np.testing.assert_array_equal(a, b)
    for t in (2, 3):
        np.testing.assert_array_equal(ops.cluster_superpoints(edges, feats, threads=t, **kw), a)
    assert is_connected_partition(edges, a)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("knob", range(len(KNOBS)))
def test_large_graph_thread_ranges(rng, dtype, knob):
    """More than 2^16 edges: the first round splits the edge list into one range per thread
    and passes the endpoints owned by a later range on (spills); quantized features make
    equal keys common, so the tie-break by partner id is exercised across the ranges."""
    n = 14000
    xyz = rng.random((n, 3)) * [40, 40, 4]
    edges = knn_edges(xyz, 8)
    assert len(edges) > 2**16
    feats = np.column_stack([np.round(xyz / 4), (xyz[:, 0] > 20)]).astype(dtype)
    feats = np.column_stack([feats, np.zeros((n, 4), dtype)])  # width 8: the SSE2 key path
    w = rng.integers(1, 6, n).astype(np.float64)
    kw = dict(weights=w, n_superpoints=300, coarsen=1.5, **KNOBS[knob])
    a = ops.cluster_superpoints(edges, feats, threads=1, **kw)
    general = shuffled_same_graph(edges, rng)
    np.testing.assert_array_equal(ops.cluster_superpoints(general, feats, threads=2, **kw), a)
    for t in (2, 3, 4):
        np.testing.assert_array_equal(ops.cluster_superpoints(edges, feats, threads=t, **kw), a)
        np.testing.assert_array_equal(
            ops.cluster_superpoints(edges.astype(np.int32), feats, threads=t, **kw), a
        )
    assert a.max() + 1 == 300


def test_utm_scale_features_and_one_node():
    """Features at UTM magnitudes (large, nearly equal means) and the one-node graph."""
    rng = np.random.default_rng(5)
    n = 3000
    xyz = rng.random((n, 3)) * [20, 20, 2] + [512000.0, 5400000.0, 300.0]
    edges = knn_edges(xyz - xyz.min(0), 6)
    feats = xyz / 0.5
    kw = dict(n_superpoints=40, coarsen=2.0)
    a = ops.cluster_superpoints(edges, feats, threads=1, **kw)
    b = ops.cluster_superpoints(shuffled_same_graph(edges, rng), feats, threads=2, **kw)
    np.testing.assert_array_equal(a, b)
    one = ops.cluster_superpoints(np.zeros((0, 2), np.int64), np.ones((1, 3)), n_superpoints=1,
                                  coarsen=1.5)
    np.testing.assert_array_equal(one, [0])


@pytest.mark.parametrize("width", [8, 16])
@pytest.mark.parametrize("knob", [0, 3])
def test_fixed_width_paths_match_the_generic_width(rng, width, knob):
    """Widths 8 (geometric mode) and 16 (geometric + the hybrid's embedding) have their own
    compiled key loops; one zero column more takes the generic loop with the same squared
    distances (d2 + 0.0 is d2), so the labels must not change, on both first-round paths."""
    n = 12000
    xyz = rng.random((n, 3)) * [40, 40, 4]
    edges = knn_edges(xyz, 8)
    feats = np.column_stack([np.round(xyz / 4), rng.random((n, width - 3))]).astype(np.float32)
    padded = np.column_stack([feats, np.zeros((n, 1), np.float32)])
    kw = dict(weights=rng.integers(1, 6, n).astype(np.float64), n_superpoints=250, coarsen=1.5,
              **KNOBS[knob])  # fmt: skip
    general = shuffled_same_graph(edges, rng)
    for e in (edges, general):
        for t in (1, 2):
            np.testing.assert_array_equal(
                ops.cluster_superpoints(e, feats, threads=t, **kw),
                ops.cluster_superpoints(e, padded, threads=t, **kw),
            )


@pytest.mark.parametrize("width", [8, 16])
def test_batched_keys_with_many_ties_match_the_generic_width(rng, width):
    """The plain float32 keys of widths 8 and 16 are computed two at a time (sqdist_pair) in
    the first round and the rows' best partners: with a few integer levels per column most
    keys tie, so the partners come from the (key, id) tie-break; rows of odd length take the
    scalar key for their last entry. The generic width (one zero column more) is the
    reference, for both first-round paths and any thread count."""
    n = 9000
    xyz = rng.random((n, 3)) * [30, 30, 3]
    edges = knn_edges(xyz, 7)
    feats = rng.integers(0, 3, (n, width)).astype(np.float32)
    padded = np.column_stack([feats, np.zeros((n, 1), np.float32)])
    general = shuffled_same_graph(edges, rng)
    for w in (None, rng.integers(1, 4, n).astype(np.float64)):
        kw = dict(weights=w, n_superpoints=120, coarsen=1.5)
        want = ops.cluster_superpoints(edges, padded, threads=1, **kw)
        for e in (edges, general):
            for t in (1, 2, 3):
                got = ops.cluster_superpoints(e, feats, threads=t, **kw)
                np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("target", [40, 60_000])
def test_contraction_moves_and_first_node_numbering_for_any_thread_count(rng, target):
    """A graph whose first contraction leaves more than 2^16 row entries to each thread
    (their blocks are moved into place in parallel pieces, threads > 1, or by one memmove),
    and targets that number the labels by per-chunk first nodes (few regions) or through the
    whole-array renumbering (many regions per chunk): the same labels for every thread count,
    connected, numbered by smallest member node, the count met."""
    n = 150_000
    xyz = rng.random((n, 3)) * [120, 120, 6]
    edges = knn_edges(xyz, 6)
    feats = np.column_stack([np.round(xyz / 3), np.zeros((n, 5))]).astype(np.float32)
    kw = dict(n_superpoints=target, coarsen=1.5)
    a = ops.cluster_superpoints(edges, feats, threads=1, **kw)
    for t in (2, 3, 4):
        np.testing.assert_array_equal(ops.cluster_superpoints(edges, feats, threads=t, **kw), a)
    assert a.max() + 1 == target
    _, first = np.unique(a, return_index=True)
    assert np.all(np.diff(first) > 0) and first[0] == 0  # ids in order of their first node
    assert is_connected_partition(edges, a)
