"""PointTransformerV3-style encoder in plain PyTorch (CPU first; no spconv, flash-attn or
torch_scatter).

Following Wu et al., "Point Transformer V3: Simpler, Faster, Stronger" (CVPR 2024):

- the input is grid-sampled (``ops.voxelize``, done by :func:`structure.prepare_blocks`);
- voxels are *serialized* along space-filling curves (``ops.serialize``: z, z-trans,
  hilbert, hilbert-trans); each attention block uses one of the orders, and the order list
  is shuffled per stage during training (PTv3's "shuffle orders");
- attention is computed inside patches of consecutive voxels along the curve
  (``F.scaled_dot_product_attention`` on padded patches with a key mask; patches never span
  two blocks), cost O(V * P * C) per block;
- conditional positional encoding (xCPE): a submanifold 3x3x3 sparse convolution on the
  27-neighbour map (``ops.kernel_map``) + linear + LayerNorm, added residually before each
  attention;
- serialized pooling: stride-2 grid pooling (``ops.downsample_map``), linear projection then
  max over the children; unpooling: linear of the parent feature gathered to each child plus
  a linear of the skip feature (U-Net);
- head: LayerNorm + linear to ``out_dim`` (paper: 384), L2-normalised (see loss.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import List

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .sparse_conv import SubMConv3d
from .structure import BlockBatch, SparseLevel

__all__ = ["PTv3Encoder", "ORDERS", "PatchAttention", "PTv3Block"]

ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")


class PatchAttention(nn.Module):
    """Multi-head self-attention inside serialized patches."""

    def __init__(self, channels: int, heads: int, patch_size: int):
        super().__init__()
        if channels % heads:
            raise ValueError(f"channels ({channels}) must be divisible by heads ({heads})")
        self.heads = heads
        self.patch_size = int(patch_size)
        self.qkv = nn.Linear(channels, 3 * channels)
        self.proj = nn.Linear(channels, channels)

    def forward(self, x: Tensor, level: SparseLevel, order: str) -> Tensor:
        v, c = x.shape
        if v == 0:
            return self.proj(x)
        fast = level.sorted_patches(order, self.patch_size)
        if fast is not None:
            return self._forward_sorted(x, *fast)
        idx, mask, where = level.patches(order, self.patch_size)
        n_p, p = idx.shape
        h = self.heads
        qkv = self.qkv(x)
        qkv = torch.cat([qkv, qkv.new_zeros(1, 3 * c)], dim=0)[idx]  # (n_p, P, 3C)
        qkv = qkv.view(n_p, p, 3, h, c // h).permute(2, 0, 3, 1, 4)  # (3, n_p, H, P, Ch)
        q, k, vv = qkv[0], qkv[1], qkv[2]
        attn_mask = mask[:, None, None, :]
        out = F.scaled_dot_product_attention(q, k, vv, attn_mask=attn_mask)
        out = out.transpose(1, 2).reshape(n_p * p, c)[where]
        return self.proj(out)

    def _forward_sorted(self, x: Tensor, perm: Tensor, inv: Tensor, p: int) -> Tensor:
        """Same attention when all padding of the patches is at the end (one block, as in
        inference): full patches in one unmasked call, the shorter last patch in a second
        one on its real voxels only; no padding rows, no mask (masked keys weigh exactly 0
        in the padded form, so only float rounding differs)."""
        v, c = x.shape
        h = self.heads
        qkv = self.qkv(x[perm])  # (V, 3C) along the curve
        n_full = v // p
        outs = []
        for s, n_p, pp in ((0, n_full, p), (n_full * p, 1 if v % p else 0, v % p)):
            if n_p == 0:
                continue
            t = qkv[s : s + n_p * pp].view(n_p, pp, 3, h, c // h).permute(2, 0, 3, 1, 4)
            o = F.scaled_dot_product_attention(t[0], t[1], t[2])  # (n_p, H, pp, Ch)
            outs.append(o.transpose(1, 2).reshape(n_p * pp, c))
        out = outs[0] if len(outs) == 1 else torch.cat(outs, dim=0)
        return self.proj(out)[inv]


class PTv3Block(nn.Module):
    """x += CPE(x); x += Attn(LN(x)); x += MLP(LN(x))."""

    def __init__(self, channels: int, heads: int, patch_size: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.cpe_conv = SubMConv3d(channels, channels)
        self.cpe_lin = nn.Linear(channels, channels)
        self.cpe_norm = nn.LayerNorm(channels)
        self.norm1 = nn.LayerNorm(channels)
        self.attn = PatchAttention(channels, heads, patch_size)
        self.norm2 = nn.LayerNorm(channels)
        hidden = int(channels * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(channels, hidden), nn.GELU(), nn.Linear(hidden, channels)
        )

    def forward(self, x: Tensor, level: SparseLevel, order: str) -> Tensor:
        x = x + self.cpe_norm(self.cpe_lin(self.cpe_conv(x, level)))
        x = x + self.attn(self.norm1(x), level, order)
        x = x + self.mlp(self.norm2(x))
        return x


class SerializedPooling(nn.Module):
    """Stride-2 grid pooling: linear projection, max over the children of each parent."""

    def __init__(self, in_channels: int, out_channels: int, reduce: str = "amax"):
        super().__init__()
        if reduce not in ("amax", "mean"):
            raise ValueError(f"reduce: expected 'amax' or 'mean', got {reduce!r}")
        self.reduce = reduce
        self.proj = nn.Linear(in_channels, out_channels)
        self.norm = nn.LayerNorm(out_channels)

    def forward(self, x: Tensor, level: SparseLevel):
        parent, coarse = level.down()
        y = self.proj(x)
        idx = parent[:, None].expand(-1, y.shape[1])
        out = y.new_zeros(len(coarse), y.shape[1])
        out = out.scatter_reduce(0, idx, y, reduce=self.reduce, include_self=False)
        return F.gelu(self.norm(out)), coarse


class SerializedUnpooling(nn.Module):
    """Parent feature gathered to its children (linear) + linear of the skip feature."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int):
        super().__init__()
        self.proj = nn.Linear(in_channels, out_channels)
        self.proj_skip = nn.Linear(skip_channels, out_channels)
        self.norm = nn.LayerNorm(out_channels)

    def forward(self, x: Tensor, skip: Tensor, fine: SparseLevel) -> Tensor:
        parent, _ = fine.down()
        return F.gelu(self.norm(self.proj(x)[parent] + self.proj_skip(skip)))


class PTv3Encoder(nn.Module):
    """PTv3-style U-Net encoder producing one L2-normalised embedding per voxel."""

    def __init__(
        self,
        in_channels: int,
        out_dim: int = 384,
        enc_channels: Sequence[int] = (32, 64, 128, 256, 512),
        enc_depths: Sequence[int] = (2, 2, 2, 6, 2),
        enc_heads: Sequence[int] = (2, 4, 8, 16, 32),
        dec_channels: Sequence[int] = (64, 64, 128, 256),
        dec_depths: Sequence[int] = (2, 2, 2, 2),
        dec_heads: Sequence[int] = (4, 4, 8, 16),
        patch_size: int = 1024,
        mlp_ratio: float = 4.0,
        orders: Sequence[str] = ORDERS,
        shuffle_orders: bool = True,
        normalize: bool = True,
    ):
        super().__init__()
        n = len(enc_channels)
        if not (len(enc_depths) == len(enc_heads) == n):
            raise ValueError("enc_channels, enc_depths and enc_heads must have the same length")
        if not (len(dec_channels) == len(dec_depths) == len(dec_heads) == n - 1):
            raise ValueError("dec_* must have one entry less than enc_channels")
        for o in orders:
            if o not in ORDERS:
                raise ValueError(f"orders: unknown order {o!r}, expected some of {ORDERS}")
        if not 1 <= patch_size:
            raise ValueError(f"patch_size: expected >= 1, got {patch_size}")
        self.orders = tuple(orders)
        self.shuffle_orders = shuffle_orders
        self.normalize = normalize
        self.stem = SubMConv3d(in_channels, enc_channels[0])
        self.stem_norm = nn.LayerNorm(enc_channels[0])
        self.pools = nn.ModuleList()
        self.enc = nn.ModuleList()
        for s in range(n):
            if s > 0:
                self.pools.append(SerializedPooling(enc_channels[s - 1], enc_channels[s]))
            self.enc.append(
                nn.ModuleList(
                    [
                        PTv3Block(enc_channels[s], enc_heads[s], patch_size, mlp_ratio)
                        for _ in range(enc_depths[s])
                    ]
                )
            )
        self.unpools = nn.ModuleList()
        self.dec = nn.ModuleList()
        for s in reversed(range(n - 1)):
            c_in = enc_channels[s + 1] if s == n - 2 else dec_channels[s + 1]
            self.unpools.append(SerializedUnpooling(c_in, enc_channels[s], dec_channels[s]))
            self.dec.append(
                nn.ModuleList(
                    [
                        PTv3Block(dec_channels[s], dec_heads[s], patch_size, mlp_ratio)
                        for _ in range(dec_depths[s])
                    ]
                )
            )
        c_out = dec_channels[0] if n > 1 else enc_channels[0]
        self.head_norm = nn.LayerNorm(c_out)
        self.head = nn.Linear(c_out, out_dim)

    def _stage_orders(self, stage: int) -> List[str]:
        orders = list(self.orders)
        if self.training and self.shuffle_orders:
            perm = torch.randperm(len(orders)).tolist()
            return [orders[i] for i in perm]
        r = stage % len(orders)
        return orders[r:] + orders[:r]

    def forward(self, batch: BlockBatch) -> Tensor:
        level = batch.level
        x = F.gelu(self.stem_norm(self.stem(batch.feat, level)))
        skips: List[Tensor] = []
        levels: List[SparseLevel] = []
        stage = 0
        for s, blocks in enumerate(self.enc):
            if s > 0:
                skips.append(x)
                levels.append(level)
                x, level = self.pools[s - 1](x, level)
            orders = self._stage_orders(stage)
            stage += 1
            for i, blk in enumerate(blocks):
                x = blk(x, level, orders[i % len(orders)])
        for unpool, blocks in zip(self.unpools, self.dec):
            fine = levels.pop()
            x = unpool(x, skips.pop(), fine)
            level = fine
            orders = self._stage_orders(stage)
            stage += 1
            for i, blk in enumerate(blocks):
                x = blk(x, level, orders[i % len(orders)])
        z = self.head(self.head_norm(x))
        return F.normalize(z, dim=1) if self.normalize else z
