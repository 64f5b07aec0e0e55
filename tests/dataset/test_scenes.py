"""A small labelled scene for the dataset tests (no dependency on other modules), and its checks.

toy_scene(): 60 m x 60 m ground (label 0), a box building with a roof that overhangs the
ground by 2 m (label 1), three trees (label 2) and a few unlabeled points (-1). The overhang
puts roof and ground points in the same BEV pixels: refinement must split them.
"""

from __future__ import annotations

import numpy as np
from overseg.io import PointCloud


def toy_scene(
    seed: int = 0, spacing: float = 0.3, extent: float = 60.0, offset=(0.0, 0.0, 0.0)
) -> PointCloud:
    rng = np.random.default_rng(seed)
    parts, labels = [], []
    g = np.arange(0.0, extent, spacing)
    gx, gy = np.meshgrid(g, g)
    ground = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
    ground[:, :2] += rng.uniform(-0.1, 0.1, (len(ground), 2))
    ground[:, 2] = 0.02 * rng.standard_normal(len(ground)) + 0.01 * ground[:, 0]
    ground[:, :2] = np.clip(ground[:, :2], 0.0, extent - 1e-3)
    parts.append(ground)
    labels.append(np.zeros(len(ground), np.int64))
    # building: walls x 20..30, y 20..32, roof at 6 m overhanging by 2 m
    r = np.arange(18.0, 32.0, spacing)
    s = np.arange(18.0, 34.0, spacing)
    rx, ry = np.meshgrid(r, s)
    roof = np.stack([rx.ravel(), ry.ravel(), np.full(rx.size, 6.0)], 1)
    roof[:, 2] += 0.02 * rng.standard_normal(len(roof))
    zs = np.arange(0.2, 6.0, spacing)
    walls = []
    for x in (20.0, 30.0):
        yy, zz = np.meshgrid(np.arange(20.0, 32.0, spacing), zs)
        walls.append(np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], 1))
    for y in (20.0, 32.0):
        xx, zz = np.meshgrid(np.arange(20.0, 30.0, spacing), zs)
        walls.append(np.stack([xx.ravel(), np.full(xx.size, y), zz.ravel()], 1))
    bld = np.concatenate([roof] + walls)
    parts.append(bld)
    labels.append(np.ones(len(bld), np.int64))
    # trees: crowns (spheres) on trunks
    for cx, cy in ((8.0, 10.0), (12.0, 10.0), (45.0, 45.0)):
        u = rng.standard_normal((1500, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        crown = np.array([cx, cy, 6.0]) + 1.6 * u * rng.uniform(0.8, 1.0, (1500, 1))
        trunk = np.stack([np.full(40, cx), np.full(40, cy), np.linspace(0.1, 4.5, 40)], 1)
        t = np.concatenate([crown, trunk])
        parts.append(t)
        labels.append(np.full(len(t), 2, np.int64))
    noise = rng.uniform([0, 0, 10], [extent, extent, 12], (30, 3))
    parts.append(noise)
    labels.append(np.full(len(noise), -1, np.int64))
    xyz = np.concatenate(parts) + np.asarray(offset, dtype=np.float64)
    lab = np.concatenate(labels)
    inten = np.choose(np.clip(lab, 0, 2), [300.0, 900.0, 500.0]) + rng.uniform(0, 50, len(lab))
    return PointCloud(
        xyz=xyz,
        attributes={"intensity": inten.astype(np.uint16)},
        labels=lab,
        meta={"format": "synthetic", "name": f"toy{seed}"},
    )


def test_toy_scene_is_labelled_and_deterministic():
    a, b = toy_scene(1), toy_scene(1)
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.labels, b.labels)
    assert set(np.unique(a.labels).tolist()) == {-1, 0, 1, 2}
    assert len(a.xyz) == len(a.labels) == len(a.attributes["intensity"])
