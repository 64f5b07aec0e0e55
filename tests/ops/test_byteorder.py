"""Arrays in the other byte order (big-endian ``>f4``, ``>f8``, ``>i8`` ... as some files
store them) give every kernel the same result as the native arrays (issue 23 item 6:
the bindings raised TypeError on them)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from overseg import ops


def swapped(a: np.ndarray) -> np.ndarray:
    """The same values in the non-native byte order."""
    out = a.astype(a.dtype.newbyteorder("S"))
    assert not out.dtype.isnative and np.array_equal(out, a)
    return out


def same(a, b) -> None:
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.dtype.isnative
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(5)
    xyz = rng.random((3000, 3)) * [20.0, 20.0, 4.0]
    nb = ops.knn(xyz, 8, return_distances=False)
    edges = ops.symmetric_edges(nb)
    labels = (xyz[:, 0] > 10).astype(np.int64) + 2 * (xyz[:, 2] > 2)
    return xyz, nb, edges, labels


CASES = {
    "voxelize": lambda c, s: ops.voxelize(s(c[0]), 0.5),
    "voxelize_f32": lambda c, s: ops.voxelize(s(c[0].astype(np.float32)), 0.5),
    "occupied_cells": lambda c, s: ops.occupied_cells(s(c[0]), 0.5, 2),
    "voxel_mean": lambda c, s: ops.voxel_mean(s(c[0]), ops.voxelize(c[0], 1.0)),
    "voxel_majority": lambda c, s: ops.voxel_majority(s(c[3]), ops.voxelize(c[0], 1.0)),
    "knn": lambda c, s: ops.knn(s(c[0]), 6),
    "knn_f32": lambda c, s: ops.knn(s(c[0].astype(np.float32)), 6),
    "knn_query": lambda c, s: ops.knn_query(s(c[0]), s(c[0][:50]), 4),
    "knn_graph": lambda c, s: ops.knn_graph(s(c[0]), 8, 4, features=True),
    "symmetric_edges": lambda c, s: ops.symmetric_edges(s(c[1])),
    "symmetric_edges_i32": lambda c, s: ops.symmetric_edges(s(c[1].astype(np.int32))),
    "geometric_features": lambda c, s: ops.geometric_features(s(c[0]), s(c[1])),
    "smooth_rows": lambda c, s: ops.smooth_rows(s(c[0].astype(np.float32)), s(c[1]), 2),
    "cluster_superpoints": lambda c, s: ops.cluster_superpoints(
        s(c[2]), s(c[0].astype(np.float32)), weights=s(np.ones(len(c[0]))), n_superpoints=40
    ),
    "cluster_grid": lambda c, s: ops.cluster_grid(
        s(c[0][:900, 2].reshape(30, 30).astype(np.float32)), n_segments=20
    ),
    "split_components": lambda c, s: ops.split_components(s(c[2]), s(c[3]), s(c[3])),
    "merge_small": lambda c, s: ops.merge_small(s(c[2]), s(c[3] * 0), s(c[3]), 5),
    "rasterize_bev": lambda c, s: ops.rasterize_bev(s(c[0]), 0.5, attrs=s(c[0][:, 2].copy())),
    "lift_masks": lambda c, s: ops.lift_masks(
        s(np.arange(1600, dtype=np.int64).reshape(40, 40)),
        s(ops.rasterize_bev(c[0], 0.5).pixel_index),
    ),
    "serialize": lambda c, s: ops.serialize(s(ops.voxelize(c[0], 0.5).coords.astype(np.int64))),
    "kernel_map": lambda c, s: ops.kernel_map(s(ops.voxelize(c[0], 0.5).coords.astype(np.int64))),
    "downsample_map": lambda c, s: ops.downsample_map(s(ops.voxelize(c[0], 0.5).coords)),
    "submconv": lambda c, s: ops.submconv(
        s(c[0].astype(np.float32)),
        s(np.c_[np.arange(len(c[0])), c[1][:, :2]]),
        s(np.full((3, 3, 2), 0.5, np.float32)),
    ),
    "boundary_metrics": lambda c, s: ops.boundary_metrics(s(c[3]), s(c[3] % 2), s(c[2])),
    "oracle_accuracy": lambda c, s: ops.oracle_accuracy(s(c[3]), s(c[3] % 2)),
    "voxel_adjacency": lambda c, s: ops.voxel_adjacency(s(ops.voxelize(c[0], 1.0).coords)),
    "vccs": lambda c, s: ops.vccs(
        s(ops.voxelize(c[0], 0.5).means),
        s(ops.voxelize(c[0], 0.5).coords),
        voxel_resolution=0.5,
        seed_resolution=2.0,
    ),
    "l0_partition": lambda c, s: ops.l0_partition(
        s(c[0].astype(np.float32)), s(c[2]), reg_strength=0.5, edge_weights=s(np.ones(len(c[2])))
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_big_endian_inputs_give_the_native_result(cloud, name):
    fn = CASES[name]
    same(fn(cloud, swapped), fn(cloud, lambda a: a))
