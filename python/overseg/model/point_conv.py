"""k-NN point convolution (KPConv-like) and its U-Net backbone for the ablation.

KPConv (Thomas et al., ICCV 2019), rigid kernel with linear correlation: for a voxel i with
neighbours j (itself plus its k nearest voxels of the same block, ``ops.knn``) and K kernel
points x_k placed in a ball of radius r,

    h_ijk = max(0, 1 - ||(p_j - p_i) / r - x_k|| / sigma)
    y_i   = sum_k W_k sum_j h_ijk f_j

Cost O(V * k * K * Cin + V * K * Cin * Cout). The radius of level s is
``radius_factor * voxel_size * 2**s``. Down-sampling uses the stride-2 grid parents of
``ops.downsample_map`` (linear + max over children, positions = mean of the children),
up-sampling gathers the parent feature (nearest, as KPConv does) and fuses the skip.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .encoder import SerializedPooling, SerializedUnpooling
from .structure import BlockBatch, SparseLevel

__all__ = ["KPConv", "KPConvUNet", "kernel_points"]

_CHUNK = 1 << 14


def kernel_points(n: int = 15) -> Tensor:
    """Deterministic kernel points in the unit ball: the centre and n-1 points on a
    Fibonacci sphere of radius 0.66."""
    pts = [torch.zeros(3)]
    m = n - 1
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for i in range(m):
        y = 1.0 - 2.0 * (i + 0.5) / m
        rad = math.sqrt(max(0.0, 1.0 - y * y))
        t = golden * i
        pts.append(torch.tensor([math.cos(t) * rad, y, math.sin(t) * rad]) * 0.66)
    return torch.stack(pts)


class KPConv(nn.Module):
    """Rigid kernel point convolution over k-NN neighbourhoods of a :class:`SparseLevel`."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        n_kernel: int = 15,
        k: int = 16,
        sigma: float = 0.5,
    ):
        super().__init__()
        self.k = int(k)
        self.sigma = float(sigma)
        self.register_buffer("kp", kernel_points(n_kernel), persistent=False)
        self.weight = nn.Parameter(torch.empty(n_kernel, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels))
        nn.init.normal_(self.weight, std=1.0 / math.sqrt(in_channels * 4.0))

    def forward(self, x: Tensor, level: SparseLevel, radius: float) -> Tensor:
        v, cin = x.shape
        nbr = level.neighbors(self.k)
        pos = level.pos
        assert pos is not None
        pos = pos.to(x.dtype)
        posp = torch.cat([pos, pos.new_full((1, 3), 1e6)], dim=0)
        xp = torch.cat([x, x.new_zeros(1, cin)], dim=0)
        w2 = self.weight.reshape(-1, self.weight.shape[2]).to(x.dtype)
        kp = self.kp.to(x.dtype)
        outs = []
        step = v if torch.is_grad_enabled() else _CHUNK
        for s in range(0, v, max(step, 1)):
            e = min(v, s + step)
            nb = nbr[s:e]
            d = (posp[nb] - pos[s:e, None, :]) / radius  # (n, k+1, 3)
            dist = torch.linalg.vector_norm(
                d[:, :, None, :] - kp[None, None], dim=-1
            )  # (n, k+1, K)
            corr = torch.clamp(1.0 - dist / self.sigma, min=0.0)
            wf = torch.einsum("njk,njc->nkc", corr, xp[nb])
            outs.append(wf.reshape(e - s, -1) @ w2)
        y = torch.cat(outs, dim=0) if outs else x.new_zeros(0, self.weight.shape[2])
        return y + self.bias


class KPResBlock(nn.Module):
    def __init__(self, channels: int, k: int):
        super().__init__()
        self.conv = KPConv(channels, channels, k=k)
        self.norm = nn.LayerNorm(channels)
        self.lin = nn.Linear(channels, channels)
        self.norm2 = nn.LayerNorm(channels)

    def forward(self, x: Tensor, level: SparseLevel, radius: float) -> Tensor:
        h = F.gelu(self.norm(self.conv(x, level, radius)))
        return F.gelu(x + self.norm2(self.lin(h)))


class KPConvUNet(nn.Module):
    """KPConv encoder-decoder; one L2-normalised embedding per voxel."""

    def __init__(
        self,
        in_channels: int,
        out_dim: int,
        voxel_size: float,
        enc_channels: Sequence[int] = (16, 32, 64),
        enc_depths: Sequence[int] = (1, 1, 1),
        dec_channels: Sequence[int] = (16, 32),
        k: int = 16,
        radius_factor: float = 2.5,
        normalize: bool = True,
    ):
        super().__init__()
        n = len(enc_channels)
        if len(enc_depths) != n or len(dec_channels) != n - 1:
            raise ValueError("enc_depths must match enc_channels; dec_channels has one entry less")
        self.normalize = normalize
        self.radii = [radius_factor * voxel_size * (2**s) for s in range(n)]
        self.stem = KPConv(in_channels, enc_channels[0], k=k)
        self.stem_norm = nn.LayerNorm(enc_channels[0])
        self.pools = nn.ModuleList()
        self.enc = nn.ModuleList()
        for s in range(n):
            if s > 0:
                self.pools.append(SerializedPooling(enc_channels[s - 1], enc_channels[s]))
            self.enc.append(
                nn.ModuleList([KPResBlock(enc_channels[s], k) for _ in range(enc_depths[s])])
            )
        self.unpools = nn.ModuleList()
        for s in reversed(range(n - 1)):
            c_in = enc_channels[s + 1] if s == n - 2 else dec_channels[s + 1]
            self.unpools.append(SerializedUnpooling(c_in, enc_channels[s], dec_channels[s]))
        c_out = dec_channels[0] if n > 1 else enc_channels[0]
        self.head_norm = nn.LayerNorm(c_out)
        self.head = nn.Linear(c_out, out_dim)

    def forward(self, batch: BlockBatch) -> Tensor:
        level = batch.level
        x = F.gelu(self.stem_norm(self.stem(batch.feat, level, self.radii[0])))
        skips = []
        levels = []
        for s, blocks in enumerate(self.enc):
            if s > 0:
                skips.append(x)
                levels.append(level)
                x, level = self.pools[s - 1](x, level)
            for blk in blocks:
                x = blk(x, level, self.radii[s])
        for unpool in self.unpools:
            fine = levels.pop()
            x = unpool(x, skips.pop(), fine)
        z = self.head(self.head_norm(x))
        return F.normalize(z, dim=1) if self.normalize else z
