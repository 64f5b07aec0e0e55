"""The learned boundary's training data: the teacher-region target next to the class-change
target, point_attributes' columns as the models' inputs, the per-scene resumable cache."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("torch")

from overseg.errors import InputError  # noqa: E402
from overseg.model.boundary import load_models  # noqa: E402
from overseg.train import boundary as tb  # noqa: E402

SYN = (("urban", 8000, 11), ("street", 8000, 12))


def _cfg(epochs=3, target="class"):
    return tb.BoundaryTrainConfig(epochs=epochs, batch_size=512, hidden=(8,), threads=1,
                                  target=target)  # fmt: skip


@pytest.fixture(scope="module")
def scene():
    sc, attrs, names = tb.load_scene(("urban", 8000, 21), threads=1)
    reg = tb.teacher_regions(sc, threads=1)
    return sc, attrs, names, reg


def test_majority_ties_and_unlabeled():
    inv = np.array([0, 0, 0, 1, 1, 2, 2, 3])
    val = np.array([5, 2, 5, 7, 3, -1, -1, 0])
    assert tb.majority(inv, val, 5).tolist() == [5, 3, -1, 0, -1]
    assert tb.majority(inv, np.full(8, -1), 4).tolist() == [-1] * 4


def test_load_scene_reads_point_attributes(scene):
    sc, attrs, names, _ = scene
    assert names[:4] == ("intensity", "red", "green", "blue") and "return_ratio" in names
    assert attrs.shape == (sc.n_points, len(names)) and np.isfinite(attrs).all()
    sg = tb.scene_graph(sc, threads=1, attributes=attrs, attribute_names=names)
    assert sg.present == ("intensity", "rgb", "returns")
    plain = tb.scene_graph(sc, threads=1)  # the scene's own intensity / RGB only
    assert plain.present == ("intensity", "rgb")
    # the descriptors (geometric mode's inputs) do not depend on the models' attributes
    assert np.array_equal(sg.graph.descriptors, plain.graph.descriptors)


def test_region_target(scene):
    sc, attrs, names, reg = scene
    assert reg.region.shape == (sc.n_points,) and reg.n_regions > 5
    sg = tb.scene_graph(sc, threads=1, attributes=attrs, attribute_names=names, regions=reg)
    e = np.asarray(sg.graph.edges)
    vreg = tb.majority(np.asarray(sg.graph.inverse), reg.region, sg.graph.n_voxels)
    vblk = tb.majority(np.asarray(sg.graph.inverse), reg.block, sg.graph.n_voxels)
    assert np.array_equal(sg.y_region > 0, vreg[e[:, 0]] != vreg[e[:, 1]])
    # block seams and voxels without a region are left out
    assert not sg.valid_region[vblk[e[:, 0]] != vblk[e[:, 1]]].any()
    assert not sg.valid_region[vreg[e[:, 0]] < 0].any()
    # teacher regions are split by class: a class change is a region change (per point; per
    # voxel majority nearly always)
    both = sg.valid & sg.valid_region & (sg.y > 0)
    assert both.any() and (sg.y_region[both] > 0).mean() > 0.9
    # and they cut more than the classes do
    assert sg.y_region[sg.valid_region].mean() > sg.y[sg.valid].mean()


def test_train_region_target_and_cache(tmp_path, monkeypatch):
    run = str(tmp_path / "r")
    prior = tb.train_boundary(run, _cfg(3, "region"), files=(), synthetic=SYN, log=str)
    assert prior.meta["target"] == "refined teacher region change"
    assert os.path.exists(os.path.join(run, "prior_region.npz"))
    assert os.path.exists(os.path.join(run, "checkpoint_region.pt"))
    assert not os.path.exists(os.path.join(run, "prior.npz"))
    # the class target and the embedding reuse the prepared scenes: no scene is loaded again
    monkeypatch.setattr(tb, "load_scene", lambda *a, **k: pytest.fail("scene prepared twice"))
    cls = tb.train_boundary(run, _cfg(3, "class"), files=(), synthetic=SYN, log=str)
    assert cls.meta["target"] == "ground-truth class change"
    assert cls.meta["n_edges"] != prior.meta["n_edges"]
    emb = tb.train_embedding(run, _cfg(2, "region"), files=(), synthetic=SYN, log=str)
    assert load_models(os.path.join(run, "embedding_region.npz"))[1].dim == emb.dim


def test_embedding_split_run_equals_one_run(tmp_path):
    one = tb.train_embedding(str(tmp_path / "a"), _cfg(2), files=(), synthetic=SYN, log=str)
    d = str(tmp_path / "b")
    tb.train_embedding(d, _cfg(2), files=(), synthetic=SYN, stop_epoch=1, log=str)
    two = tb.train_embedding(d, _cfg(2), files=(), synthetic=SYN, log=str)
    for a, b in zip(one.weights + one.biases, two.weights + two.biases):
        assert np.array_equal(a, b)


def test_bad_target(tmp_path):
    with pytest.raises(InputError, match="target"):
        tb.train_boundary(str(tmp_path), _cfg(1, "edges"), files=(), synthetic=SYN[:1], log=str)
