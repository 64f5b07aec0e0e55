"""ops.hybrid_rounds: the hybrid encoder's three averaging rounds, bit for bit the numpy
recipe of overseg.model.hybrid (smooth_rows over [eigen, zc, zc^2], then the step inputs)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from ops.test_features import smooth_ref
from overseg import ops
from overseg.errors import InputError


def rounds_ref(eigen, xyz, neighbors, z_mean, voxel_size, smooth=smooth_ref):
    """The reference recipe: (eigen after 1 round, after 3 rounds, steps (4, N)), numpy."""
    zc = xyz[:, 2].astype(np.float32) - np.float32(z_mean)
    cols = np.empty((len(xyz), 6), dtype=np.float32)
    cols[:, :4] = eigen
    cols[:, 4] = zc
    cols[:, 5] = zc * zc
    s1 = smooth(cols, neighbors, 1)
    s3 = smooth(s1, neighbors, 2)
    inv_v = np.float32(1.0 / voxel_size)
    steps = []
    for s in (s1, s3):
        mean_z = s[:, 4]
        steps.append((zc - mean_z) * inv_v / np.float32(4.0))
        steps.append(np.sqrt(np.maximum(s[:, 5] - mean_z * mean_z, 0.0)) * inv_v)
    return s1[:, :4], s3[:, :4], np.stack(steps)


def assert_same(got, want):
    assert len(got) == len(want) == 3
    for a, b in zip(got, want):
        assert a.dtype == np.float32
        np.testing.assert_array_equal(a, b)


def scene(rng, n=2000):
    xyz = np.c_[rng.random((n, 2)) * 20, rng.random(n) * 3 + 100.0].astype(np.float32)
    nb, _ = ops.knn_graph(xyz, 12, 1, threads=1)
    nb = nb.copy()
    nb[::5, 8:] = -1  # padding
    eigen = ops.geometric_features(xyz, nb, threads=1).as_array()
    return xyz, nb, eigen


def test_equals_smooth_rows_and_the_numpy_recipe_bit_for_bit(rng):
    xyz, nb, eigen = scene(rng)
    zm = np.float32(xyz[:, 2].mean())
    want = rounds_ref(eigen, xyz, nb, zm, 0.3)
    # the same with ops.smooth_rows as the averaging: the kernel is its arithmetic
    assert_same(
        rounds_ref(
            eigen, xyz, nb, zm, 0.3, smooth=lambda v, n, r: ops.smooth_rows(v, n, r, threads=1)
        ),
        want,
    )
    for idx in (nb, nb.astype(np.int64)):
        for threads in (1, 2, 5):
            got = ops.hybrid_rounds(eigen, xyz, idx, z_mean=zm, voxel_size=0.3, threads=threads)
            assert got[0].shape == got[1].shape == (len(xyz), 4)
            assert got[2].shape == (4, len(xyz))
            assert_same(got, want)


def test_reused_first_round_gives_the_same_result(rng):
    xyz, nb, eigen = scene(rng, 1500)
    zm = np.float32(xyz[:, 2].mean())
    want = ops.hybrid_rounds(eigen, xyz, nb, z_mean=zm, voxel_size=0.25, threads=2)
    s1 = ops.smooth_rows(eigen, nb, 1, threads=1)
    block = np.full((len(xyz), 11), np.nan, dtype=np.float32)  # read in place, columns 3..6
    block[:, 3:7] = s1
    for given_s1 in (s1, block[:, 3:7], s1.astype(np.float64)):
        got = ops.hybrid_rounds(
            eigen, xyz, nb, z_mean=zm, voxel_size=0.25, eigen_s1=given_s1, threads=3
        )
        assert_same(got, want)
    view = ops.hybrid_rounds(
        eigen, xyz, nb, z_mean=zm, voxel_size=0.25, eigen_s1=block[:, 3:7], threads=1
    )[0]
    assert np.shares_memory(view, block)  # the given block, not a copy
    # the first round really comes from eigen_s1: a different one changes the result
    other = ops.hybrid_rounds(
        eigen, xyz, nb, z_mean=zm, voxel_size=0.25, eigen_s1=s1 + 1, threads=1
    )
    np.testing.assert_array_equal(other[0], s1 + 1)
    assert not np.array_equal(other[1], want[1])


def test_lone_voxels_and_zero_spread():
    # a voxel without neighbours: its own row, zero spread exactly (+0, as numpy.maximum gives)
    xyz = np.array([[0, 0, 1], [1, 0, 1], [5, 5, 2]], dtype=np.float32)
    nb = np.array([[1], [0], [-1]])
    eigen = np.array([[0, 0, 1, 0]] * 3, dtype=np.float32)
    got = ops.hybrid_rounds(eigen, xyz, nb, z_mean=1.0, voxel_size=0.5, threads=1)
    assert_same(got, rounds_ref(eigen, xyz, nb, 1.0, 0.5))
    steps = got[2]
    assert not np.signbit(steps[[1, 3]]).any()
    assert steps[0, 2] == 0 and steps[1, 2] == 0


@given(
    st.integers(1, 30).flatmap(
        lambda n: st.tuples(
            hnp.arrays(np.float32, (n, 4), elements=st.floats(0, 1, width=32)),
            hnp.arrays(np.float32, (n, 3), elements=st.floats(-50, 50, width=32)),
            hnp.arrays(
                np.int64, st.integers(0, 8).map(lambda k: (n, k)), elements=st.integers(-1, n - 1)
            ),
        )
    ),
    st.floats(0.05, 2.0),
    st.integers(1, 4),
)
def test_property_matches_the_numpy_recipe(case, voxel_size, threads):
    eigen, xyz, nb = case
    zm = np.float32(xyz[:, 2].mean())
    want = rounds_ref(eigen, xyz, nb, zm, voxel_size)
    got = ops.hybrid_rounds(eigen, xyz, nb, z_mean=zm, voxel_size=voxel_size, threads=threads)
    assert_same(got, want)
    reused = ops.hybrid_rounds(
        eigen, xyz, nb, z_mean=zm, voxel_size=voxel_size, eigen_s1=want[0], threads=1
    )
    assert_same(reused, want)


def test_empty_and_bad_inputs():
    e = np.zeros((0, 4), np.float32)
    e1, e3, steps = ops.hybrid_rounds(
        e, np.zeros((0, 3), np.float32), np.zeros((0, 2)), z_mean=0, voxel_size=1
    )
    assert e1.shape == e3.shape == (0, 4) and steps.shape == (4, 0)
    xyz = np.zeros((3, 3), np.float32)
    eig = np.zeros((3, 4), np.float32)
    nb = np.array([[1], [2], [0]])
    with pytest.raises(InputError, match="neighbors"):
        ops.hybrid_rounds(eig, xyz, np.array([[1], [3], [0]]), z_mean=0, voxel_size=1)
    with pytest.raises(InputError, match="neighbors"):
        ops.hybrid_rounds(eig, xyz, nb[:2], z_mean=0, voxel_size=1)
    with pytest.raises(InputError, match="eigen"):
        ops.hybrid_rounds(eig[:, :3], xyz, nb, z_mean=0, voxel_size=1)
    with pytest.raises(InputError, match="eigen_s1"):
        ops.hybrid_rounds(eig, xyz, nb, z_mean=0, voxel_size=1, eigen_s1=eig[:2])
    with pytest.raises(InputError, match="xyz"):
        ops.hybrid_rounds(eig, xyz.astype(np.float64), nb, z_mean=0, voxel_size=1)
    with pytest.raises(InputError, match="voxel_size"):
        ops.hybrid_rounds(eig, xyz, nb, z_mean=0, voxel_size=0)
    with pytest.raises(InputError, match="threads"):
        ops.hybrid_rounds(eig, xyz, nb, z_mean=0, voxel_size=1, threads=-1)


def test_rounds_in_row_ranges_equal_the_whole_graph_and_the_numpy_recipe(rng):
    """HybridRounds: rounds 1 and 2 stored, the third computed for row ranges into the
    caller's buffers (columns of a wider block), equal to the whole-graph recipe bit for bit
    for any split and thread count; eigen read in place from a column view of a block."""
    xyz, nb, eigen = scene(rng, 1700)
    zm = np.float32(xyz[:, 2].mean())
    want = rounds_ref(eigen, xyz, nb, zm, 0.3)
    block = np.full((len(xyz), 7), np.nan, dtype=np.float32)
    block[:, 2:6] = eigen
    for eig_in in (eigen, block[:, 2:6]):
        r = ops.HybridRounds(eig_in, xyz, nb.astype(np.int32), z_mean=zm, voxel_size=0.3,
                             threads=2)  # fmt: skip
        assert r.rows1.shape == r.rows2.shape == (len(xyz), 6) and len(r) == len(xyz)
        np.testing.assert_array_equal(r.eigen_s1, want[0])
        for cuts in ([0, len(xyz)], [0, 1, 513, 514, 1200, len(xyz)]):
            e3 = np.full((len(xyz), 18), np.nan, dtype=np.float32)
            steps = np.full((4, len(xyz)), np.nan, dtype=np.float32)
            for a, b in zip(cuts[:-1], cuts[1:]):
                out = np.empty((b - a + 3, 18), dtype=np.float32)  # more rows than needed
                st_buf = np.empty((4, b - a + 5), dtype=np.float32)
                r.third(a, b, out, st_buf, eigen_col=8, threads=3)
                e3[a:b] = out[: b - a]
                steps[:, a:b] = st_buf[:, : b - a]
            np.testing.assert_array_equal(e3[:, 8:12], want[1])
            np.testing.assert_array_equal(steps, want[2])


def test_third_round_checks_its_range_and_buffers(rng):
    xyz, nb, eigen = scene(rng, 50)
    r = ops.HybridRounds(eigen, xyz, nb, z_mean=0.0, voxel_size=0.5)
    e3 = np.empty((50, 4), np.float32)
    steps = np.empty((4, 50), np.float32)
    r.third(10, 10, e3, steps)  # an empty range writes nothing
    with pytest.raises(InputError, match="stop"):
        r.third(10, 51, e3, steps)
    with pytest.raises(InputError, match="stop"):
        r.third(20, 10, e3, steps)
    with pytest.raises(InputError, match="eigen_out"):
        r.third(0, 50, e3[:40], steps)
    with pytest.raises(InputError, match="eigen_out"):
        r.third(0, 50, e3, steps, eigen_col=1)
    with pytest.raises(InputError, match="eigen_out"):
        r.third(0, 50, e3.astype(np.float64), steps)
    with pytest.raises(InputError, match="steps_out"):
        r.third(0, 50, e3, steps[:3])
    with pytest.raises(InputError, match="steps_out"):
        r.third(0, 50, e3, steps[:, ::2])
    ro = steps.copy()
    ro.flags.writeable = False
    with pytest.raises(InputError, match="steps_out"):
        r.third(0, 50, e3, ro)


def test_rows1_in_a_callers_buffer_overwritten_range_by_range(rng):
    """rows1_out: round 1's rows written into 6 columns of the caller's block (the hybrid
    encoder's embedding columns); third(start, stop) reads them only at its own rows, so
    overwriting each range after its third round (as the embedding does) changes nothing."""
    xyz, nb, eigen = scene(rng, 1300)
    zm = np.float32(xyz[:, 2].mean())
    want = rounds_ref(eigen, xyz, nb, zm, 0.4)
    block = np.full((len(xyz), 16), np.nan, dtype=np.float32)
    r = ops.HybridRounds(eigen, xyz, nb, z_mean=zm, voxel_size=0.4, rows1_out=block[:, 8:14],
                         threads=2)  # fmt: skip
    assert np.shares_memory(r.rows1, block) and np.shares_memory(r.eigen_s1, block)
    np.testing.assert_array_equal(r.eigen_s1, want[0])
    e3 = np.empty((len(xyz), 4), np.float32)
    steps = np.empty((4, len(xyz)), np.float32)
    for a in range(0, len(xyz), 100):
        b = min(len(xyz), a + 100)
        out = np.empty((b - a, 4), np.float32)
        st_buf = np.empty((4, b - a), np.float32)
        r.third(a, b, out, st_buf)
        e3[a:b], steps[:, a:b] = out, st_buf
        block[a:b, 8:16] = -7.0  # the embedding of this range replaces round 1's rows
    np.testing.assert_array_equal(e3, want[1])
    np.testing.assert_array_equal(steps, want[2])
    with pytest.raises(InputError, match="rows1_out"):
        ops.HybridRounds(eigen, xyz, nb, z_mean=zm, voxel_size=0.4, rows1_out=block[:, ::2][:, :6])
    with pytest.raises(InputError, match="rows1_out"):
        ops.HybridRounds(eigen, xyz, nb, z_mean=zm, voxel_size=0.4, rows1_out=block[:, :5])


@pytest.mark.parametrize("n", [1, 2, 5])
def test_column_strided_views_are_read_by_value(n):
    """A view whose columns are not contiguous (every other column of a wider array) is
    copied, one row as well as many: the rounds see its values, not the memory between
    them (a single row was read in place as if contiguous)."""
    base = (np.arange(n * 8, dtype=np.float32).reshape(n, 8) + 1) / 7
    view = base[:, ::2]
    xyz = np.zeros((n, 3), np.float32)
    xyz[:, 0] = np.arange(n)
    nb = np.full((n, 2), -1, np.int32)
    nb[1:, 0] = np.arange(n - 1)
    got = ops.HybridRounds(view, xyz, nb, z_mean=0.0, voxel_size=1.0, threads=1)
    want = ops.HybridRounds(view.copy(), xyz, nb, z_mean=0.0, voxel_size=1.0, threads=1)
    np.testing.assert_array_equal(got.rows1, want.rows1)
    np.testing.assert_array_equal(got.rows2, want.rows2)
    s = ops.smooth_rows(view, nb, 1, threads=1, scale=1.0)
    np.testing.assert_array_equal(s, ops.smooth_rows(view.copy(), nb, 1, threads=1))
