"""2D teachers: overlap resolution, the classical teacher and the SAM adapter on a tiny random
SAM."""

from __future__ import annotations

import pickle
from functools import partial

import numpy as np
import pytest
from overseg.dataset import teachers
from overseg.errors import InputError


def _test_image(h=96, w=80, seed=0):
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 2] = (200, 60, 60)
    img[h // 2 :, : w // 2] = (40, 180, 40)
    img[h // 2 :, w // 2 :] = (50, 50, 220)
    img = (img.astype(int) + rng.integers(0, 12, img.shape)).clip(0, 255).astype(np.uint8)
    img[:5, :5] = 0  # empty pixels
    return img


def _check_label_image(lab, shape):
    assert lab.shape == shape and lab.dtype == np.int32
    assert lab.min() >= -1
    ids = np.unique(lab[lab >= 0])
    assert np.array_equal(ids, np.arange(len(ids)))  # 0..K-1, no gaps


def test_overlap_smallest_area_wins():
    big = np.zeros((10, 10), bool)
    big[:, :] = True
    small = np.zeros((10, 10), bool)
    small[2:4, 2:4] = True
    lab = teachers.masks_to_label_image(
        [{"segmentation": big, "area": 100}, {"segmentation": small, "area": 4}], (10, 10)
    )
    assert lab[0, 0] == 0 and lab[2, 2] == 1 and (lab == 1).sum() == 4
    # order of the input does not matter
    lab2 = teachers.masks_to_label_image(
        [{"segmentation": small, "area": 4}, {"segmentation": big, "area": 100}], (10, 10)
    )
    assert np.array_equal(lab, lab2)
    _check_label_image(lab, (10, 10))


def test_overlap_by_score_and_empty():
    a = np.zeros((6, 6), bool)
    a[:, :4] = True
    b = np.zeros((6, 6), bool)
    b[:, 2:] = True
    recs = [
        {"segmentation": a, "predicted_iou": 0.9, "stability_score": 0.9},
        {"segmentation": b, "predicted_iou": 0.95, "stability_score": 0.95},
    ]
    lab = teachers.masks_to_label_image(recs, (6, 6), overlap="score")
    assert (
        np.all(lab[:, 2:] == lab[0, 5])
        and np.all(lab[:, :2] == lab[0, 0])
        and lab[0, 0] != lab[0, 5]
    )
    assert np.all(teachers.masks_to_label_image([], (3, 4)) == -1)
    with pytest.raises(InputError, match="overlap"):
        teachers.masks_to_label_image(recs, (6, 6), overlap="largest")
    with pytest.raises(InputError, match="masks\\[0\\]"):
        teachers.masks_to_label_image([np.zeros((2, 2), bool)], (6, 6))


def test_remove_small_regions():
    m = np.zeros((20, 20), bool)
    m[2:12, 2:12] = True
    m[5, 5] = False  # 1-pixel hole
    m[17, 17] = True  # 1-pixel island
    out = teachers.remove_small_regions(m, 4)
    assert out[5, 5] and not out[17, 17] and out[2:12, 2:12].all()
    assert np.array_equal(teachers.remove_small_regions(m, 0), m)


def test_classical_teacher_valid_and_deterministic():
    img = _test_image()
    t = teachers.ClassicalMaskGenerator(segment_area=200)
    lab = t.generate(img)
    _check_label_image(lab, img.shape[:2])
    assert np.all(lab[:5, :5] == -1)  # empty pixels have no mask
    assert (lab >= 0).sum() == img.shape[0] * img.shape[1] - 25
    assert lab.max() + 1 >= 3
    assert np.array_equal(lab, t.generate(img))
    # each colour block is its own set of segments (no mask straddles a sharp colour edge)
    top = set(np.unique(lab[10:40, 10:70]).tolist())
    left = set(np.unique(lab[60:90, 5:35]).tolist())
    assert not (top & left)
    assert isinstance(pickle.loads(pickle.dumps(t)), teachers.ClassicalMaskGenerator)
    # resolution independent default: a number of segments per (occupied share of the) image
    assert teachers.ClassicalMaskGenerator(segments_per_image=20).generate(img).max() + 1 == 20
    assert (
        teachers.ClassicalMaskGenerator(segments_per_image=20, compactness=1.0).generate(img).max()
        + 1
        == 20
    )
    with pytest.raises(InputError, match="image"):
        t.generate(img[..., 0])
    with pytest.raises(InputError, match="image"):
        t.generate(img.astype(np.float32))


def test_get_teacher():
    assert isinstance(teachers.get_teacher("classical"), teachers.ClassicalMaskGenerator)
    assert teachers.get_teacher("classical", segment_area=50).segment_area == 50
    t = teachers.ClassicalMaskGenerator()
    assert teachers.get_teacher(t) is t
    with pytest.raises(InputError, match="teacher"):
        teachers.get_teacher("unet")
    with pytest.raises(InputError, match="checkpoint"):
        teachers.get_teacher("sam")
    with pytest.raises(InputError, match="not found"):
        teachers.get_teacher("sam", checkpoint="/nonexistent/sam_vit_h.pth")
    with pytest.raises(InputError, match="model_type"):
        teachers.SamMaskGenerator(model=object(), model_type="vit_x")
    with pytest.raises(InputError, match="unknown options"):
        teachers.SamMaskGenerator(model=object(), points_per_sid=4)


def _tiny_sam(seed=0, img_size=64):
    """A randomly initialised SAM built from segment_anything's own modules (tiny sizes)."""
    torch = pytest.importorskip("torch", reason="torch not importable")
    try:
        from segment_anything.modeling import (
            ImageEncoderViT,
            MaskDecoder,
            PromptEncoder,
            Sam,
            TwoWayTransformer,
        )
    except ImportError as exc:  # segment_anything needs torchvision
        pytest.skip(f"segment_anything/torchvision cannot be imported: {exc}")
    torch.manual_seed(seed)
    d, patch = 32, 16
    emb = img_size // patch
    enc = ImageEncoderViT(
        img_size=img_size,
        patch_size=patch,
        in_chans=3,
        embed_dim=32,
        depth=2,
        num_heads=2,
        mlp_ratio=2.0,
        out_chans=d,
        qkv_bias=True,
        norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
        use_rel_pos=True,
        window_size=2,
        global_attn_indexes=(1,),
    )
    pe = PromptEncoder(
        embed_dim=d,
        image_embedding_size=(emb, emb),
        input_image_size=(img_size, img_size),
        mask_in_chans=4,
    )
    dec = MaskDecoder(
        num_multimask_outputs=3,
        transformer=TwoWayTransformer(depth=1, embedding_dim=d, mlp_dim=64, num_heads=2),
        transformer_dim=d,
        iou_head_depth=2,
        iou_head_hidden_dim=32,
    )
    return Sam(
        enc, pe, dec, pixel_mean=[123.675, 116.28, 103.53], pixel_std=[58.395, 57.12, 57.375]
    ).eval()


SAM_TEST_OPTIONS = dict(
    points_per_side=4, pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=0.9
)


def test_sam_adapter_on_tiny_random_sam():
    sam = _tiny_sam()
    t = teachers.SamMaskGenerator(model=sam, device="cpu", **SAM_TEST_OPTIONS)
    assert isinstance(t, teachers.MaskGenerator)
    img = _test_image(120, 100)
    records = t.masks(img)
    lab = t.generate(img)
    _check_label_image(lab, img.shape[:2])
    assert np.array_equal(lab, teachers.masks_to_label_image(records, img.shape[:2]))
    if records:
        assert (lab >= 0).any()
    assert np.array_equal(lab, t.generate(img))  # deterministic
    cfg = t.config()
    assert cfg["name"] == "sam" and cfg["options"]["points_per_side"] == 4
    # small-region removal through the adapter
    t2 = teachers.SamMaskGenerator(
        model=sam, device="cpu", min_mask_region_area=50, **SAM_TEST_OPTIONS
    )
    _check_label_image(t2.generate(img), img.shape[:2])


def test_sam_adapter_from_checkpoint(tmp_path, monkeypatch):
    """A user checkpoint goes through sam_model_registry[model_type] + load_state_dict.

    The registry entry is pointed at the tiny architecture so that the test stays fast;
    the loading code is the same as for a real vit_h/vit_l/vit_b checkpoint.
    """
    torch = pytest.importorskip("torch", reason="torch not importable")
    ref = _tiny_sam(seed=3)
    import segment_anything

    monkeypatch.setitem(
        segment_anything.sam_model_registry, "vit_b", lambda checkpoint=None: _tiny_sam(seed=99)
    )
    ckpt = tmp_path / "sam_tiny.pth"
    torch.save(ref.state_dict(), ckpt)
    t = teachers.SamMaskGenerator(
        checkpoint=ckpt, model_type="vit_b", device="cpu", **SAM_TEST_OPTIONS
    )
    t = pickle.loads(pickle.dumps(t))  # picklable: the model is rebuilt from the checkpoint
    assert t._model is None
    img = _test_image(64, 64)
    lab = t.generate(img)
    _check_label_image(lab, (64, 64))
    for name, p in t._model.state_dict().items():
        assert torch.equal(p, ref.state_dict()[name]), name
    assert np.array_equal(
        lab, teachers.SamMaskGenerator(model=ref, device="cpu", **SAM_TEST_OPTIONS).generate(img)
    )


@pytest.mark.slow
def test_sam_adapter_real_vit_b_architecture(tmp_path):
    """The real vit_b architecture from sam_model_registry, random weights saved as a checkpoint."""
    torch = pytest.importorskip("torch", reason="torch not importable")
    try:
        from segment_anything import sam_model_registry
    except ImportError as exc:
        pytest.skip(f"segment_anything/torchvision cannot be imported: {exc}")
    torch.manual_seed(0)
    ckpt = tmp_path / "sam_vit_b_random.pth"
    torch.save(sam_model_registry["vit_b"](checkpoint=None).state_dict(), ckpt)
    t = teachers.SamMaskGenerator(
        checkpoint=ckpt,
        model_type="vit_b",
        device="cpu",
        points_per_side=2,
        pred_iou_thresh=0.0,
        stability_score_thresh=0.0,
    )
    _check_label_image(t.generate(_test_image(64, 64)), (64, 64))


def test_sam2_path_wiring(tmp_path, monkeypatch):
    """The SAM 2 branch (used when the sam2 package is installed), against stand-in modules
    with SAM 2's entry points: build_sam2(config, checkpoint, device=...) and
    SAM2AutomaticMaskGenerator(model, **options).generate(image) -> list of mask records."""
    import sys
    import types

    torch = pytest.importorskip("torch", reason="torch not importable")
    calls = {}

    def build_sam2(config, checkpoint, device="cuda"):
        calls["build"] = (config, checkpoint, device)
        return torch.nn.Linear(1, 1)

    class Gen:
        def __init__(self, model, **kw):
            calls["options"] = kw

        def generate(self, image):
            seg = np.zeros(image.shape[:2], bool)
            seg[:10] = True
            return [
                {
                    "segmentation": seg,
                    "area": int(seg.sum()),
                    "predicted_iou": 0.9,
                    "stability_score": 0.95,
                }
            ]

    pkg = types.ModuleType("sam2")
    bs = types.ModuleType("sam2.build_sam")
    bs.build_sam2 = build_sam2
    amg = types.ModuleType("sam2.automatic_mask_generator")
    amg.SAM2AutomaticMaskGenerator = Gen
    for name, mod in (
        ("sam2", pkg),
        ("sam2.build_sam", bs),
        ("sam2.automatic_mask_generator", amg),
    ):
        monkeypatch.setitem(sys.modules, name, mod)
    ckpt = tmp_path / "sam2.1_hiera_large.pt"
    ckpt.write_bytes(b"x")
    t = teachers.SamMaskGenerator(
        ckpt, model_type="sam2.1_hiera_l", device="cpu", points_per_side=8
    )
    lab = t.generate(_test_image(40, 30))
    assert calls["build"] == ("configs/sam2.1/sam2.1_hiera_l.yaml", str(ckpt), "cpu")
    assert (
        calls["options"]["points_per_side"] == 8
        and calls["options"]["output_mode"] == "binary_mask"
    )
    assert np.all(lab[:10] == 0) and np.all(lab[10:] == -1)
    assert t.config()["backend"] == "sam2"
    monkeypatch.delitem(sys.modules, "sam2.build_sam")
    monkeypatch.setitem(sys.modules, "sam2.build_sam", None)  # import fails -> clear message
    with pytest.raises(ImportError, match="sam2"):
        teachers.SamMaskGenerator(ckpt, model_type="sam2_hiera_l")
