"""DistillationLoss (Eq. 4-7) against a slow per-region loop, gradients, degenerate cases."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from overseg.model import DistillationLoss, distillation_loss


def loop_reference(z, region, block, margin=0.5, lam=0.3, use_inter=True):
    """Eq. 4-7 written out with Python loops (per block, then mean over non-empty blocks)."""
    z = z.detach().double()
    per_block = []
    intras, inters = [], []
    for b in sorted(set(block.tolist())):
        ids = sorted(
            {int(r) for r, bb in zip(region.tolist(), block.tolist()) if bb == b and r >= 0}
        )
        if not ids:
            continue
        mus = []
        intra = 0.0
        for j in ids:
            m = (block == b) & (region == j)
            zj = z[m]
            mu = zj.mean(0)
            mus.append(mu)
            intra += float(((zj - mu) ** 2).sum(1).mean())
        inter = 0.0
        jj = len(ids)
        if jj > 1 and use_inter:
            for a, c in itertools.permutations(range(jj), 2):
                inter += max(0.0, margin - float(torch.linalg.norm(mus[a] - mus[c])))
            inter /= jj * (jj - 1)
        per_block.append(intra + lam * inter)
        intras.append(intra)
        inters.append(inter)
    if not per_block:
        return 0.0, 0.0, 0.0
    return float(np.mean(per_block)), float(np.mean(intras)), float(np.mean(inters))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("use_inter", [True, False])
def test_matches_loop_reference(seed, use_inter):
    g = torch.Generator().manual_seed(seed)
    n, d = 300, 8
    z = torch.randn(n, d, generator=g) * 0.3
    region = torch.randint(-1, 12, (n,), generator=g)
    block = torch.randint(0, 4, (n,), generator=g)
    loss_fn = DistillationLoss(margin=0.5, lam=0.3, use_inter=use_inter)
    got = loss_fn(z, region, block)
    ref, ref_intra, ref_inter = loop_reference(z, region, block, use_inter=use_inter)
    assert got.item() == pytest.approx(ref, rel=1e-5, abs=1e-6)
    assert loss_fn.last_parts["intra"].item() == pytest.approx(ref_intra, rel=1e-5, abs=1e-6)
    assert loss_fn.last_parts["inter"].item() == pytest.approx(ref_inter, rel=1e-5, abs=1e-6)


def test_non_contiguous_region_ids_and_margin_lambda():
    g = torch.Generator().manual_seed(7)
    z = torch.randn(120, 5, generator=g)
    region = torch.randint(0, 4, (120,), generator=g) * 17 + 3  # sparse ids
    block = torch.zeros(120, dtype=torch.long)
    block[60:] = 5  # block ids need not be contiguous either
    got, _ = distillation_loss(z, region, block, margin=2.0, lam=1.5)
    ref, _, _ = loop_reference(z, region, block, margin=2.0, lam=1.5)
    assert got.item() == pytest.approx(ref, rel=1e-5)


def test_gradcheck_float64():
    g = torch.Generator().manual_seed(3)
    z = torch.randn(40, 3, dtype=torch.float64, generator=g, requires_grad=True)
    region = torch.randint(-1, 5, (40,), generator=g)
    block = torch.randint(0, 2, (40,), generator=g)
    # margin large enough that every hinge is active (gradient through the distances)
    assert torch.autograd.gradcheck(
        lambda x: distillation_loss(x, region, block, margin=10.0)[0], (z,)
    )
    # and a margin where some hinges are inactive
    assert torch.autograd.gradcheck(
        lambda x: distillation_loss(x, region, block, margin=1.0)[0], (z,)
    )


def test_one_region_has_no_inter_term():
    z = torch.randn(30, 4)
    region = torch.zeros(30, dtype=torch.long)
    loss, parts = distillation_loss(z, region)
    intra = ((z - z.mean(0)) ** 2).sum(1).mean()
    assert parts["inter"].item() == 0.0
    assert loss.item() == pytest.approx(intra.item(), rel=1e-5)


def test_empty_block_excluded_from_mean():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(50, 4, generator=g)
    region = torch.randint(0, 5, (50,), generator=g)
    block = torch.zeros(50, dtype=torch.long)
    alone, _ = distillation_loss(z[:25], region[:25])
    region2 = region.clone()
    region2[25:] = -1  # second block has no labelled point
    block[25:] = 1
    both, parts = distillation_loss(z, region2, block)
    assert both.item() == pytest.approx(alone.item(), rel=1e-6)
    assert int(parts["blocks"]) == 1


def test_all_ignored_gives_zero_with_graph():
    z = torch.randn(10, 4, requires_grad=True)
    loss, parts = distillation_loss(z, torch.full((10,), -1))
    assert loss.item() == 0.0 and int(parts["blocks"]) == 0
    loss.backward()
    assert torch.all(z.grad == 0)
    empty = torch.zeros(0, 4, requires_grad=True)
    assert distillation_loss(empty, torch.zeros(0, dtype=torch.long))[0].item() == 0.0


def test_perfect_clusters_give_zero_and_collapse_gives_lambda_margin():
    centres = torch.eye(4) * 2.0
    region = torch.arange(4).repeat_interleave(10)
    z = centres[region]
    assert distillation_loss(z, region)[0].item() == pytest.approx(0.0, abs=1e-7)
    collapsed = torch.ones(40, 4)
    assert distillation_loss(collapsed, region, margin=0.5, lam=0.3)[0].item() == pytest.approx(
        0.15, rel=1e-6
    )


def test_half_precision_input_is_computed_in_float32():
    z = torch.randn(64, 8).to(torch.bfloat16)
    region = torch.arange(64) % 4
    loss, _ = distillation_loss(z, region)
    assert loss.dtype == torch.float32


def test_bad_arguments():
    with pytest.raises(ValueError, match="margin"):
        DistillationLoss(margin=0)
    with pytest.raises(ValueError, match="lam"):
        DistillationLoss(lam=-1)
    with pytest.raises(ValueError, match="region"):
        distillation_loss(torch.zeros(5, 2), torch.zeros(4, dtype=torch.long))
    with pytest.raises(ValueError, match="z"):
        distillation_loss(torch.zeros(5), torch.zeros(5, dtype=torch.long))


def test_mean_intra_reduction_divides_by_region_count():
    g = torch.Generator().manual_seed(5)
    z = torch.randn(200, 6, generator=g)
    region = torch.randint(0, 7, (200,), generator=g)
    block = (torch.arange(200) >= 100).long()
    _, ps = distillation_loss(z, region, block, intra_reduction="sum")
    _, pm = distillation_loss(z, region, block, intra_reduction="mean")
    js = [len(set(region[block == b].tolist())) for b in (0, 1)]
    ref = []
    for b in (0, 1):
        _, p1 = distillation_loss(z[block == b], region[block == b])
        ref.append(p1["intra"].item() / js[b])
    assert pm["intra"].item() == pytest.approx(float(np.mean(ref)), rel=1e-5)
    assert pm["inter"].item() == pytest.approx(ps["inter"].item(), rel=1e-6)
    with pytest.raises(ValueError, match="intra_reduction"):
        DistillationLoss(intra_reduction="max")
