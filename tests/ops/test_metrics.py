from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from overseg import ops
from overseg.errors import InputError
from reference import boundary_metrics_ref, oracle_accuracy_ref


def knn_directed_edges(xyz, k):
    d = ((xyz[:, None, :] - xyz[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d, np.inf)
    nb = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.stack([np.repeat(np.arange(len(xyz)), k), nb.reshape(-1)], 1)


def random_case(rng, n=300, k=8, n_labels=4, n_sp=25, unlabeled=0.1):
    xyz = rng.random((n, 3))
    labels = (xyz[:, 0] * n_labels).astype(np.int64)
    labels[rng.random(n) < unlabeled] = -1
    centres = rng.random((n_sp, 3))
    sp = np.argmin(((xyz[:, None] - centres[None]) ** 2).sum(-1), axis=1)
    return labels, sp, knn_directed_edges(xyz, k)


def check(labels, sp, edges, tolerance=1, threads=1):
    bm = ops.boundary_metrics(labels, sp, edges, tolerance=tolerance, threads=threads)
    ref = boundary_metrics_ref(labels, sp, edges, tolerance)
    assert (bm.gt_transitions, bm.gt_recalled, bm.pred_transitions, bm.pred_correct) == ref
    assert bm.recall == pytest.approx(100.0 * ref[1] / ref[0] if ref[0] else 100.0, abs=1e-9)
    assert bm.precision == pytest.approx(100.0 * ref[3] / ref[2] if ref[2] else 100.0, abs=1e-9)
    assert 0 <= bm.recall <= 100 and 0 <= bm.precision <= 100
    oa = ops.oracle_accuracy(labels, sp, threads=threads)
    c, t, s = oracle_accuracy_ref(labels, sp)
    assert (oa.correct, oa.total, oa.n_superpoints) == (c, t, s)
    assert oa.ooa == pytest.approx(100.0 * c / t if t else 100.0, abs=1e-9)
    return bm, oa


@pytest.mark.parametrize("tolerance", [0, 1, 2, 3])
def test_matches_set_reference(rng, tolerance):
    labels, sp, edges = random_case(rng)
    bm, oa = check(labels, sp, edges, tolerance)
    assert bm.tolerance == tolerance
    assert 0 < bm.gt_transitions and 0 < bm.pred_transitions


def test_tolerance_is_monotone(rng):
    labels, sp, edges = random_case(rng)
    r = [ops.boundary_metrics(labels, sp, edges, tolerance=t) for t in range(4)]
    assert all(a.recall <= b.recall and a.precision <= b.precision for a, b in zip(r, r[1:]))


def test_hand_computed_chain():
    # path 0-1-2-3-4-5 (both directions), labels change between 2 and 3,
    # superpoints change between 0 and 1 and between 4 and 5
    e = np.array([[i, i + 1] for i in range(5)] + [[i + 1, i] for i in range(5)])
    labels = np.array([0, 0, 0, 1, 1, 1])
    sp = np.array([0, 1, 1, 1, 1, 2])
    b0 = ops.boundary_metrics(labels, sp, e, tolerance=0)
    assert (b0.gt_transitions, b0.gt_recalled, b0.pred_transitions, b0.pred_correct) == (2, 0, 4, 0)
    b1 = ops.boundary_metrics(labels, sp, e, tolerance=1)
    # Pred endpoints {0,1,4,5}: GT edges (2,3),(3,2) touch neither -> recall 0;
    # GT endpoints {2,3}: pred edges (0,1),(4,5) touch neither -> precision 0
    assert (b1.gt_recalled, b1.pred_correct) == (0, 0) and b1.recall == 0.0
    b2 = ops.boundary_metrics(labels, sp, e, tolerance=2)
    # grown by one hop: Pred nodes {0,1,2,3,4,5}, GT nodes {1,2,3,4}
    assert (
        (b2.gt_recalled, b2.pred_correct) == (2, 4) and b2.recall == 100.0 and b2.precision == 100.0
    )
    # perfect superpoints
    bp = ops.boundary_metrics(labels, labels, e, tolerance=0)
    assert bp.recall == 100.0 and bp.precision == 100.0
    oa = ops.oracle_accuracy(labels, sp)
    # superpoint 1 holds labels 0, 0, 1, 1: a tie, 2 correct either way
    assert (oa.correct, oa.total, oa.n_superpoints) == (4, 6, 3)
    assert oa.ooa == pytest.approx(400 / 6)


def test_unlabeled_edges_excluded():
    e = np.array([[0, 1], [1, 2], [2, 3]])
    labels = np.array([0, -1, 1, 1])
    sp = np.array([0, 1, 2, 2])
    bm = ops.boundary_metrics(labels, sp, e)
    # (0,1) and (1,2) touch the unlabeled point 1: only (2,3) counts, and it is no transition
    assert (bm.gt_transitions, bm.pred_transitions) == (0, 0)
    assert bm.recall == 100.0 and bm.precision == 100.0
    oa = ops.oracle_accuracy(labels, sp)
    assert (oa.correct, oa.total) == (3, 3)


def test_oracle_ties_and_ids():
    labels = np.array([3, 1, 1, 3, 2, -1, -1])
    sp = np.array([10**12, 10**12, 5, 5, 7, 7, 99])  # arbitrary, non-consecutive ids
    oa = ops.oracle_accuracy(labels, sp)
    assert (oa.correct, oa.total, oa.n_superpoints) == (3, 5, 4)
    # huge labels and superpoint ids need more than 64 key bits: sort fallback
    big = ops.oracle_accuracy(np.array([2**61, 2**61, 0]), np.array([2**62, 2**62, 0]))
    assert (big.correct, big.total, big.n_superpoints) == (3, 3, 2)


def test_micro_average(rng):
    parts = [random_case(rng, n=120) for _ in range(3)]
    bms = [ops.boundary_metrics(*p) for p in parts]
    oas = [ops.oracle_accuracy(p[0], p[1]) for p in parts]
    tot = bms[0] + bms[1] + bms[2]
    assert tot == sum(bms)
    assert tot.gt_transitions == sum(b.gt_transitions for b in bms)
    assert tot.recall == pytest.approx(
        100.0 * sum(b.gt_recalled for b in bms) / sum(b.gt_transitions for b in bms)
    )
    assert tot.precision == pytest.approx(
        100.0 * sum(b.pred_correct for b in bms) / sum(b.pred_transitions for b in bms)
    )
    ot = sum(oas)
    assert ot.total == sum(o.total for o in oas) and ot.ooa == pytest.approx(
        100.0 * ot.correct / ot.total
    )
    assert ot.n_superpoints == sum(o.n_superpoints for o in oas)
    with pytest.raises(InputError, match="tolerance"):
        bms[0] + ops.boundary_metrics(*parts[0], tolerance=2)


def test_degenerate_inputs():
    empty = ops.boundary_metrics(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2), int))
    assert (empty.gt_transitions, empty.pred_transitions, empty.recall, empty.precision) == (
        0,
        0,
        100.0,
        100.0,
    )
    oa = ops.oracle_accuracy(np.zeros(0, int), np.zeros(0, int))
    assert (oa.correct, oa.total, oa.ooa, oa.n_superpoints) == (0, 0, 100.0, 0)
    one = ops.boundary_metrics([0], [0], np.zeros((0, 2), int))
    assert one.recall == 100.0
    self_loops = ops.boundary_metrics([0, 1], [0, 0], [[0, 0], [1, 1], [0, 1]])
    assert (self_loops.gt_transitions, self_loops.gt_recalled, self_loops.pred_transitions) == (
        1,
        0,
        0,
    )
    assert self_loops.recall == 0.0 and self_loops.precision == 100.0
    unl = ops.oracle_accuracy([-1, -1], [0, 1])
    assert (unl.total, unl.ooa, unl.n_superpoints) == (0, 100.0, 2)


def test_array_kinds(rng):
    labels, sp, edges = random_case(rng, n=200)
    ref = ops.boundary_metrics(labels, sp, edges)
    assert (
        ops.boundary_metrics(labels.astype(np.int32), sp.astype(np.int16), edges.astype(np.int32))
        == ref
    )
    assert ops.boundary_metrics(labels, sp, np.asfortranarray(edges)) == ref
    wide = np.repeat(edges, 2, axis=1)[:, ::2]
    assert ops.boundary_metrics(labels, sp, wide) == ref
    torch = pytest.importorskip("torch")
    t = ops.boundary_metrics(
        torch.from_numpy(labels), torch.from_numpy(sp), torch.from_numpy(edges)
    )
    assert t == ref
    assert ops.oracle_accuracy(
        torch.from_numpy(labels), torch.from_numpy(sp)
    ) == ops.oracle_accuracy(labels, sp)


def test_thread_invariance(rng):
    n = 200000
    labels = rng.integers(-1, 6, n)
    sp = rng.integers(0, 5000, n)
    edges = np.stack([np.repeat(np.arange(n), 4), rng.integers(0, n, 4 * n)], 1)
    for tol in (1, 2):
        a = ops.boundary_metrics(labels, sp, edges, tolerance=tol, threads=1)
        assert a == ops.boundary_metrics(labels, sp, edges, tolerance=tol, threads=2)
        assert a == ops.boundary_metrics(labels, sp, edges, tolerance=tol, threads=7)
    assert ops.oracle_accuracy(labels, sp, threads=1) == ops.oracle_accuracy(labels, sp, threads=3)


@given(
    st.integers(1, 40).flatmap(
        lambda n: st.tuples(
            st.lists(st.integers(-1, 3), min_size=n, max_size=n),
            st.lists(st.integers(0, 5), min_size=n, max_size=n),
            st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=120),
        )
    ),
    st.integers(0, 3),
)
def test_property_matches_reference(case, tolerance):
    labels, sp, edges = case
    edges = np.array(edges, dtype=np.int64).reshape(-1, 2)
    check(np.array(labels), np.array(sp), edges, tolerance, threads=2)


@pytest.mark.parametrize(
    "labels, sp, edges, kwargs, match",
    [
        ([0, 1], [0], [[0, 1]], {}, "labels.*length"),
        ([0, -2], [0, 1], [[0, 1]], {}, "labels.*>= -1"),
        ([0, 1], [0, -1], [[0, 1]], {}, "superpoints.*>= 0"),
        ([0.5, 1], [0, 1], [[0, 1]], {}, "labels.*integer"),
        ([0, 1], [0, 1], [[0, 2]], {}, "edges.*< 2"),
        ([0, 1], [0, 1], [[-1, 0]], {}, "edges.*>= 0"),
        ([0, 1], [0, 1], [[0, 1, 1]], {}, "edges.*shape"),
        ([0, 1], [0, 1], [[0, 1]], {"tolerance": -1}, "tolerance"),
        ([0, 1], [0, 1], [[0, 1]], {"tolerance": 1.5}, "tolerance"),
        ([0, 1], [0, 1], [[0, 1]], {"threads": -1}, "threads"),
    ],
)
def test_bad_input(labels, sp, edges, kwargs, match):
    with pytest.raises(InputError, match=match):
        ops.boundary_metrics(np.array(labels), np.array(sp), np.array(edges), **kwargs)


def test_oracle_bad_input():
    with pytest.raises(InputError, match="labels.*length"):
        ops.oracle_accuracy([0, 1, 2], [0, 1])
    with pytest.raises(InputError, match="superpoints"):
        ops.oracle_accuracy([0, 1], [[0, 1]])
