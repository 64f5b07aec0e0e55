"""Layers and backbones of overseg.model: sparse conv against dense conv3d, patch attention
against plain attention, forward/backward of every backbone and preset checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from overseg.model import PRESETS, build_model
from overseg.model.encoder import PatchAttention
from overseg.model.point_conv import KPConv, kernel_points
from overseg.model.sparse_conv import DownConv, SubMConv3d, UpConv, submconv
from overseg.model.structure import SparseLevel, prepare_blocks


def random_level(rng, n_cells=60, side=6, n_blocks=2):
    coords, batch = [], []
    for b in range(n_blocks):
        cells = rng.choice(side**3, size=n_cells, replace=False)
        c = np.stack(np.unravel_index(cells, (side, side, side)), axis=1)
        coords.append(c)
        batch.append(np.full(n_cells, b))
    return SparseLevel(np.concatenate(coords), np.concatenate(batch), n_blocks, torch.device("cpu"))


def test_submconv_matches_dense_conv3d(rng):
    side = 6
    level = random_level(rng, side=side)
    conv = SubMConv3d(3, 5)
    x = torch.randn(len(level), 3)
    y = conv(x, level)
    for b in range(2):
        m = level.batch_np == b
        c = level.coords_np[m]
        dense = torch.zeros(1, 3, side, side, side)
        dense[0, :, c[:, 0], c[:, 1], c[:, 2]] = x[torch.from_numpy(m)].t()
        w = conv.weight.detach().reshape(3, 3, 3, 3, 5).permute(4, 3, 0, 1, 2)
        ref = F.conv3d(dense, w, conv.bias.detach(), padding=1)[0, :, c[:, 0], c[:, 1], c[:, 2]].t()
        torch.testing.assert_close(y[torch.from_numpy(m)].detach(), ref, rtol=1e-5, atol=1e-5)


def test_submconv_gradcheck(rng):
    level = random_level(rng, n_cells=25, side=4)
    x = torch.randn(len(level), 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(27, 2, 3, dtype=torch.float64, requires_grad=True)
    km = level.kernel_map()
    assert torch.autograd.gradcheck(lambda a, b: submconv(a, b, km), (x, w))


def test_submconv_native_inference_equals_gather_gemm(rng):
    """Inference (no autograd, float32) takes the native pair kernel; training the
    gather-GEMM autograd function. Both give the same convolution."""
    from overseg.model.sparse_conv import _SubMConvFn

    level = random_level(rng, n_cells=150, side=7)
    km = level.kernel_map()
    for cin, cout in ((5, 16), (16, 16), (32, 64), (3, 7)):
        x = torch.randn(len(level), cin)
        w = torch.randn(27, cin, cout)
        ref = _SubMConvFn.apply(x.double(), w.double(), km)
        with torch.inference_mode():
            got = submconv(x, w, km)
        with torch.no_grad():
            got2 = submconv(x, w, km)
        scale = float(ref.abs().max())  # float32 sums of up to 27 * cin terms
        torch.testing.assert_close(got.double(), ref, rtol=0, atol=2e-6 * scale)
        torch.testing.assert_close(got2, got, rtol=0, atol=0)


def test_submconv_training_gradients_flow(rng):
    level = random_level(rng, n_cells=80, side=6)
    conv = SubMConv3d(4, 6)
    x = torch.randn(len(level), 4, requires_grad=True)
    y = conv(x, level)
    assert y.requires_grad
    y.square().sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0
    with torch.no_grad():
        y_eval = conv(x, level)  # native path
    torch.testing.assert_close(y_eval, y.detach(), rtol=1e-5, atol=1e-5)


def test_down_up_conv_shapes_and_parents(rng):
    level = random_level(rng, side=8, n_cells=100)
    x = torch.randn(len(level), 4, requires_grad=True)
    y, coarse = DownConv(4, 6)(x, level)
    assert y.shape == (len(coarse), 6)
    assert np.all(coarse.batch_np[level.down()[0].numpy()] == level.batch_np)
    assert np.all(coarse.coords_np[level.down()[0].numpy()] == level.coords_np // 2)
    z = UpConv(6, 4)(y, level)
    assert z.shape == x.shape
    z.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_patch_attention_equals_full_attention_in_one_patch(rng):
    level = random_level(rng, n_cells=40, n_blocks=1)
    attn = PatchAttention(8, 2, patch_size=64)
    x = torch.randn(len(level), 8)
    got = attn(x, level, "hilbert")
    qkv = attn.qkv(x).view(len(x), 3, 2, 4).permute(1, 2, 0, 3)
    w = torch.softmax(qkv[0] @ qkv[1].transpose(1, 2) / 2.0, dim=-1)
    ref = attn.proj((w @ qkv[2]).transpose(0, 1).reshape(len(x), 8))
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("n_cells, patch", [(150, 16), (150, 50), (40, 64), (96, 32)])
def test_patch_attention_sorted_path_equals_padded_path(rng, n_cells, patch):
    """One block (inference): unmasked full patches + the short last patch equal the
    padded, masked patches; gradients flow through the sorted path too."""
    level = random_level(rng, n_cells=n_cells, side=8, n_blocks=1)
    assert level.sorted_patches("z", patch) is not None
    assert random_level(rng, n_cells=30, side=8, n_blocks=3).sorted_patches("z", 16) is None
    attn = PatchAttention(8, 2, patch_size=patch)
    x = torch.randn(len(level), 8, requires_grad=True)
    for order in ("z", "hilbert-trans"):
        got = attn(x, level, order)
        plain = SparseLevel(level.coords_np, level.batch_np, 1, torch.device("cpu"))
        plain.sorted_patches = lambda *a: None  # force the padded, masked path
        ref = attn(x, plain, order)
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
        (g1,) = torch.autograd.grad(got.square().sum(), x)
        (g2,) = torch.autograd.grad(ref.square().sum(), x)
        torch.testing.assert_close(g1, g2, rtol=1e-4, atol=1e-5)


def test_patches_never_span_blocks_and_cover_every_voxel(rng):
    level = random_level(rng, n_cells=70, n_blocks=3)
    for order in ("z", "z-trans", "hilbert", "hilbert-trans"):
        idx, mask, where = level.patches(order, 16)
        v = len(level)
        flat = idx.reshape(-1).numpy()
        assert sorted(flat[flat < v].tolist()) == list(range(v))
        assert np.all(flat[where.numpy()] == np.arange(v))
        for row, mrow in zip(idx.numpy(), mask.numpy()):
            assert len(set(level.batch_np[row[mrow]].tolist())) == 1


def test_kpconv_kernel_points_and_locality(rng):
    kp = kernel_points(15)
    assert kp.shape == (15, 3) and torch.all(kp.norm(dim=1) <= 0.66 + 1e-6)
    pts = rng.uniform(0, 4, (200, 3))
    batch = prepare_blocks([pts], voxel_size=0.5)
    conv = KPConv(4, 6, k=8)
    y = conv(batch.feat, batch.level, radius=1.25)
    assert y.shape == (len(batch.level), 6) and torch.isfinite(y).all()


def _blocks(rng, n_blocks=2, n=1500):
    out = []
    for _ in range(n_blocks):
        xyz = np.c_[rng.uniform(0, 12, (n, 2)), rng.uniform(0, 2, (n, 1))]
        region = (xyz[:, 0] // 4).astype(np.int64) * 3 + (xyz[:, 1] // 4).astype(np.int64)
        out.append((xyz.astype(np.float32), region))
    return out


@pytest.mark.parametrize("backbone", ["ptv3", "sparseconv", "kpconv"])
def test_backbone_forward_backward(backbone, rng):
    torch.manual_seed(0)
    model = build_model(backbone, "tiny", voxel_size=0.4)
    blocks = _blocks(rng)
    batch = model.prepare([b[0] for b in blocks])
    z = model.point_embeddings(batch)
    assert z.shape == (sum(len(b[0]) for b in blocks), model.out_dim)
    torch.testing.assert_close(z.norm(dim=1), torch.ones(len(z)), rtol=1e-4, atol=1e-4)
    loss = (z[:10] - z[10:20]).pow(2).sum()
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None for g in grads), "every parameter is used"
    assert any(g.abs().sum() > 0 for g in grads)


@pytest.mark.parametrize("backbone", ["ptv3", "sparseconv", "kpconv"])
def test_blocks_do_not_interact(backbone, rng):
    """A block's embeddings do not depend on the other blocks of the batch (eval mode)."""
    torch.manual_seed(0)
    model = build_model(backbone, "tiny", voxel_size=0.4).eval()
    blocks = _blocks(rng, n_blocks=2, n=800)
    with torch.no_grad():
        both = model.point_embeddings(model.prepare([b[0] for b in blocks]))
        one = model.point_embeddings(model.prepare([blocks[0][0]]))
    torch.testing.assert_close(both[: len(blocks[0][0])], one, rtol=1e-4, atol=1e-4)


def test_tiny_presets_are_small_and_base_is_paper_sized():
    for backbone in PRESETS:
        n = sum(p.numel() for p in build_model(backbone, "tiny").parameters())
        assert 20_000 < n < 1_500_000, (backbone, n)
    assert PRESETS["ptv3"]["base"]["out_dim"] == 384
    base = build_model("ptv3", "base")
    assert sum(p.numel() for p in base.parameters()) > 10_000_000


def test_build_model_validates():
    with pytest.raises(ValueError, match="backbone"):
        build_model("pointnet")
    with pytest.raises(ValueError, match="preset"):
        build_model("ptv3", "huge")
    with pytest.raises(ValueError, match="in_channels"):
        build_model("ptv3", "tiny", in_channels=7)
    with pytest.raises(ValueError, match="n_feat"):
        build_model("ptv3", "tiny", recipe=("offset", "feat"))
    m = build_model(
        "ptv3", "tiny", in_channels=6, recipe=("offset", "height", "feat"), n_feat=1, out_dim=16
    )
    assert m.config["in_channels"] == 6 and m.out_dim == 16
    with pytest.raises(ValueError, match="unknown architecture option"):
        build_model("ptv3", "tiny", kernel=5)


def test_feature_recipe_channels(rng):
    xyz = rng.uniform(0, 5, (300, 3))
    feat = rng.uniform(0, 1, (300, 2)).astype(np.float32)
    b = prepare_blocks([xyz], [feat], voxel_size=0.5, recipe=("offset", "height", "feat"))
    assert b.feat.shape == (len(b.level), 4 + 1 + 2)
    off = b.feat[:, :3]
    assert torch.all(off.abs() <= 0.5 + 1e-5)
    assert torch.all(b.feat[:, 3] == 1)
    assert b.point_voxel.shape == (300,) and int(b.point_voxel.max()) == len(b.level) - 1
