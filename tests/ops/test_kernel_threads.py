"""The kernels of segment()'s stages give the same bits for any thread count (issue 22 item 8).

Sizes are above the fixed chunk grains of the kernels (65536 rows, 16384 for the edges), so 1, 2
and 7 threads split the work differently, and the prefetch hints of the kernels (prefetch.hpp)
run over chunk ends and short last chunks.
"""

from __future__ import annotations

import numpy as np
import pytest
from overseg import ops, synthetic
from reference import knn_ckdtree_ref, symmetric_edges_ref

THREADS = (1, 2, 7)


@pytest.fixture(scope="module")
def scene():
    cloud = synthetic.generate_scene("urban", n_points=250_000, seed=3, utm_offset=True)
    return np.ascontiguousarray(cloud.xyz, dtype=np.float64)


@pytest.fixture(scope="module")
def voxels(scene):
    grid = ops.voxelize(scene, 0.2, threads=2)
    local = np.empty((grid.n_voxels, 3), dtype=np.float32)
    np.subtract(grid.means, grid.origin, out=local, casting="same_kind")
    return grid, local


def test_voxelize_threads(scene):
    ref = ops.voxelize(scene, 0.2, threads=1)
    for t in THREADS[1:]:
        g = ops.voxelize(scene, 0.2, threads=t)
        for name in ("inverse", "coords", "counts", "means", "order", "offsets"):
            np.testing.assert_array_equal(getattr(g, name), getattr(ref, name), err_msg=name)
    # voxel means are sums in point order: the float64 mean of each voxel's points
    m = ref.n_voxels
    sums = np.stack(
        [np.bincount(ref.inverse, weights=scene[:, a], minlength=m) for a in range(3)], 1
    )
    np.testing.assert_allclose(ref.means, sums / ref.counts[:, None], rtol=0, atol=1e-6)


def test_knn_graph_threads_and_scipy(voxels):
    _, local = voxels
    assert len(local) > 65536
    nb1, e1 = ops.knn_graph(local, 12, 8, threads=1)
    for t in THREADS[1:]:
        nb, e = ops.knn_graph(local, 12, 8, threads=t)
        np.testing.assert_array_equal(nb, nb1)
        np.testing.assert_array_equal(e, e1)
    # the same neighbour distances as scipy's kd-tree (ids may differ only within exact ties)
    idx, dist = knn_ckdtree_ref(local, 12, workers=2)
    p = local.astype(np.float64)
    d_ours = np.sqrt(((p[nb1] - p[:, None, :]) ** 2).sum(-1))
    np.testing.assert_allclose(d_ours, dist, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(e1, symmetric_edges_ref(nb1[:, :8]))


def test_features_threads(voxels):
    _, local = voxels
    nb, _ = ops.knn_graph(local, 12, 8, threads=2)
    ref = ops.geometric_features(local, nb, threads=1).as_array()
    for t in THREADS[1:]:
        np.testing.assert_array_equal(ops.geometric_features(local, nb, threads=t).as_array(), ref)


@pytest.mark.parametrize("coarsen", [0.0, 1.5])
def test_cluster_threads(voxels, coarsen):
    grid, local = voxels
    nb, edges = ops.knn_graph(local, 12, 8, threads=2)
    gf = ops.geometric_features(local, nb, threads=2).as_array()
    desc = np.ascontiguousarray(np.concatenate([local / np.float32(5.0), gf], 1), dtype=np.float32)
    w = grid.counts.astype(np.float64)
    e32 = edges.astype(np.int32)

    def run(t):
        return ops.cluster_superpoints(e32, desc, weights=w, n_superpoints=500, coarsen=coarsen,
                                       threads=t)

    ref = run(1)
    assert ref.max() + 1 == 500
    for t in THREADS[1:]:
        np.testing.assert_array_equal(run(t), ref)
