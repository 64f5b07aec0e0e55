"""Sparse 3D convolutions on the 27-neighbour map of ``ops.kernel_map`` and a sparse-conv U-Net.

- :class:`SubMConv3d`: submanifold 3x3x3 convolution (outputs only at occupied voxels):
  ``y_i = b + sum_k W_k x_{n(i,k)}`` over the 27 offsets k, n(i,k) the neighbour of voxel i
  at offset k (missing -> zero row). Implemented as a gather of the 27 neighbours and one
  GEMM with the (27*Cin, Cout) weight, in row chunks; a custom autograd function recomputes
  the gather in backward so only the input is kept, not the 27x larger gathered tensor.
  Cost O(V * 27 * Cin * Cout), memory O(chunk * 27 * Cin). That path serves training;
  inference (no autograd, float32 CPU) calls the native ``ops.submconv``, which reads only
  the present neighbours (on LiDAR surfaces about a fifth of the 27 at the finest level)
  and builds no gathered copy: cost O(pairs * Cin * Cout).
- :class:`DownConv`: stride-2 convolution with a 2x2x2 kernel: each voxel contributes
  ``W_o x`` to its parent (``ops.downsample_map``), o = its position 0..7 inside the parent.
- :class:`UpConv`: the transposed operation (parent -> children).
- :class:`SparseConvUNet`: residual SubMConv blocks in an encoder-decoder with DownConv/UpConv
  and skip connections (MinkUNet/SpConv-UNet style), the ablation's sparse-conv backbone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .. import ops
from .structure import BlockBatch, SparseLevel

__all__ = ["SubMConv3d", "DownConv", "UpConv", "SparseResBlock", "SparseConvUNet", "submconv"]

_CHUNK = 1 << 15


def _gather_mm(xp: Tensor, kmap: Tensor, w2: Tensor, out: Tensor) -> Tensor:
    """out[i] = concat_k xp[kmap[i, k]] @ w2, in row chunks (bounded memory)."""
    v, kk = kmap.shape
    for s in range(0, v, _CHUNK):
        e = min(v, s + _CHUNK)
        g = torch.index_select(xp, 0, kmap[s:e].reshape(-1)).view(e - s, -1)
        torch.mm(g, w2, out=out[s:e])
    return out


class _SubMConvFn(torch.autograd.Function):
    """Submanifold conv whose backward is again a gather-GEMM: offset k of voxel i is
    voxel j exactly when offset 26-k of j is i, so dL/dx_j = sum_c dL/dy_{n(j,c)} W_{26-c}^T,
    a convolution of dL/dy with the flipped, transposed kernel on the same map."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, kmap: Tensor) -> Tensor:  # type: ignore[override]
        # x (V, Cin), weight (27, Cin, Cout), kmap (V, 27) with V = padding
        v, cin = x.shape
        cout = weight.shape[2]
        xp = torch.cat([x, x.new_zeros(1, cin)], dim=0)
        out = x.new_empty(v, cout)
        _gather_mm(xp, kmap, weight.reshape(-1, cout), out)
        ctx.save_for_backward(x, weight, kmap)
        return out

    @staticmethod
    def backward(ctx, grad_out: Tensor):  # type: ignore[override]
        x, weight, kmap = ctx.saved_tensors
        v, cin = x.shape
        k, _, cout = weight.shape
        grad_out = grad_out.contiguous()
        gx = gw = None
        if ctx.needs_input_grad[0]:
            gp = torch.cat([grad_out, grad_out.new_zeros(1, cout)], dim=0)
            wt = weight.flip(0).transpose(1, 2).reshape(-1, cin)  # (27*Cout, Cin), offsets reversed
            gx = grad_out.new_empty(v, cin)
            _gather_mm(gp, kmap, wt, gx)
        if ctx.needs_input_grad[1]:
            xp = torch.cat([x, x.new_zeros(1, cin)], dim=0)
            gw = grad_out.new_zeros(k * cin, cout)
            for s in range(0, v, _CHUNK):
                e = min(v, s + _CHUNK)
                g = torch.index_select(xp, 0, kmap[s:e].reshape(-1)).view(e - s, -1)
                gw.addmm_(g.t(), grad_out[s:e])
            gw = gw.view(k, cin, cout)
        return gx, gw, None


def _native_ok(x: Tensor, weight: Tensor, kmap: Tensor) -> bool:
    """The native kernel serves float32 CPU tensors when no gradient is needed."""
    if torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad):
        return False
    return (
        x.device.type == "cpu"
        and weight.device.type == "cpu"
        and kmap.device.type == "cpu"
        and weight.dtype == torch.float32
    )


def submconv(x: Tensor, weight: Tensor, kmap: Tensor) -> Tensor:
    """Functional submanifold convolution (no bias); see :class:`SubMConv3d`.

    Without autograd (inference) on float32 CPU tensors it runs the native
    :func:`overseg.ops.submconv`, which skips absent neighbours (entries >= V) instead of
    gathering the zero padding row; otherwise the gather-GEMM autograd function above."""
    if x.dtype != weight.dtype:
        x = x.to(weight.dtype)
    if _native_ok(x, weight, kmap):
        out = ops.submconv(x.detach(), kmap, weight.detach(), threads=torch.get_num_threads())
        return torch.from_numpy(out)
    return _SubMConvFn.apply(x, weight, kmap)


class SubMConv3d(nn.Module):
    """Submanifold sparse 3x3x3 convolution over a :class:`SparseLevel`."""

    def __init__(self, in_channels: int, out_channels: int, bias: bool = True):
        super().__init__()
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.weight = nn.Parameter(torch.empty(27, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        bound = 1.0 / math.sqrt(27 * in_channels)
        nn.init.uniform_(self.weight, -bound * math.sqrt(3), bound * math.sqrt(3))

    def forward(self, x: Tensor, level: SparseLevel) -> Tensor:
        y = submconv(x, self.weight, level.kernel_map())
        if self.bias is not None:
            y = y + self.bias
        return y

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, kernel=3x3x3"


class DownConv(nn.Module):
    """Stride-2 sparse convolution with a 2x2x2 kernel: fine level -> parent level."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.lin = nn.Linear(in_channels, 8 * out_channels, bias=False)
        self.bias = nn.Parameter(torch.zeros(out_channels))
        self.out_channels = out_channels
        nn.init.normal_(self.lin.weight, std=1.0 / math.sqrt(in_channels * 2))

    def forward(self, x: Tensor, level: SparseLevel):
        parent, coarse = level.down()
        y = self.lin(x).view(len(x), 8, self.out_channels)
        off = level.child_offset()
        y = y[torch.arange(len(x), device=x.device), off]
        out = y.new_zeros(len(coarse), self.out_channels)
        out.index_add_(0, parent, y)
        return out + self.bias, coarse


class UpConv(nn.Module):
    """Transposed stride-2 convolution with a 2x2x2 kernel: parent level -> fine level."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.lin = nn.Linear(in_channels, 8 * out_channels)
        self.out_channels = out_channels

    def forward(self, x: Tensor, fine: SparseLevel) -> Tensor:
        parent, _ = fine.down()
        y = self.lin(x).view(len(x), 8, self.out_channels)
        return y[parent, fine.child_offset()]


class SparseResBlock(nn.Module):
    """x + LN(SubMConv(GELU(LN(SubMConv(x)))))."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = SubMConv3d(channels, channels)
        self.norm1 = nn.LayerNorm(channels)
        self.conv2 = SubMConv3d(channels, channels)
        self.norm2 = nn.LayerNorm(channels)

    def forward(self, x: Tensor, level: SparseLevel) -> Tensor:
        h = F.gelu(self.norm1(self.conv1(x, level)))
        h = self.norm2(self.conv2(h, level))
        return F.gelu(x + h)


class SparseConvUNet(nn.Module):
    """Sparse-conv U-Net backbone (ablation): SubMConv residual blocks, 2x2x2 stride-2
    down/up convolutions, skip connections, linear head to ``out_dim``, L2-normalised."""

    def __init__(
        self,
        in_channels: int,
        out_dim: int,
        enc_channels: Sequence[int] = (16, 32, 64),
        enc_depths: Sequence[int] = (1, 1, 1),
        dec_channels: Sequence[int] = (16, 32),
        dec_depths: Sequence[int] = (1, 1),
        normalize: bool = True,
    ):
        super().__init__()
        if len(dec_channels) != len(enc_channels) - 1 or len(dec_depths) != len(dec_channels):
            raise ValueError("dec_channels/dec_depths must have one entry less than enc_channels")
        self.normalize = normalize
        self.stem = SubMConv3d(in_channels, enc_channels[0])
        self.stem_norm = nn.LayerNorm(enc_channels[0])
        self.downs = nn.ModuleList()
        self.enc = nn.ModuleList()
        for s, (c, d) in enumerate(zip(enc_channels, enc_depths)):
            if s > 0:
                self.downs.append(DownConv(enc_channels[s - 1], c))
            self.enc.append(nn.ModuleList([SparseResBlock(c) for _ in range(d)]))
        self.ups = nn.ModuleList()
        self.fuse = nn.ModuleList()
        self.dec = nn.ModuleList()
        for s in reversed(range(len(dec_channels))):
            c_in = enc_channels[s + 1] if s == len(dec_channels) - 1 else dec_channels[s + 1]
            self.ups.append(UpConv(c_in, dec_channels[s]))
            self.fuse.append(nn.Linear(dec_channels[s] + enc_channels[s], dec_channels[s]))
            self.dec.append(
                nn.ModuleList([SparseResBlock(dec_channels[s]) for _ in range(dec_depths[s])])
            )
        self.head_norm = nn.LayerNorm(dec_channels[0] if dec_channels else enc_channels[0])
        self.head = nn.Linear(dec_channels[0] if dec_channels else enc_channels[0], out_dim)

    def forward(self, batch: BlockBatch) -> Tensor:
        level = batch.level
        x = F.gelu(self.stem_norm(self.stem(batch.feat, level)))
        skips = []
        levels = []
        for s, blocks in enumerate(self.enc):
            if s > 0:
                skips.append(x)
                levels.append(level)
                x, level = self.downs[s - 1](x, level)
            for blk in blocks:
                x = blk(x, level)
        for up, fuse, blocks in zip(self.ups, self.fuse, self.dec):
            fine = levels.pop()
            skip = skips.pop()
            x = up(x, fine)
            x = F.gelu(fuse(torch.cat([x, skip], dim=1)))
            level = fine
            for blk in blocks:
                x = blk(x, level)
        z = self.head(self.head_norm(x))
        return F.normalize(z, dim=1) if self.normalize else z
