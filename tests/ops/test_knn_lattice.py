"""k-NN of voxel centroids (the neighbours stage of geometric mode): the grid search, the
kd-tree and the fused graph give the exact top k under (squared distance, id) for every
thread count, against a brute-force reference and scipy's cKDTree, on the degenerate inputs
a voxel lattice produces (exact ties, duplicates, lines, one or two points, UTM offsets,
k larger than n - 1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from overseg import ops
from overseg.ops.neighbors import knn_origin
from reference import knn_brute_ref, knn_ckdtree_ref

ALGORITHMS = ("grid", "kdtree", "auto")


def brute_knn(xyz: np.ndarray, k: int) -> np.ndarray:
    """(n, k) ids sorted by (d^2, id), -1 padded, from the coordinates the kernels store
    (float64 input recentred like knn, so near-ties round the same way)."""
    origin = knn_origin(xyz)
    pts = xyz.astype(np.float64) - (0.0 if origin is None else np.asarray(origin))
    return knn_brute_ref(pts, k)[0]


def check_all(xyz: np.ndarray, k: int) -> None:
    want = brute_knn(xyz, k)
    for algorithm in ALGORITHMS:
        for threads in (1, 2, 3):
            got = ops.knn(xyz, k, threads=threads, return_distances=False, algorithm=algorithm)
            np.testing.assert_array_equal(got, want, err_msg=f"{algorithm} T={threads}")
    kg = min(k, 8)
    for threads in (1, 2):
        nb, edges = ops.knn_graph(xyz, k, kg, threads=threads, edge_dtype=np.int32)
        np.testing.assert_array_equal(nb, want, err_msg=f"knn_graph T={threads}")
        np.testing.assert_array_equal(
            edges.reshape(-1, 2), ops.symmetric_edges(want[:, :kg]).reshape(-1, 2)
        )


@st.composite
def lattice_clouds(draw):
    """Voxel centroids: distinct cells of a 0.3 m lattice with their centre (exact ties) or
    a jittered centroid, some cells repeated (duplicates), optionally far from 0."""
    n = draw(st.integers(1, 70))
    cells = draw(
        st.lists(
            st.tuples(st.integers(0, 6), st.integers(0, 6), st.integers(0, 2)),
            min_size=n, max_size=n,
        )
    )
    xyz = (np.asarray(cells, dtype=np.float64) + 0.5) * 0.3
    if draw(st.booleans()):
        seed = draw(st.integers(0, 2**31 - 1))
        xyz += np.random.default_rng(seed).uniform(-0.149, 0.149, xyz.shape)
    if draw(st.booleans()):
        xyz += np.array([651234.0, 5412345.0, 312.0])
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    return xyz.astype(dtype)


@settings(max_examples=60, deadline=None)
@given(lattice_clouds(), st.integers(1, 16))
def test_property_lattice_clouds_match_brute_force(xyz, k):
    check_all(xyz, k)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_collinear_duplicates_and_tiny_clouds(dtype):
    line = np.c_[np.arange(50.0) * 0.3, np.zeros(50), np.zeros(50)]
    cases = {
        "collinear": line,
        "collinear utm": line + np.array([7.0e5, 5.0e6, 100.0]),
        "duplicates": np.repeat(line[:10], 4, axis=0),
        "all identical": np.zeros((30, 3)),
        "one point": np.zeros((1, 3)),
        "two points": np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]]),
        "plane lattice": np.c_[np.mgrid[0:9, 0:9].reshape(2, -1).T * 0.3, np.zeros(81)],
    }
    for name, xyz in cases.items():
        for k in (1, 8, 12, len(xyz) + 3):  # k > n - 1: padded rows
            try:
                check_all(xyz.astype(dtype), k)
            except AssertionError as err:
                raise AssertionError(f"{name}, k={k}: {err}") from None


def test_voxel_centroids_match_scipy_ckdtree(rng):
    """A 30k-voxel scene (ties are rare off the lattice): the ids of cKDTree's k + 1 nearest,
    itself dropped, for the grid and the kd-tree, at 1 and 2 threads."""
    pytest.importorskip("scipy.spatial")
    a = 20000
    ground = np.c_[rng.random((a, 2)) * 60, rng.normal(0, 0.02, a)]
    wall = np.c_[np.full(a, 30.0) + rng.normal(0, 0.02, a), rng.random(a) * 60, rng.random(a) * 8]
    pts = np.concatenate([ground, wall]) + np.array([6.5e5, 5.4e6, 200.0])
    keys, inverse = np.unique(np.floor(pts / 0.3).astype(np.int64), axis=0, return_inverse=True)
    centroids = np.zeros((len(keys), 3))
    np.add.at(centroids, inverse.reshape(-1), pts)
    centroids /= np.bincount(inverse.reshape(-1))[:, None]
    local = (centroids - centroids.min(0)).astype(np.float32)  # what the stage queries
    k = 12
    want = knn_ckdtree_ref(local, k)[0]  # distinct centroids: each point is its own first
    for algorithm in ("grid", "kdtree"):
        for threads in (1, 2):
            got = ops.knn(local, k, threads=threads, return_distances=False, algorithm=algorithm)
            np.testing.assert_array_equal(got, want, err_msg=f"{algorithm} T={threads}")
    nb, _ = ops.knn_graph(local, k, 8, threads=2, edge_dtype=np.int32)
    np.testing.assert_array_equal(nb, want)
