"""Region distillation loss of the paper (§3.2, Eq. 4-7).

For one block with regions S_1..S_J (teacher masks lifted to 3D, id -1 = no region):

    mu_j    = mean_{i in S_j} z_i                                         (Eq. 4)
    L_intra = sum_j mean_{i in S_j} ||z_i - mu_j||^2                      (Eq. 5)
    L_inter = 1 / (J (J - 1)) * sum_{j != k} max(0, m - ||mu_j - mu_k||)  (Eq. 6)
    L       = L_intra + lambda * L_inter                                  (Eq. 7)

The loss is computed per block and averaged over the blocks of a batch. Degenerate cases:
a block with one region has L_inter = 0; a block without any labelled point contributes
nothing and is left out of the batch mean (a batch of only such blocks gives 0, still
connected to the graph so ``backward`` works).

Embeddings are used as given. The encoders of :mod:`overseg.model` L2-normalise their
output (``normalize=True`` in every preset): on the unit sphere the margin m = 0.5 has a
fixed meaning (centroid distances lie in [0, 2]); without it the separation term can be
met by simply scaling all embeddings up while the compactness term is traded against the
scale, so the balance set by lambda would depend on an arbitrary global scale.

Everything is vectorised: region centroids by ``index_add_``, per-block sums by
``index_add_``, pairwise centroid distances by a batched ``torch.cdist`` over blocks padded
to the largest region count. There is no Python loop over regions or blocks.
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

from ..validation import check_nonnegative, check_positive

__all__ = ["DistillationLoss", "distillation_loss"]


def _region_index(region: Tensor, block: Tensor) -> Tuple[Tensor, Tensor, Tensor, int]:
    """Dense ids of the (block, region) pairs of the labelled points.

    Returns (mask of labelled points, dense region id per labelled point, block of each
    dense region, number of dense regions).
    """
    mask = region >= 0
    r = region[mask]
    b = block[mask]
    if r.numel() == 0:
        empty = torch.zeros(0, dtype=torch.long, device=region.device)
        return mask, empty, empty, 0
    span = int(r.max().item()) + 1
    key = b * span + r
    uniq, dense = torch.unique(key, return_inverse=True)
    region_block = torch.div(uniq, span, rounding_mode="floor")
    return mask, dense, region_block, int(uniq.numel())


def distillation_loss(
    z: Tensor,
    region: Tensor,
    block: Optional[Tensor] = None,
    *,
    margin: float = 0.5,
    lam: float = 0.3,
    use_inter: bool = True,
    intra_reduction: str = "sum",
) -> Tuple[Tensor, Dict[str, Tensor]]:
    """Eq. 4-7 per block, averaged over non-empty blocks.

    Parameters
    ----------
    z : (N, d) float tensor
        Embeddings of all points of the batch.
    region : (N,) int64 tensor
        Region id of each point within its block, -1 = ignored.
    block : (N,) int64 tensor, optional
        Block (sample) index of each point, 0..B-1; all zeros when omitted.
    intra_reduction : "sum" | "mean"
        "sum" is Eq. 5 (sum over the regions of a block); "mean" divides it by the block's
        region count J, which keeps the two terms on one scale when blocks hold hundreds
        of regions (an option, not the paper's setting).

    Returns
    -------
    loss : scalar tensor
    parts : dict with "intra", "inter" (batch means, detached) and "blocks" (number of
        non-empty blocks).
    """
    if intra_reduction not in ("sum", "mean"):
        raise ValueError(f"intra_reduction: expected 'sum' or 'mean', got {intra_reduction!r}")
    if z.ndim != 2:
        raise ValueError(f"z: expected shape (N, d), got {tuple(z.shape)}")
    n = z.shape[0]
    if region.shape != (n,):
        raise ValueError(f"region: expected shape ({n},), got {tuple(region.shape)}")
    if z.dtype in (torch.float16, torch.bfloat16):
        z = z.float()
    region = region.to(device=z.device, dtype=torch.long)
    if block is None:
        block = torch.zeros(n, dtype=torch.long, device=z.device)
    else:
        if block.shape != (n,):
            raise ValueError(f"block: expected shape ({n},), got {tuple(block.shape)}")
        block = block.to(device=z.device, dtype=torch.long)

    mask, dense, region_block, n_regions = _region_index(region, block)
    zero = z.sum() * 0.0
    if n_regions == 0:
        return zero, {"intra": zero.detach(), "inter": zero.detach(), "blocks": torch.tensor(0)}

    zl = z[mask]
    d = z.shape[1]
    # Eq. 4: centroids.
    counts = torch.zeros(n_regions, dtype=zl.dtype, device=z.device)
    counts.index_add_(0, dense, torch.ones_like(dense, dtype=zl.dtype))
    sums = torch.zeros(n_regions, d, dtype=zl.dtype, device=z.device)
    sums.index_add_(0, dense, zl)
    mu = sums / counts[:, None]

    # Eq. 5: per-region mean squared distance to the centroid, summed per block.
    sq = ((zl - mu[dense]) ** 2).sum(dim=1)
    per_region = torch.zeros(n_regions, dtype=zl.dtype, device=z.device)
    per_region.index_add_(0, dense, sq)
    per_region = per_region / counts

    # Blocks present among the labelled points, renumbered densely.
    blocks_present, region_bdense = torch.unique(region_block, return_inverse=True)
    n_blocks = int(blocks_present.numel())
    intra = torch.zeros(n_blocks, dtype=zl.dtype, device=z.device)
    intra.index_add_(0, region_bdense, per_region)
    if intra_reduction == "mean":
        intra = intra / torch.bincount(region_bdense, minlength=n_blocks).to(zl.dtype)

    # Eq. 6: hinge on centroid distances, blocks padded to the largest region count.
    if use_inter:
        j_per_block = torch.bincount(region_bdense, minlength=n_blocks)
        jmax = int(j_per_block.max().item())
        # Rank of each region inside its block (regions are sorted by block already,
        # because the dense ids come from sorted (block, region) keys).
        starts = torch.cumsum(j_per_block, 0) - j_per_block
        rank = torch.arange(n_regions, device=z.device) - starts[region_bdense]
        padded = torch.zeros(n_blocks, jmax, d, dtype=zl.dtype, device=z.device)
        padded = padded.index_put((region_bdense, rank), mu)
        valid = torch.zeros(n_blocks, jmax, dtype=torch.bool, device=z.device)
        valid[region_bdense, rank] = True
        dist = torch.cdist(padded, padded, compute_mode="donot_use_mm_for_euclid_dist")
        eye = torch.eye(jmax, dtype=torch.bool, device=z.device)[None]
        pair = valid[:, :, None] & valid[:, None, :] & ~eye
        hinge = torch.clamp(margin - dist, min=0.0)
        hinge = torch.where(pair, hinge, torch.zeros_like(hinge))
        npairs = (j_per_block * (j_per_block - 1)).to(zl.dtype)
        inter_sum = hinge.sum(dim=(1, 2))
        inter = torch.where(
            npairs > 0, inter_sum / npairs.clamp(min=1.0), torch.zeros_like(inter_sum)
        )
    else:
        inter = torch.zeros_like(intra)

    per_block = intra + lam * inter
    loss = per_block.mean()
    parts = {
        "intra": intra.mean().detach(),
        "inter": inter.mean().detach(),
        "blocks": torch.tensor(n_blocks),
    }
    return loss, parts


class DistillationLoss(nn.Module):
    """``L = L_intra + lam * L_inter`` (Eq. 7) per block, averaged over the batch.

    ``forward(z, region, block=None)`` returns the scalar loss; the last components are
    kept in ``self.last_parts`` (detached) for logging.

    Parameters
    ----------
    margin : float
        Margin m of the separation hinge (paper: 0.5).
    lam : float
        Weight of the separation term (paper: 0.3).
    use_inter : bool
        False drops L_inter (the paper's ablation "w/o L_inter").
    intra_reduction : {"sum", "mean"}
        How L_intra combines the regions of a block: "sum" (Eq. 5, default) or "mean".
    """

    def __init__(
        self,
        margin: float = 0.5,
        lam: float = 0.3,
        use_inter: bool = True,
        intra_reduction: str = "sum",
    ):
        super().__init__()
        margin = check_positive(margin, "margin")
        lam = check_nonnegative(lam, "lam")
        self.margin = float(margin)
        self.lam = float(lam)
        self.use_inter = bool(use_inter)
        if intra_reduction not in ("sum", "mean"):
            raise ValueError(f"intra_reduction: expected 'sum' or 'mean', got {intra_reduction!r}")
        self.intra_reduction = intra_reduction
        self.last_parts: Dict[str, Tensor] = {}

    def forward(self, z: Tensor, region: Tensor, block: Optional[Tensor] = None) -> Tensor:
        loss, parts = distillation_loss(
            z,
            region,
            block,
            margin=self.margin,
            lam=self.lam,
            use_inter=self.use_inter,
            intra_reduction=self.intra_reduction,
        )
        self.last_parts = parts
        return loss

    def extra_repr(self) -> str:
        return (
            f"margin={self.margin}, lam={self.lam}, use_inter={self.use_inter}, "
            f"intra={self.intra_reduction}"
        )
