"""build_dataset end to end: store, manifest, DistillationDataset, Dask vs serial, resume,
errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp
from dataset.test_scenes import toy_scene
from overseg import synthetic
from overseg.dataset import (
    DistillationDataset,
    Manifest,
    build_dataset,
    collate_blocks,
    load_manifest,
    split_of,
)
from overseg.dataset import build as build_mod
from overseg.errors import InputError
from overseg.io import PointCloud
from scipy.sparse.csgraph import connected_components

# merge_radius=0: regions must then be connected in the plain k-NN graph, checked below
FAST = dict(block_size=30.0, min_points=500, merge_radius=0.0, progress=False)


@pytest.fixture(scope="module")
def scenes():
    return [
        ("toy", toy_scene(0, offset=(770000.0, 6270000.0, 30.0))),  # UTM-sized coordinates
        ("urban", synthetic.generate_scene(kind="urban", n_points=60_000, seed=1)),
    ]


@pytest.fixture(scope="module")
def built(tmp_path_factory, scenes):
    out = tmp_path_factory.mktemp("ds") / "serial"
    man = build_dataset(scenes, out, **FAST)
    return out, man


def _samples(directory):
    ds = DistillationDataset(directory, as_numpy=True, images=True)
    return [ds.read(i) for i in range(len(ds))]


def test_samples_are_complete_pure_and_connected(built, scenes):
    out, man = built
    assert man["counts"]["scenes"] == 2 and not man.failed
    assert man["counts"]["samples"] == len(man.samples) > 4
    ds = DistillationDataset(out, as_numpy=True)
    total = 0
    for i in range(len(ds)):
        s = ds.read(i)
        meta = ds.samples[i]
        n = len(s["coord"])
        total += n
        assert s["coord"].dtype == np.float32 and s["coord"].shape == (n, 3)
        assert s["feat"].dtype == np.float32 and s["feat"].shape == (n, 2)
        assert s["region"].dtype == np.int64 and s["label"].dtype == np.int64
        assert s["origin"].dtype == np.float64 and s["origin"].shape == (3,)
        # local coordinates: the block footprint starts at the origin
        assert s["coord"][:, :2].min() >= 0 and s["coord"][:, :2].max() < 30.0 + 1e-3
        assert s["coord"][:, 2].min() == 0.0
        # every point in one region (ids 0..K-1) or, for fragments below min_region with no
        # same-label region to join, in none (-1, left out of the loss); the record counts them
        reg = s["region"]
        kept = reg >= 0
        assert reg.min() >= -1 and len(np.unique(reg[kept])) == reg.max() + 1 == meta["n_regions"]
        assert meta["n_small_points"] == int((~kept).sum())
        # pure: one ground-truth label per region among its labelled points
        have = (s["label"] >= 0) & kept
        pairs = np.unique(np.stack([reg[have], s["label"][have]], 1), axis=0)
        assert len(pairs) == len(np.unique(pairs[:, 0]))
        # connected over the same 3D graph the builder used (radius from the point spacing)
        from overseg.dataset import block_graph

        assert meta["graph_radius"] >= 1.0
        idx = np.flatnonzero(kept)
        e = block_graph(s["coord"][idx], k=10, max_radius=meta["graph_radius"])
        e = e[reg[idx][e[:, 0]] == reg[idx][e[:, 1]]]
        m = len(idx)
        ncomp, _ = connected_components(
            sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m, m)), directed=False
        )
        assert ncomp == meta["n_regions"]
    # points kept: all but those of dropped sparse blocks
    assert total == man["counts"]["points"]
    for rec in man.scenes:
        assert rec["n_small_points"] == sum(
            x["n_small_points"] for x in man.samples if x["scene"] == rec["key"]
        )
        assert rec["n_small_points"] < 0.05 * rec["n_points_in_samples"]
    n_scene = sum(len(c.xyz) for _, c in scenes)
    assert 0.9 * n_scene < total <= n_scene


def test_coordinates_round_trip_to_the_scene(built, scenes):
    out, _ = built
    ds = DistillationDataset(out, as_numpy=True)
    toy = scenes[0][1]
    first = next(i for i in range(len(ds)) if ds.samples[i]["source"] == "toy")
    s = ds.read(first)
    world = s["coord"].astype(np.float64) + s["origin"]
    # each point is within float32 rounding of a scene point (UTM offset handled in float64)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(toy.xyz).query(world[:500])
    assert d.max() < 1e-4


def test_manifest_round_trip(built):
    out, man = built
    again = load_manifest(out)
    assert again == man
    assert Manifest.from_json(man.to_json()) == man
    text = (out / "manifest.json").read_text()
    obj = json.loads(text)
    assert obj["format"] == "overseg-distillation" and obj["teacher"]["name"] == "classical"
    assert obj["settings"]["block_size"] == 30.0 and obj["feature_names"] == ["intensity", "height"]
    assert sum(s["n_samples"] for s in obj["shards"]) == obj["counts"]["samples"]
    assert len(obj["content_hash"]) == 64
    with pytest.raises(InputError, match="format"):
        Manifest.from_json('{"format": "other"}')
    with pytest.raises(InputError, match="manifest.json"):
        load_manifest(out / "shards")


def test_dataset_torch_split_and_collate(built):
    torch = pytest.importorskip("torch")
    out, man = built
    full = DistillationDataset(out)
    tr = DistillationDataset(out, split="train", val_fraction=0.3)
    va = DistillationDataset(out, split="val", val_fraction=0.3)
    assert len(tr) + len(va) == len(full)
    keys = lambda d: {(s["scene"], tuple(s["block"])) for s in d.samples}  # noqa: E731
    assert not keys(tr) & keys(va)
    assert all(split_of(s["block_hash"], 0.3) == "val" for s in va.samples)
    # deterministic
    assert keys(DistillationDataset(out, split="val", val_fraction=0.3)) == keys(va)
    s = full[0]
    assert isinstance(s["coord"], torch.Tensor) and s["coord"].dtype == torch.float32
    batch = collate_blocks([full[0], full[1], full[2]])
    n = [len(full[i]["coord"]) for i in range(3)]
    assert batch["coord"].shape == (sum(n), 3)
    assert batch["offset"].tolist() == list(np.cumsum(n))
    assert batch["batch"].tolist() == sum(([i] * k for i, k in enumerate(n)), [])
    nreg = [int(full[i]["region"].max()) + 1 for i in range(3)]
    assert batch["n_regions"].tolist() == nreg
    assert int(batch["region_global"].max()) + 1 == sum(nreg)
    assert batch["origin"].dtype == torch.float64 and batch["origin"].shape == (3, 3)
    loader = torch.utils.data.DataLoader(
        full, batch_size=2, collate_fn=collate_blocks, num_workers=0
    )
    assert sum(len(b["offset"]) for b in loader) == len(full)
    with pytest.raises(IndexError):
        full.read(len(full))


def test_dask_gives_the_same_samples(built, scenes, tmp_path):
    pytest.importorskip("distributed")
    out, man = built
    dman = build_dataset(scenes, tmp_path / "dask", workers=2, **FAST)
    assert not dman.failed
    assert dman.content_hash == man.content_hash
    a, b = _samples(out), _samples(tmp_path / "dask")
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for k in ("coord", "feat", "region", "label", "origin", "bev", "mask2d"):
            assert np.array_equal(x[k], y[k]), k


def test_resume_skips_finished_scenes(scenes, tmp_path, monkeypatch):
    out = tmp_path / "res"
    first = build_dataset(scenes[:1], out, **FAST)
    calls = []
    real = build_mod.process_scene

    def spy(spec, *a, **k):
        calls.append(spec.source)
        return real(spec, *a, **k)

    monkeypatch.setattr(build_mod, "process_scene", spy)
    second = build_dataset(scenes, out, **FAST)
    assert calls == ["urban"]  # the toy scene was finished: skipped
    assert second["counts"]["scenes"] == 2
    assert second.samples[: len(first.samples)] == first.samples
    calls.clear()
    third = build_dataset(scenes, out, **FAST)
    assert calls == [] and third.content_hash == second.content_hash
    # other settings into the same directory: refused unless resume=False
    with pytest.raises(InputError, match="other settings"):
        build_dataset(scenes, out, **dict(FAST, min_region=5))
    fourth = build_dataset(scenes[:1], out, resume=False, **FAST)
    assert fourth["counts"]["scenes"] == 1 and fourth.content_hash == first.content_hash
    assert len(list((out / "shards").glob("*.npz"))) == len(fourth["shards"])


def test_failing_scene_is_reported_and_others_kept(scenes, tmp_path, monkeypatch, caplog):
    real = build_mod._block_samples

    def boom(spec, cloud, settings, teacher):
        if spec.source == "urban":
            raise RuntimeError("simulated failure in one scene")
        return real(spec, cloud, settings, teacher)

    monkeypatch.setattr(build_mod, "_block_samples", boom)
    out = tmp_path / "fail"
    man = build_dataset(scenes, out, **FAST)
    assert [s["source"] for s in man.failed] == ["urban"]
    assert "simulated failure" in man.failed[0]["error"]
    assert man["counts"]["scenes"] == 1 and man["counts"]["samples"] > 0
    assert "simulated failure" in caplog.text
    assert (out / "scenes").glob("*.failed.json")
    # fixed: the failed scene is retried on resume, the finished one is not redone
    monkeypatch.setattr(build_mod, "_block_samples", real)
    man2 = build_dataset(scenes, out, **FAST)
    assert not man2.failed and man2["counts"]["scenes"] == 2
    assert not list((out / "scenes").glob("*.failed.json"))


def test_scene_without_labels_or_wrong_length_is_rejected(tmp_path):
    cloud = toy_scene(0)
    nolab = PointCloud(cloud.xyz, {"intensity": cloud.attributes["intensity"]}, labels=None)
    with pytest.raises(InputError, match="no labels"):
        build_dataset([nolab], tmp_path / "a", **FAST)
    bad = PointCloud(cloud.xyz, {}, labels=None)
    # bypasses the container check
    bad.attributes["classification"] = np.zeros(len(cloud.xyz) - 3, np.uint8)
    with pytest.raises(InputError, match="one label per point"):
        build_dataset([bad], tmp_path / "b", **FAST)
    with pytest.raises(InputError, match="file not found"):
        build_dataset(["/nonexistent/scene.laz"], tmp_path / "c", **FAST)
    with pytest.raises(InputError, match="label_map"):
        build_dataset([cloud], tmp_path / "d", label_map="no-such-map", **FAST)
    with pytest.raises(InputError, match="teacher"):
        build_dataset([cloud], tmp_path / "e", teacher="nope", **FAST)


def test_las_without_the_labels_field_is_rejected(tmp_path, shared_data):
    path = shared_data / "ahn" / "ahn_2386_9702.laz"
    with pytest.raises(InputError, match="no labels"):
        build_dataset([str(path)], tmp_path / "x", labels="no_such_field", progress=False)


def test_label_map_dict_and_las_file(tmp_path, shared_data):
    import laspy
    from overseg.dataset import load_scene_labels

    path = shared_data / "ahn" / "ahn_2386_9702.laz"
    las = laspy.read(path)
    cloud = PointCloud(
        np.stack([las.x, las.y, las.z], 1),
        {"intensity": np.asarray(las.intensity), "classification": np.asarray(las.classification)},
        meta={"format": "laz"},
    )
    auto = load_scene_labels(cloud, "classification", "auto", "ahn")
    raw = np.asarray(las.classification)
    assert (
        np.all(auto[raw == 1] == -1)
        and len(np.unique(auto[raw == 2])) == 1
        and len(np.unique(auto[raw == 6])) == 1
    )
    custom = load_scene_labels(cloud, "classification", {2: 0, 6: 1}, "ahn")
    assert np.array_equal(custom, np.select([raw == 2, raw == 6], [0, 1], -1))
    # straight from the file (overseg.io.read), LAS classification through asprs-default
    man = build_dataset([str(path)], tmp_path / "ahn", progress=False)
    assert not man.failed and man["counts"]["samples"] >= 1
    assert man.samples[0]["source"] == str(path)
    s = DistillationDataset(tmp_path / "ahn", as_numpy=True).read(0)
    assert set(np.unique(s["label"]).tolist()) <= set(np.unique(auto).tolist())
    # regions are numbered from 0; -1 marks the few fragments below min_region that the
    # clean-up could not join (left out of the loss)
    reg = s["region"]
    assert reg.min() >= -1 and (reg >= 0).any() and np.unique(reg[reg >= 0])[0] == 0
    assert (reg == -1).mean() < 0.02
    have = (s["label"] >= 0) & (reg >= 0)
    pairs = np.unique(np.stack([s["region"][have], s["label"][have]], 1), axis=0)
    assert len(pairs) == len(np.unique(pairs[:, 0]))


def _dataset_bad_calls():
    import overseg.dataset as ds
    from overseg.dataset import store, teachers

    edges = np.array([[0, 1], [1, 2]])
    return [
        (lambda: ds.split_of("zz", 0.1), r"block_hash: expected a hex digest"),
        (lambda: ds.split_of("0123abcd", -1), r"val_fraction: expected a finite number >= 0"),
        (lambda: ds.block_hash(3, (0, 0)), r"source: expected a scene key \(str\), got int"),
        (lambda: ds.block_hash("a", (0,)), r"index: expected length 2"),
        (lambda: ds.collate_blocks([{"coord": np.zeros((2, 3))}]), r"batch\[0\]: expected a d"),
        (lambda: ds.collate_blocks(None), r"batch: expected a list of dataset samples"),
        (lambda: ds.load_manifest(None), r"directory: expected a file or folder name"),
        (lambda: ds.load_scene_labels(np.zeros((4, 3)), None, None, "s"), r"cloud: expected an"),
        (lambda: ds.process_scene("scene.las", "out", {}, None), r"spec: expected a SceneSpec"),
        (lambda: ds.build_dataset(3.5, "out"), r"scenes: expected paths or PointClouds, got"),
        (lambda: ds.masks_to_label_image([{"area": 3}], (4, 4)), r"masks\[0\]: .*segmentation"),
        (lambda: ds.masks_to_label_image([], "ab"), r"shape: expected"),
        (lambda: teachers.remove_small_regions(np.zeros(5), 3), r"mask: expected an \(H, W\)"),
        (lambda: teachers.remove_small_regions(np.zeros((5, 5)), 2.5), r"min_area: expected"),
        (lambda: ds.propagate_labels(np.zeros((4, 3)), None, [0, 1]), r"edges: expected shape"),
        (lambda: ds.propagate_labels(edges, [0], [0, -1, 1]), r"region: expected length 3"),
        (lambda: ds.propagate_labels(edges, None, "abc"), r"labels: expected"),
        (lambda: ds.point_density("xy"), r"xy: expected a numeric array of shape \(N, C\)"),
        (lambda: ds.choose_pixel_size(None), r"xy: expected an array, got None"),
        (lambda: ds.auto_fill_radius(None, 0.1), r"density: expected a finite number"),
        (lambda: ds.fill_gaps(np.zeros((4, 4, 3)), np.zeros(5), 2), r"image/occupied: expected"),
        (lambda: ds.fill_gaps(np.zeros((4, 4)), np.zeros((4, 4)), None), r"radius: expected"),
        (lambda: ds.render_block(np.zeros((3, 3)), bounds=(0, 0, 1), pixel_size=0.1),
         r"bounds: expected \(xmin, ymin, xmax, ymax\)"),
        (lambda: store.write_manifest(None, {}), r"directory: expected a file or folder name"),
    ]  # fmt: skip


def test_dataset_functions_name_bad_arguments():
    for call, pattern in _dataset_bad_calls():
        with pytest.raises(InputError, match=pattern):
            call()
