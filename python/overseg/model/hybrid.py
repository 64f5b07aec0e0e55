"""Hybrid descriptor: geometric voxel descriptors plus a small learned embedding.

The PTv3 encoders of this package embed every voxel from raw coordinates; on two CPU cores
that costs minutes per 10M points. The hybrid encoder instead reuses what geometric mode
computes anyway on its own voxel grid (one k-NN table, the covariance features) and adds a
per-voxel MLP on multi-scale versions of those inputs:

- linearity, planarity, scattering, verticality of the voxel's k-NN neighbourhood, raw and
  averaged over 1 and 3 rounds of neighbourhood smoothing (``ops.smooth_rows``: context at
  about 1x, 2x and 4x the k-NN radius);
- log-compressed height above the local ground estimate;
- the voxel's height relative to the mean height of its neighbourhood and the spread of
  heights there (both in voxel units), at the 1- and 3-round scales: steps and edges;
- the log of the voxel's point count relative to the median count (local density).

Every input but verticality (whose definition sums component-wise absolute eigenvectors)
is invariant to rotations about z and to translations. The MLP
(``n_inputs -> hidden -> hidden -> out_dim``, ReLU, L2-normalised output) is trained with
the paper's distillation loss (Eq. 4-7) on teacher regions, voxel by voxel
(``overseg.train.train_hybrid``). At segmentation time its embedding, times
``embed_weight``, is appended to the geometric descriptor columns before
``cluster_superpoints``: with ``embed_weight = 0`` the result is geometric mode exactly.

At segmentation time (:func:`hybrid_describe`) the extra cost over geometric mode is the
native averaging rounds (:class:`overseg.ops.HybridRounds`: three rounds over the
eigen-features and z, the first round of the eigen-features taken from the geometric
columns when they hold exactly that; rounds 1 and 2 over the whole graph, the third per
block) and the (M, 18) x (18, 32) x (32, 32) x (32, out_dim) MLP, run block by block on
worker threads with each block's inputs assembled in cache: no (M, 18) array is made, and
the result is bit-identical to the whole-array recipe (:func:`hybrid_inputs` then
:func:`hybrid_embed`) for any block size and thread count.
"""

from __future__ import annotations

import copy
import threading
from typing import Any, Callable, Dict, Optional

import numpy as np
import torch
from torch import Tensor, nn

from .. import ops
from ..ops.common import float32_rows
from ..validation import usable_cores

__all__ = [
    "HYBRID_INPUTS",
    "HybridEncoder",
    "build_hybrid",
    "hybrid_inputs",
    "hybrid_describe",
    "hybrid_embed",
    "is_hybrid",
]

#: names of the per-voxel input columns, in order
HYBRID_INPUTS = (
    "linearity",
    "planarity",
    "scattering",
    "verticality",
    "linearity_s1",
    "planarity_s1",
    "scattering_s1",
    "verticality_s1",
    "linearity_s3",
    "planarity_s3",
    "scattering_s3",
    "verticality_s3",
    "height",
    "dz_s1",
    "zspread_s1",
    "dz_s3",
    "zspread_s3",
    "density",
)
#: version of the input recipe stored in the checkpoint (inputs must match the training)
INPUT_VERSION = 1
#: voxels per MLP chunk of hybrid_embed / per block of hybrid_inputs
_CHUNK = 1 << 17
#: voxels per block of hybrid_describe (inputs + MLP of a block stay in cache)
_BLOCK = 1 << 14
_HEIGHT_SCALE = 4.0


def is_hybrid(net: Any) -> bool:
    """Whether ``net`` is a :class:`HybridEncoder`."""
    return isinstance(net, HybridEncoder)


class _Smoothed:
    """The global (whole-graph) parts of the hybrid inputs, computed once: the raw
    eigen-features, the first two averaging rounds over ``[eigen, zc, zc^2]`` (zc = z minus
    its mean; :class:`overseg.ops.HybridRounds`), the heights above ground, the counts and
    their median. Row block ``[a, b)`` of the (M, 18) inputs is then :meth:`fill`: the third
    round and the height-step inputs of both scales for those rows only, then the
    elementwise functions, in the parallel block loop (no (M, 18), (M, 4) or (4, M) array
    is made). Every transcendental runs on a contiguous array, each value exactly as the
    whole-array expressions of the reference recipe compute it."""

    def __init__(
        self,
        local_xyz: np.ndarray,
        neighbors: np.ndarray,
        counts: np.ndarray,
        height: np.ndarray,
        voxel_size: float,
        eigen: Optional[np.ndarray],
        eigen_s1: Optional[np.ndarray],
        threads: int,
        rows1_out: Optional[np.ndarray] = None,
    ):
        m = len(local_xyz)
        if eigen is None:  # the first 4 columns of the block, read in place
            eigen = ops.geometric_block(local_xyz, neighbors, threads=threads)[:, :4]
        self.eigen = eigen if eigen.dtype == np.float32 else eigen.astype(np.float32)
        z = np.asarray(local_xyz[:, 2], dtype=np.float32)
        # z, z^2 relative to the block mean: the float32 variance stays exact
        self.rounds = ops.HybridRounds(
            self.eigen,
            local_xyz,
            neighbors,
            z_mean=np.float32(z.mean()),
            voxel_size=voxel_size,
            eigen_s1=eigen_s1,
            rows1_out=rows1_out,
            threads=threads,
        )
        self.s1 = self.rounds.eigen_s1
        self.height = np.asarray(height, dtype=np.float32)
        self.counts = np.asarray(counts, dtype=np.float32)
        med = float(np.median(self.counts)) if m else 1.0
        self.med = np.float32(max(med, 1.0))

    def fill(self, x: np.ndarray, a: int, b: int, tmp: np.ndarray, steps: np.ndarray) -> None:
        """Rows ``a:b`` of the inputs into ``x`` (C-contiguous (b - a, 18) float32); ``tmp``:
        a float32 scratch of at least b - a values, ``steps`` one of shape (4, >= b - a)
        (the third round's step arguments; each transcendental runs on a contiguous array)."""
        n = b - a
        t = tmp[:n]
        x[:, 0:4] = self.eigen[a:b]
        x[:, 4:8] = self.s1[a:b]
        self.rounds.third(a, b, x, steps, eigen_col=8)  # columns 8:12, the 3-round scale
        np.maximum(self.height[a:b], np.float32(0.0), out=t)
        np.divide(t, np.float32(_HEIGHT_SCALE), out=t)
        x[:, 12] = np.log1p(t, out=t)
        for row, fn in ((0, np.tanh), (1, np.log1p), (2, np.tanh), (3, np.log1p)):
            x[:, 13 + row] = fn(steps[row, :n], out=t)
        np.maximum(self.counts[a:b], np.float32(1.0), out=t)
        np.divide(t, self.med, out=t)
        x[:, 17] = np.log(t, out=t)


def hybrid_inputs(
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    counts: np.ndarray,
    height: np.ndarray,
    *,
    voxel_size: float,
    eigen: Optional[np.ndarray] = None,
    eigen_s1: Optional[np.ndarray] = None,
    threads: int = 0,
) -> np.ndarray:
    """(M, len(HYBRID_INPUTS)) float32 inputs of the hybrid MLP.

    Parameters
    ----------
    local_xyz : (M, 3) float32 recentred voxel centroids.
    neighbors : (M, k) k-NN indices of the voxels (-1 padded, self excluded).
    counts : (M,) points per voxel.
    height : (M,) height above the local ground estimate (m).
    voxel_size : voxel edge (m): the unit of the height steps.
    eigen : optional (M, 4) linearity/planarity/scattering/verticality already computed on
        ``neighbors`` (``ops.geometric_features(...).as_array()``).
    eigen_s1 : optional (M, 4) float32 one round of ``ops.smooth_rows`` of ``eigen`` on
        ``neighbors`` (geometric mode's smoothed eigen columns), reused instead of recomputed.
    """
    m = len(local_xyz)
    out = np.empty((m, len(HYBRID_INPUTS)), dtype=np.float32)
    if m == 0:
        return out
    sm = _Smoothed(local_xyz, neighbors, counts, height, voxel_size, eigen, eigen_s1, threads)
    sm.fill(out, 0, m, np.empty(m, dtype=np.float32), np.empty((4, m), dtype=np.float32))
    return out


def hybrid_describe(
    net: "HybridEncoder",
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    counts: np.ndarray,
    height: np.ndarray,
    *,
    voxel_size: float,
    out: np.ndarray,
    eigen: Optional[np.ndarray] = None,
    eigen_s1: Optional[np.ndarray] = None,
    threads: int = 0,
    done: Optional[Callable[[str], None]] = None,
    first_round: Optional[Callable[[np.ndarray], None]] = None,
) -> np.ndarray:
    """``hybrid_embed(net, hybrid_inputs(...), out=out, scale=net.embed_weight)`` without the
    (M, 18) input array: the smoothing rounds run once over the whole graph, then each block
    of :data:`_BLOCK` rows gets its inputs and its MLP pass while both are in cache, the
    blocks shared out to ``threads`` workers (torch single-threaded in each; a block's rows
    are computed exactly as in one whole-array pass, so the result does not depend on the
    block size or the thread count). After the smoothing, ``first_round`` gets the (M, 4)
    eigen-features after one round (what geometric mode's eigen columns hold, for a caller
    that left that round to this function) and ``done("descriptors")`` is called."""
    m = len(local_xyz)
    if m == 0:
        return out
    # round 1's rows live in the embedding's columns until each block's MLP overwrites them
    # (only that block's third round reads them): no (M, 6) array of their own
    scratch = _rows1_columns(out)
    sm = _Smoothed(
        local_xyz, neighbors, counts, height, voxel_size, eigen, eigen_s1, threads, scratch
    )
    if first_round is not None:
        first_round(sm.s1)
    if done is not None:
        done("descriptors")
    scale = float(net.embed_weight)
    n_in = len(HYBRID_INPUTS)

    def work(blocks: range) -> None:
        x = np.empty((_BLOCK, n_in), dtype=np.float32)
        tmp = np.empty(_BLOCK, dtype=np.float32)
        steps = np.empty((4, _BLOCK), dtype=np.float32)
        mlp = _BlockMlp(net, _BLOCK)
        for i in blocks:
            a, b = i * _BLOCK, min(m, (i + 1) * _BLOCK)
            sm.fill(x[: b - a], a, b, tmp, steps)
            mlp(x[: b - a], out[a:b], scale)

    _run_blocks(work, -(-m // _BLOCK), threads)
    return out


def _rows1_columns(out: np.ndarray) -> Optional[np.ndarray]:
    """``out[:, :6]`` when the embedding's destination can hold the six lanes of round 1's
    rows in place (writable float32 rows with contiguous columns, at least 6 of them), else
    None (then :class:`overseg.ops.HybridRounds` allocates them)."""
    ok = isinstance(out, np.ndarray) and out.ndim == 2 and out.shape[1] >= 6
    return out[:, :6] if ok and out.flags.writeable and float32_rows(out[:, :6]) else None


class _BlockMlp:
    """``net(x) * scale`` of row blocks of at most ``rows`` rows into preallocated buffers
    (no allocation, hence no page faults, per block): the same torch operations as
    :meth:`HybridEncoder.forward` (``addmm`` is what ``nn.Linear`` runs on a 2-D input, the
    norm and the clamp of ``F.normalize``), so bit-identical to it. A subclass that
    overrides ``forward`` is run through its own forward instead."""

    def __init__(self, net: "HybridEncoder", rows: int):
        self.net = net
        self.plain = type(net).forward is HybridEncoder.forward and _plain_mlp(net.net)
        if self.plain:
            lin = [net.net[0], net.net[2], net.net[4]]
            self.layers = [(layer.bias, layer.weight.t()) for layer in lin]
            self.bufs = [torch.empty((rows, layer.out_features)) for layer in lin]
            self.norm = torch.empty((rows, 1))

    def __call__(self, x: np.ndarray, out: np.ndarray, scale: float) -> None:
        n = len(x)
        xt = torch.from_numpy(x)
        ot = torch.from_numpy(out)
        if not self.plain:
            z = self.net(xt)
            if scale != 1.0:
                z = z * scale
            ot.copy_(z)
            return
        xt.sub_(self.net.mean).div_(self.net.std)
        h = xt
        for j, (bias, weight) in enumerate(self.layers):
            nxt = self.bufs[j][:n]
            torch.addmm(bias, h, weight, out=nxt)
            if j < 2:
                nxt.relu_()
            h = nxt
        nrm = self.norm[:n]
        torch.linalg.vector_norm(h, 2, dim=1, keepdim=True, out=nrm)
        nrm.clamp_min_(1e-12)
        if scale != 1.0:  # the product written straight into the output rows (no copy)
            torch.mul(h.div_(nrm), scale, out=ot)
        else:
            torch.div(h, nrm, out=ot)


def _plain_mlp(seq: nn.Module) -> bool:
    """Whether ``seq`` is the Linear-ReLU-Linear-ReLU-Linear stack of :class:`HybridEncoder`."""
    kinds = (nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear)
    return (
        isinstance(seq, nn.Sequential)
        and len(seq) == len(kinds)
        and all(type(layer) is kind for layer, kind in zip(seq, kinds))
        and all(seq[i].bias is not None for i in (0, 2, 4))
    )


def _run_blocks(work: Callable[[range], None], n_blocks: int, threads: int) -> None:
    """``work(range(t, n_blocks, T))`` for t < T on T threads (T = ``threads``, 0 = the
    usable cores, at most ``n_blocks``), torch at one intra-op thread meanwhile."""
    workers = max(1, min(threads if threads > 0 else usable_cores(), n_blocks))
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.inference_mode():
            if workers == 1:
                work(range(n_blocks))
                return
            errors: list = []

            def run(t: int) -> None:
                try:
                    with torch.inference_mode():
                        work(range(t, n_blocks, workers))
                except BaseException as exc:  # noqa: BLE001 - re-raised in the caller
                    errors.append(exc)

            pool = [threading.Thread(target=run, args=(t,)) for t in range(workers)]
            for th in pool:
                th.start()
            for th in pool:
                th.join()
            if errors:
                raise errors[0]
    finally:
        torch.set_num_threads(old)


class HybridEncoder(nn.Module):
    """Per-voxel MLP over :data:`HYBRID_INPUTS`, L2-normalised ``out_dim`` output.

    ``config``: ``backbone="hybrid"``, ``hidden``, ``out_dim``, ``n_inputs``,
    ``input_version``, ``embed_weight`` (scale of the embedding next to the geometric
    descriptors at segmentation time), ``input_mean`` / ``input_std`` (standardisation of
    the inputs, lists of floats measured on the training set).
    """

    def __init__(self, config: Dict[str, Any]):
        super().__init__()
        cfg = copy.deepcopy(dict(config))
        if cfg.get("backbone") != "hybrid":
            raise ValueError(f"backbone: expected 'hybrid', got {cfg.get('backbone')!r}")
        n_in = int(cfg.get("n_inputs", len(HYBRID_INPUTS)))
        if (
            n_in != len(HYBRID_INPUTS)
            or int(cfg.get("input_version", INPUT_VERSION)) != INPUT_VERSION
        ):
            raise ValueError(
                f"hybrid model: inputs (n={n_in}, version {cfg.get('input_version')}) "
                "do not match this "
                f"overseg (n={len(HYBRID_INPUTS)}, version {INPUT_VERSION})"
            )
        hidden = int(cfg.get("hidden", 32))
        out_dim = int(cfg.get("out_dim", 8))
        cfg.setdefault("input_mean", [0.0] * n_in)
        cfg.setdefault("input_std", [1.0] * n_in)
        cfg.setdefault("embed_weight", 1.0)
        cfg.update(n_inputs=n_in, hidden=hidden, out_dim=out_dim, input_version=INPUT_VERSION)
        self.config = cfg
        self.register_buffer("mean", torch.tensor(cfg["input_mean"], dtype=torch.float32))
        self.register_buffer("std", torch.tensor(cfg["input_std"], dtype=torch.float32))
        self.net = nn.Sequential(
            nn.Linear(n_in, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, out_dim),
        )

    @property
    def out_dim(self) -> int:
        return int(self.config["out_dim"])

    @property
    def embed_weight(self) -> float:
        return float(self.config["embed_weight"])

    def set_standardisation(self, mean: np.ndarray, std: np.ndarray) -> None:
        """Store the input mean/std (training set statistics) in the buffers and the config."""
        std = np.where(np.asarray(std) > 1e-6, std, 1.0)
        self.mean.copy_(torch.as_tensor(np.asarray(mean, dtype=np.float32)))
        self.std.copy_(torch.as_tensor(np.asarray(std, dtype=np.float32)))
        self.config["input_mean"] = [float(v) for v in mean]
        self.config["input_std"] = [float(v) for v in std]

    def forward(self, x: Tensor) -> Tensor:
        z = self.net((x - self.mean) / self.std)
        return nn.functional.normalize(z, dim=1)


def build_hybrid(hidden: int = 32, out_dim: int = 8, embed_weight: float = 1.0) -> HybridEncoder:
    """A fresh :class:`HybridEncoder`."""
    return HybridEncoder(
        {
            "backbone": "hybrid",
            "hidden": int(hidden),
            "out_dim": int(out_dim),
            "n_inputs": len(HYBRID_INPUTS),
            "input_version": INPUT_VERSION,
            "embed_weight": float(embed_weight),
        }
    )


def hybrid_embed(
    net: HybridEncoder,
    inputs: np.ndarray,
    *,
    threads: int = 0,
    out: Optional[np.ndarray] = None,
    scale: float = 1.0,
) -> np.ndarray:
    """(M, out_dim) float32 embeddings x ``scale`` of precomputed inputs, in chunks (no grad)."""
    m = len(inputs)
    if out is None:
        out = np.empty((m, net.out_dim), dtype=np.float32)
    old = torch.get_num_threads()
    if threads > 0:
        torch.set_num_threads(threads)
    try:
        with torch.inference_mode():
            for a in range(0, m, _CHUNK):
                b = min(m, a + _CHUNK)
                z = net(torch.from_numpy(np.ascontiguousarray(inputs[a:b], dtype=np.float32)))
                if scale != 1.0:
                    z = z * float(scale)
                out[a:b] = z.numpy()
    finally:
        if threads > 0:
            torch.set_num_threads(old)
    return out
