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

The cost is one extra smoothing pass over 14 columns and a (M, 14) x (14, 32) x (32, 32) x
(32, out_dim) MLP, run in chunks so memory stays at a few columns per voxel.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Optional

import numpy as np
import torch
from torch import Tensor, nn

from .. import ops

__all__ = [
    "HYBRID_INPUTS",
    "HybridEncoder",
    "build_hybrid",
    "hybrid_inputs",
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
#: voxels per MLP chunk at inference
_CHUNK = 1 << 17
_HEIGHT_SCALE = 4.0


def is_hybrid(net: Any) -> bool:
    """Whether ``net`` is a :class:`HybridEncoder`."""
    return isinstance(net, HybridEncoder)


def hybrid_inputs(
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    counts: np.ndarray,
    height: np.ndarray,
    *,
    voxel_size: float,
    eigen: Optional[np.ndarray] = None,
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
    """
    m = len(local_xyz)
    out = np.empty((m, len(HYBRID_INPUTS)), dtype=np.float32)
    if m == 0:
        return out
    if eigen is None:
        eigen = ops.geometric_features(local_xyz, neighbors, threads=threads).as_array()
    out[:, 0:4] = eigen
    z = np.asarray(local_xyz[:, 2], dtype=np.float32)
    # eigen-features and z, z^2 (relative to the block mean: float32 variance stays exact)
    zc = z - np.float32(z.mean())
    cols = np.empty((m, 6), dtype=np.float32)
    cols[:, 0:4] = eigen
    cols[:, 4] = zc
    cols[:, 5] = zc * zc
    s1 = ops.smooth_rows(cols, neighbors, 1, threads=threads)
    s3 = ops.smooth_rows(s1, neighbors, 2, threads=threads)
    del cols
    out[:, 4:8] = s1[:, 0:4]
    out[:, 8:12] = s3[:, 0:4]
    out[:, 12] = np.log1p(
        np.maximum(np.asarray(height, dtype=np.float32), 0.0) / np.float32(_HEIGHT_SCALE)
    )
    inv_v = np.float32(1.0 / float(voxel_size))
    for col, s in ((13, s1), (15, s3)):
        mean_z = s[:, 4]
        spread = np.sqrt(np.maximum(s[:, 5] - mean_z * mean_z, 0.0))
        out[:, col] = np.tanh((zc - mean_z) * inv_v / np.float32(4.0))
        out[:, col + 1] = np.log1p(spread * inv_v)
    del s1, s3
    c = np.asarray(counts, dtype=np.float32)
    med = float(np.median(c)) if m else 1.0
    out[:, 17] = np.log(np.maximum(c, 1.0) / np.float32(max(med, 1.0)))
    return out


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
