"""Sparse voxel structures shared by the three backbones.

A batch of blocks is held as one list of occupied voxels with a block (batch) index. A
:class:`SparseLevel` is one resolution of that list; it computes with the native ops, and
caches, what the layers need:

- ``kernel_map()``: the 27-neighbour map of a submanifold 3x3x3 convolution
  (``ops.kernel_map``), with missing neighbours pointing at a zero padding row;
- ``patches(order, size)``: the voxels sorted along a space-filling curve
  (``ops.serialize``) and cut into padded patches of ``size`` voxels that never span two
  blocks, for patch attention;
- ``down()``: the stride-2 parent of each voxel (``ops.downsample_map``) and the coarser
  level;
- ``neighbors(k)``: k nearest voxels of the same block (``ops.knn``), for point convolution.

:func:`prepare_blocks` voxelizes raw blocks (``ops.voxelize``), builds the per-voxel input
features of a *feature recipe* and the point-to-voxel map used to give every point its
voxel's embedding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from .. import ops
from ..spatial import height_above_ground

__all__ = ["SparseLevel", "BlockBatch", "prepare_blocks", "FEATURE_RECIPES", "recipe_channels"]

#: Per-voxel input channels. "offset": mean point position inside the voxel relative to the
#: voxel centre, in voxel units (3), plus a constant 1 channel (occupancy) -> 4 channels, all
#: invariant to grid-aligned translation. "height": height above a local ground estimate
#: (lowest point of the GROUND_CELL-metre cells within a GROUND_WINDOW-metre window, cells
#: aligned to the grid origin) / coord_scale (1); it only depends on points within
#: GROUND_WINDOW / 2 horizontally, so tiles with at least that much halo agree.
#: "feat": the mean of the block's extra point features (C).
FEATURE_RECIPES = ("offset", "height", "feat")
GROUND_CELL = 1.0
GROUND_WINDOW = 15.0


def recipe_channels(recipe: Sequence[str], n_feat: int) -> int:
    """Number of input channels a feature recipe produces with ``n_feat`` extra features."""
    c = 0
    for part in recipe:
        if part == "offset":
            c += 4
        elif part == "height":
            c += 1
        elif part == "feat":
            c += n_feat
        else:
            raise ValueError(
                f"feature recipe: unknown part {part!r}, expected one of {FEATURE_RECIPES}"
            )
    return c


class SparseLevel:
    """Occupied voxels of one resolution of a batch (integer coords + block index)."""

    def __init__(
        self,
        coords: np.ndarray,
        batch: np.ndarray,
        n_blocks: int,
        device: torch.device,
        pos: Optional[Tensor] = None,
        stride: int = 1,
        threads: int = 0,
    ):
        self.coords_np = np.ascontiguousarray(coords, dtype=np.int64)
        self.batch_np = np.ascontiguousarray(batch, dtype=np.int64)
        self.n_blocks = int(n_blocks)
        self.device = torch.device(device)
        self.stride = int(stride)
        self.threads = int(threads)
        self.pos = pos
        self._cache: Dict[object, object] = {}

    def __len__(self) -> int:
        return int(len(self.coords_np))

    @property
    def batch(self) -> Tensor:
        if "batch" not in self._cache:
            self._cache["batch"] = torch.from_numpy(self.batch_np).to(self.device)
        return self._cache["batch"]  # type: ignore[return-value]

    def kernel_map(self) -> Tensor:
        """(V, 27) int64 neighbour index per 3x3x3 offset; missing -> V (padding row)."""
        if "kmap" not in self._cache:
            v = len(self)
            if v == 0:
                km = np.zeros((0, 27), dtype=np.int64)
            else:
                km = ops.kernel_map(self.coords_np, batch=self.batch_np, threads=self.threads)
                km = np.where(km < 0, v, km)
            self._cache["kmap"] = torch.from_numpy(np.ascontiguousarray(km, dtype=np.int64)).to(
                self.device
            )
        return self._cache["kmap"]  # type: ignore[return-value]

    def patches(self, order: str, size: int) -> Tuple[Tensor, Tensor, Tensor]:
        """Serialized patches.

        Returns ``index`` (n_patches, P) int64 voxel ids with V as padding, ``mask``
        (n_patches, P) bool (True = real voxel) and ``where`` (V,) int64: position of each
        voxel in the flattened ``index``. A block with fewer than ``size`` voxels forms one
        patch of its own size rounded up to 8 (less padding).
        """
        key = ("patch", order, int(size))
        if key not in self._cache:
            v = len(self)
            if v == 0:
                idx = np.zeros((0, size), dtype=np.int64)
                where = np.zeros(0, dtype=np.int64)
                p = size
            else:
                codes = ops.serialize(
                    self.coords_np, order, batch=self.batch_np, threads=self.threads
                )
                perm = np.argsort(codes, kind="stable")
                sb = self.batch_np[perm]
                n_b = np.bincount(self.batch_np, minlength=self.n_blocks)
                p = int(size)
                if n_b.max() < p:  # every block fits in one smaller patch
                    p = int(-(-n_b.max() // 8) * 8)
                pc = -(-n_b // p) * p
                start = np.cumsum(n_b) - n_b
                pstart = np.cumsum(pc) - pc
                rank = np.arange(v) - start[sb]
                flatpos = pstart[sb] + rank
                idx = np.full(int(pc.sum()), v, dtype=np.int64)
                idx[flatpos] = perm
                where = np.empty(v, dtype=np.int64)
                where[perm] = flatpos
                idx = idx.reshape(-1, p)
            t_idx = torch.from_numpy(idx).to(self.device)
            self._cache[key] = (t_idx, t_idx < v, torch.from_numpy(where).to(self.device))
        return self._cache[key]  # type: ignore[return-value]

    def sorted_patches(self, order: str, size: int) -> Optional[Tuple[Tensor, Tensor, int]]:
        """When the only padding of :meth:`patches` is at the very end (one block, or every
        block but the last a multiple of the patch size), ``(perm, inverse, P)``: the
        voxels along the curve, their inverse permutation and the patch size; else None.
        Patch ``j`` is then ``perm[j*P:(j+1)*P]`` (the last one shorter), no padding rows."""
        key = ("spatch", order, int(size))
        if key not in self._cache:
            idx, _, where = self.patches(order, size)
            v = len(self)
            head = idx.reshape(-1)[:v]
            # all real voxels first: head is the curve order and ``where`` its inverse
            ok = v > 0 and bool((head < v).all())
            self._cache[key] = (head, where, int(idx.shape[1])) if ok else None
        return self._cache[key]  # type: ignore[return-value]

    def down(self) -> Tuple[Tensor, SparseLevel]:
        """Stride-2 parent of each voxel (V,) int64 and the coarser level."""
        if "down" not in self._cache:
            v = len(self)
            if v == 0:
                parent = np.zeros(0, dtype=np.int64)
                pcoords = np.zeros((0, 3), dtype=np.int64)
                pbatch = np.zeros(0, dtype=np.int64)
            else:
                parent, pcoords, pbatch = ops.downsample_map(
                    self.coords_np, stride=2, batch=self.batch_np, threads=self.threads
                )
                parent = np.asarray(parent, dtype=np.int64)
            t_parent = torch.from_numpy(parent).to(self.device)
            ppos = None
            if self.pos is not None:
                n_par = len(pcoords)
                ssum = torch.zeros(n_par, 3, dtype=self.pos.dtype, device=self.device)
                ssum.index_add_(0, t_parent, self.pos)
                cnt = torch.zeros(n_par, dtype=self.pos.dtype, device=self.device)
                cnt.index_add_(0, t_parent, torch.ones(v, dtype=self.pos.dtype, device=self.device))
                ppos = ssum / cnt.clamp(min=1)[:, None]
            coarse = SparseLevel(
                np.asarray(pcoords, dtype=np.int64),
                pbatch,
                self.n_blocks,
                self.device,
                pos=ppos,
                stride=self.stride * 2,
                threads=self.threads,
            )
            self._cache["down"] = (t_parent, coarse)
        return self._cache["down"]  # type: ignore[return-value]

    def child_offset(self) -> Tensor:
        """Index 0..7 of each voxel inside its stride-2 parent cell: 4*(x&1)+2*(y&1)+(z&1)."""
        if "choff" not in self._cache:
            c = np.remainder(self.coords_np, 2)
            off = c[:, 0] * 4 + c[:, 1] * 2 + c[:, 2]
            self._cache["choff"] = torch.from_numpy(np.ascontiguousarray(off, dtype=np.int64)).to(
                self.device
            )
        return self._cache["choff"]  # type: ignore[return-value]

    def neighbors(self, k: int) -> Tensor:
        """(V, k+1) int64: each voxel itself, then its k nearest voxels of the same block
        (by voxel mean position); missing -> V (padding row)."""
        key = ("knn", int(k))
        if key not in self._cache:
            v = len(self)
            out = np.full((v, k + 1), v, dtype=np.int64)
            out[:, 0] = np.arange(v)
            if v:
                pos = (
                    self.pos.detach().cpu().numpy().astype(np.float64)
                    if self.pos is not None
                    else self.coords_np.astype(np.float64) * self.stride
                )
                bounds = np.flatnonzero(np.diff(self.batch_np)) + 1
                starts = np.concatenate([[0], bounds])
                ends = np.concatenate([bounds, [v]])
                if not np.all(np.diff(self.batch_np) >= 0):
                    raise RuntimeError("SparseLevel.neighbors: voxels must be grouped by block")
                for s, e in zip(starts, ends):
                    if e - s < 2:
                        continue
                    ind, _ = ops.knn(pos[s:e], min(k, e - s - 1), threads=self.threads)
                    ind = np.where(ind < 0, v, ind + s)
                    out[s:e, 1 : 1 + ind.shape[1]] = ind
            self._cache[key] = torch.from_numpy(out).to(self.device)
        return self._cache[key]  # type: ignore[return-value]


@dataclass
class BlockBatch:
    """Voxelized batch of blocks, ready for a backbone.

    Attributes
    ----------
    level : SparseLevel
        Finest voxels of all blocks (grouped by block, ``level.pos`` = voxel mean in the
        block frame, metres).
    feat : (V, C_in) float32 tensor
        Input features of the feature recipe.
    point_voxel : (N,) int64 tensor
        Voxel of each input point (index into ``level``).
    point_block : (N,) int64 tensor
        Block of each input point.
    n_blocks : int
    """

    level: SparseLevel
    feat: Tensor
    point_voxel: Tensor
    point_block: Tensor
    n_blocks: int

    @property
    def device(self) -> torch.device:
        return self.feat.device


def prepare_blocks(
    coords: Sequence[np.ndarray],
    feats: Optional[Sequence[Optional[np.ndarray]]] = None,
    *,
    voxel_size: float,
    recipe: Sequence[str] = ("offset",),
    coord_scale: float = 25.0,
    origins: Optional[Sequence[Optional[np.ndarray]]] = None,
    device: torch.device | str = "cpu",
    threads: int = 0,
) -> BlockBatch:
    """Voxelize blocks and build their input features.

    Parameters
    ----------
    coords : list of (n_b, 3) float arrays
        Points of each block in a local metric frame.
    feats : list of (n_b, C) arrays or None
        Extra point features (used by the "feat" recipe part).
    voxel_size : float
        Grid size of the finest level.
    recipe : parts of :data:`FEATURE_RECIPES`.
    coord_scale : float
        Metres per unit of the "height" channel.
    origins : list of 3-vectors or None
        Grid origin per block (so that overlapping chunks share one grid); default the
        grid-aligned floor of each block's minimum.
    """
    device = torch.device(device)
    n_blocks = len(coords)
    if feats is None:
        feats = [None] * n_blocks
    if origins is None:
        origins = [None] * n_blocks
    all_coords: List[np.ndarray] = []
    all_batch: List[np.ndarray] = []
    all_feat: List[np.ndarray] = []
    all_pos: List[np.ndarray] = []
    pv: List[np.ndarray] = []
    pb: List[np.ndarray] = []
    offset = 0
    n_feat = None
    for b in range(n_blocks):
        xyz = np.ascontiguousarray(coords[b])
        if xyz.dtype not in (np.float32, np.float64):
            xyz = xyz.astype(np.float64)
        f = feats[b]
        if f is not None:
            f = np.asarray(f, dtype=np.float32).reshape(len(xyz), -1)
            if n_feat is None:
                n_feat = f.shape[1]
        grid = ops.voxelize(xyz, voxel_size, origins[b], threads=threads)
        m = grid.n_voxels
        parts: List[np.ndarray] = []
        for part in recipe:
            if part == "offset":
                centre = grid.origin[None, :] + (grid.coords.astype(np.float64) + 0.5) * voxel_size
                off = (grid.means - centre) / voxel_size
                parts.append(off.astype(np.float32))
                parts.append(np.ones((m, 1), dtype=np.float32))
            elif part == "height":
                h = height_above_ground(
                    grid.means, cell=GROUND_CELL, window=GROUND_WINDOW, threads=threads
                )
                parts.append((h[:, None] / coord_scale).astype(np.float32))
            elif part == "feat":
                if f is None:
                    raise ValueError("feature recipe has 'feat' but a block has no features")
                parts.append(
                    ops.voxel_mean(f, grid, threads=threads).astype(np.float32).reshape(m, -1)
                )
            else:
                raise ValueError(
                    f"feature recipe: unknown part {part!r}, expected one of {FEATURE_RECIPES}"
                )
        all_feat.append(np.concatenate(parts, axis=1) if parts else np.zeros((m, 0), np.float32))
        all_coords.append(grid.coords.astype(np.int64))
        all_batch.append(np.full(m, b, dtype=np.int64))
        all_pos.append(grid.means.astype(np.float32))
        pv.append(grid.inverse + offset)
        pb.append(np.full(len(xyz), b, dtype=np.int64))
        offset += m
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    feat = torch.from_numpy(cat(all_feat, (0, 0)).astype(np.float32)).to(device)
    pos = torch.from_numpy(cat(all_pos, (0, 3)).astype(np.float32)).to(device)
    level = SparseLevel(
        cat(all_coords, (0, 3)), cat(all_batch, (0,)), n_blocks, device, pos=pos, threads=threads
    )
    return BlockBatch(
        level=level,
        feat=feat,
        point_voxel=torch.from_numpy(cat(pv, (0,)).astype(np.int64)).to(device),
        point_block=torch.from_numpy(cat(pb, (0,)).astype(np.int64)).to(device),
        n_blocks=n_blocks,
    )
