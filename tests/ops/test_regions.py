from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from reference import merge_small_ref, split_components_ref


def random_graph(rng, n, e, n_regions=4, n_labels=3, p_none=0.1):
    edges = rng.integers(0, n, (e, 2)) if n else np.zeros((0, 2), np.int64)
    region = rng.integers(0, n_regions, n)
    region[rng.random(n) < p_none] = -1
    label = rng.integers(-1, n_labels - 1, n)
    return edges, region, label


def region_graphs(min_n, max_n, max_e, max_regions, n_labels):
    """Strategy: the ``random_graph`` of a random seed with ``min_n..max_n`` nodes, up to
    ``max_e`` edges (none without nodes), ``1..max_regions`` regions and a number of labels
    drawn from the strategy ``n_labels``."""

    def build(n, e, n_regions, labels, seed):
        return random_graph(np.random.default_rng(seed), n, e if n else 0, n_regions, labels)

    return st.builds(
        build,
        st.integers(min_n, max_n),
        st.integers(0, max_e),
        st.integers(1, max_regions),
        n_labels,
        st.integers(0, 2**31),
    )


def grid_edges(h, w):
    idx = np.arange(h * w).reshape(h, w)
    return np.concatenate(
        [
            np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
        ]
    )


# ---------------------------------------------------------------- split_components


def test_split_simple_chain():
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    region = np.array([7, 7, 7, 7, -1, 7])
    label = np.array([0, 0, 1, 1, 1, 1])
    out = ops.split_components(edges, region, label)
    # {0,1} label 0; {2,3} label 1; node 4 has no region; 5 cut off by node 4
    assert out.tolist() == [0, 0, 1, 1, -1, 2]
    assert out.dtype == np.int64


@pytest.mark.parametrize("seed", range(5))
def test_split_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    edges, region, label = random_graph(rng, 3000, 4000)
    out = ops.split_components(edges, region, label, threads=1)
    np.testing.assert_array_equal(out, split_components_ref(edges, region, label))
    np.testing.assert_array_equal(out, ops.split_components(edges, region, label, threads=2))
    np.testing.assert_array_equal(out, ops.split_components(edges, region, label, threads=4))


def test_split_sparse_region_values_and_int32(rng):
    edges, region, label = random_graph(rng, 500, 800)
    big = np.where(region >= 0, region * 10**12 + 5, -1)
    np.testing.assert_array_equal(
        ops.split_components(edges, big, label), split_components_ref(edges, region, label)
    )
    np.testing.assert_array_equal(
        ops.split_components(
            edges.astype(np.int32), region.astype(np.int32), label.astype(np.int16)
        ),
        split_components_ref(edges, region, label),
    )


def test_split_degenerate():
    assert ops.split_components(
        np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0)
    ).shape == (0,)
    assert ops.split_components(np.zeros((0, 2)), [3], [1]).tolist() == [0]
    # no edges: every node its own component; self-loops and duplicates change nothing
    assert ops.split_components([], [5, 5, 5], [0, 0, 0]).tolist() == [0, 1, 2]
    e = np.array([[0, 0], [0, 1], [1, 0], [0, 1]])
    assert ops.split_components(e, [5, 5, 5], [0, 0, 0]).tolist() == [0, 0, 1]
    assert ops.split_components(e, [-1, -1, -1], [0, 0, 0]).tolist() == [-1, -1, -1]


@given(region_graphs(0, 40, 80, 4, st.integers(1, 3)))
def test_split_property(graph):
    edges, region, label = graph
    out = ops.split_components(edges, region, label)
    np.testing.assert_array_equal(out, split_components_ref(edges, region, label))


# ---------------------------------------------------------------- merge_small


def test_merge_small_simple():
    # chain 0-1-2-3-4-5; regions [0,0,0,1,2,2], labels all equal
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    region = np.array([0, 0, 0, 1, 2, 2])
    label = np.zeros(6, np.int64)
    # region 1 (size 1) touches region 0 (size 3) and 2 (size 2) with one edge each -> larger wins
    assert ops.merge_small(edges, region, label, 2).tolist() == [0, 0, 0, 0, 1, 1]
    # min_size 3: region 1 -> 0 (size 4); then region 2 (size 2) -> 0
    assert ops.merge_small(edges, region, label, 3).tolist() == [0] * 6
    # a different label blocks the merge: region 1 has no same-label neighbour, and region 2
    # touches only region 1
    label2 = np.array([0, 0, 0, 1, 0, 0])
    assert ops.merge_small(edges, region, label2, 3).tolist() == [0, 0, 0, 1, 2, 2]


def test_merge_small_most_edges_wins():
    # node 4 (region 2) has two edges to region 1 and one to region 0 (which is larger)
    edges = np.array([[0, 1], [1, 2], [2, 3], [4, 1], [4, 3], [4, 5], [3, 5]])
    region = np.array([0, 0, 0, 1, 2, 1])
    label = np.zeros(6, np.int64)
    assert ops.merge_small(edges, region, label, 2).tolist() == [0, 0, 0, 1, 1, 1]


@pytest.mark.parametrize("seed", range(3))
def test_merge_small_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = 150
    edges = grid_edges(10, 15)
    edges = np.concatenate([edges, rng.integers(0, n, (20, 2))])
    region = ops.split_components(edges, rng.integers(0, 25, n), rng.integers(0, 2, n))
    region[rng.random(n) < 0.05] = -1
    label = rng.integers(0, 3, n)  # mixed regions: majority label decides
    for min_size in (1, 3, 8):
        out = ops.merge_small(edges, region, label, min_size, threads=1)
        np.testing.assert_array_equal(
            out, merge_small_ref(edges, region, label, min_size), err_msg=f"{min_size}"
        )
        np.testing.assert_array_equal(
            out, ops.merge_small(edges, region, label, min_size, threads=2)
        )
        assert (out[region < 0] == -1).all() and (out[region >= 0] >= 0).all()


@given(region_graphs(1, 30, 60, 8, st.just(2)), st.integers(1, 6))
def test_merge_small_property(graph, min_size):
    edges, region, label = graph
    out = ops.merge_small(edges, region, label, min_size)
    np.testing.assert_array_equal(out, merge_small_ref(edges, region, label, min_size))
    # merging only ever unions input regions
    for r in np.unique(region[region >= 0]):
        assert len(np.unique(out[region == r])) == 1


def test_merge_small_large_graph_threads(rng):
    h, w = 200, 250
    edges = grid_edges(h, w)
    n = h * w
    region = ops.split_components(edges, rng.integers(0, 3, n), rng.integers(0, 2, n))
    label = rng.integers(0, 2, n)
    a = ops.merge_small(edges, region, label, 10, threads=1)
    b = ops.merge_small(edges, region, label, 10, threads=3)
    np.testing.assert_array_equal(a, b)
    assert a.max() + 1 < region.max() + 1
    # the result is renumbered by first appearance
    first = np.unique(a, return_index=True)[1]
    assert (np.diff(first) > 0).all()


def test_merge_small_degenerate():
    assert ops.merge_small(np.zeros((0, 2)), np.zeros(0), np.zeros(0), 3).shape == (0,)
    assert ops.merge_small(np.zeros((0, 2)), [4, 4, 9], [0, 0, 0], 5).tolist() == [0, 0, 1]
    e = np.array([[0, 0], [1, 1], [0, 1], [0, 1]])
    assert ops.merge_small(e, [2, 1], [0, 0], 2).tolist() == [0, 0]
    assert ops.merge_small(e, [-1, -1], [0, 0], 2).tolist() == [-1, -1]


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("fn", ["split", "merge"])
def test_bad_input(fn):
    def call(edges, region, label, **kw):
        if fn == "split":
            return ops.split_components(edges, region, label, **kw)
        return ops.merge_small(edges, region, label, 2, **kw)

    ok_e, ok_r, ok_l = np.array([[0, 1]]), np.array([0, 0]), np.array([0, 0])
    with pytest.raises(InputError, match="edges"):
        call(np.array([[0, 2]]), ok_r, ok_l)
    with pytest.raises(InputError, match="edges"):
        call(np.array([[-1, 0]]), ok_r, ok_l)
    with pytest.raises(InputError, match="edges"):
        call(np.array([0, 1, 1]), ok_r, ok_l)
    with pytest.raises(InputError, match="label"):
        call(ok_e, ok_r, np.array([0]))
    with pytest.raises(InputError, match="region"):
        call(ok_e, np.array([0, -2]), ok_l)
    with pytest.raises(InputError, match="region"):
        call(ok_e, np.array([0.5, 1.0]), ok_l)
    with pytest.raises(InputError, match="label"):
        call(ok_e, ok_r, np.array([np.nan, 0]))
    with pytest.raises(InputError, match="threads"):
        call(ok_e, ok_r, ok_l, threads=-2)


@pytest.mark.parametrize("min_size", [0, -1, 2.5, "3", None])
def test_bad_min_size(min_size):
    with pytest.raises(InputError, match="min_size"):
        ops.merge_small(np.array([[0, 1]]), [0, 1], [0, 0], min_size)
