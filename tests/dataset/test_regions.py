"""scene_regions: the refined teacher regions of a whole scene are the regions build_dataset
writes for each of its blocks (the learned boundary's "region" target)."""

from __future__ import annotations

import numpy as np
import pytest
from dataset.test_scenes import toy_scene
from overseg.dataset import DistillationDataset, build_dataset, make_blocks
from overseg.dataset.regions import region_settings, scene_regions
from overseg.errors import InputError

FAST = dict(block_size=30.0, min_points=500, merge_radius=0.0)


def test_scene_regions_equal_build_dataset_blocks(tmp_path):
    cloud = toy_scene(0)
    reg = scene_regions(cloud, name="toy", threads=1, **FAST)
    build_dataset([("toy", cloud)], tmp_path / "ds", progress=False, val_fraction=0.0,
                  threads=1, **FAST)  # fmt: skip
    ds = DistillationDataset(tmp_path / "ds", split=None, as_numpy=True)
    blocks = {b.index: b for b in make_blocks(np.asarray(cloud.xyz), 30.0, 0.0, 500)}
    assert reg.n_blocks == len(ds) == len(blocks)
    seen = set()
    for i in range(len(ds)):
        s = ds[i]
        ids = blocks[s["block"]].point_ids
        mine, theirs = reg.region[ids], np.asarray(s["region"])
        assert np.array_equal(mine < 0, theirs < 0)
        ok = theirs >= 0
        # the same partition of the block, ids shifted by the block's offset
        assert len(np.unique(mine[ok])) == len(np.unique(theirs[ok]))
        assert len(np.unique(np.stack([mine[ok], theirs[ok]], 1), axis=0)) == len(
            np.unique(theirs[ok]))  # fmt: skip
        assert len(np.unique(reg.block[ids][ok])) == 1
        assert not seen & set(mine[ok].tolist())  # scene-wide ids: no two blocks share one
        seen |= set(mine[ok].tolist())
    covered = np.zeros(len(cloud.xyz), bool)
    for b in blocks.values():
        covered[b.point_ids] = True
    assert (reg.region[~covered] == -1).all() and (reg.block[~covered] == -1).all()
    assert reg.n_regions == len(seen) > 3  # ground, building parts, trees


def test_region_settings_defaults_and_unknown():
    s = region_settings(min_points=7)
    assert s["min_points"] == 7 and s["block_size"] == 50.0 and s["knn"] == 10
    assert not {"out_dir", "workers", "teacher", "shard_size"} & set(s)
    with pytest.raises(InputError, match="unknown settings"):
        region_settings(blok_size=3.0)
