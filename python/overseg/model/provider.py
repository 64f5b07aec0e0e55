"""The learned descriptor providers, registered with :mod:`overseg.providers`.

Importing this module registers :func:`learned_provider` as the
:data:`overseg.providers.LEARNED` factory; :func:`overseg.providers.resolve` imports it on
first use of a learned model ("default", a checkpoint path, an ``nn.Module``), so
geometric mode never imports torch. Two providers:

- :class:`HybridProvider` (:mod:`overseg.model.hybrid`): geometric mode's grid and
  neighbourhoods; the geometric columns with the hybrid MLP's embedding x ``embed_weight``
  on the right. The MLP inputs reuse the covariance features and the ground estimate of
  the geometric columns, and with the default weights (smoothing 1, normal weight 0) the
  inputs' first averaging round (``ops.hybrid_rounds``) also makes the geometric eigen
  columns, which then skip their own round: the same bits, one pass over the neighbour
  table fewer (stage "descriptors"); the inputs' blocks and the MLP are stage "embed"
  (:func:`overseg.model.hybrid.hybrid_describe`).
- :class:`EncoderProvider` (PTv3 / sparse-conv / KPConv checkpoints): the encoder's own
  grid; its embedding of every voxel (stage "embed") plus, with
  ``config.model_xyz_weight``, three ``xyz * weight / spatial_scale`` columns.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Optional

import numpy as np

from .. import providers
from ..config import SegmentConfig
from ..errors import InputError
from ..providers import DescribeRequest
from ..validation import as_array, describe
from ..voxel_graph import DescriptorLayout, VoxelGraph
from .hybrid import hybrid_describe, is_hybrid
from .inference import embed, load_model

__all__ = ["HybridProvider", "EncoderProvider", "learned_provider"]


class HybridProvider(providers.GeometricProvider):
    """Geometric descriptors + the hybrid encoder's embedding (see the module docstring):
    geometric mode's grid, neighbourhoods and columns, with the embedding on the right."""

    name = "hybrid"
    mode = "model"
    stage_names = ("descriptors", "embed")

    def __init__(self, net: Any):
        self.net = net

    def layout(self, config: SegmentConfig, n_features: int) -> DescriptorLayout:
        return providers.geometric_layout(config, n_features, extra=int(self.net.out_dim))

    def describe(self, graph: VoxelGraph, request: DescribeRequest) -> np.ndarray:
        config, threads = request.config, request.threads
        net = self.net
        parts: dict = {}
        d = int(net.out_dim)
        fused = _fuse_first_round(config)
        # fused: the geometric columns skip their smoothing round, hybrid_rounds' first round
        # (the same arithmetic) fills them
        cols_cfg = dataclasses.replace(config, smoothing=0) if fused else config
        desc = self.columns(
            graph, request.spatial_scale, cols_cfg, threads, extra_cols=d, parts=parts
        )
        col = providers.descriptor_offsets(config, 0)
        eig_cols = desc[:, int(col[1]) : int(col[2])]
        weight = np.float32(config.weights.eigen)

        def first_round(s1: np.ndarray) -> None:  # geometric_descriptors' eigen columns
            np.multiply(s1, weight, out=eig_cols)

        hybrid_describe(
            net,
            graph.local,
            graph.neighbors,
            graph.counts,
            parts.pop("height"),
            voxel_size=graph.voxel_size,
            out=desc[:, desc.shape[1] - d :],
            eigen=parts.pop("eigen"),
            eigen_s1=None if fused else _smoothed_eigen(eig_cols, config),
            threads=threads,
            done=request.done,
            first_round=first_round if fused else None,
        )
        request.done("embed")
        return desc


def _fuse_first_round(config: SegmentConfig) -> bool:
    """Whether the geometric eigen columns are one smoothing round of the eigen-features times
    their weight and nothing else is smoothed with them (``smoothing`` 1, a non-zero eigen
    weight, normal weight 0: the default), so the hybrid inputs' first round can make them."""
    w = config.weights
    return config.smoothing == 1 and w.eigen != 0 and w.normal == 0


def _smoothed_eigen(eig_cols: np.ndarray, config: SegmentConfig) -> Optional[np.ndarray]:
    """The geometric eigen columns where they are exactly one round of ``ops.smooth_rows`` of
    the raw eigen-features (``smoothing`` 1, eigen weight 1), the hybrid inputs' first
    smoothing round; else None (the hybrid inputs compute it)."""
    if config.smoothing != 1 or config.weights.eigen != 1.0:
        return None
    return eig_cols


def _embed_dim(net: Any) -> int:
    d = getattr(net, "out_dim", None)
    return int(d) if isinstance(d, numbers.Integral) and d > 0 else 0


class EncoderProvider:
    """A point encoder's per-voxel embedding (+ xyz columns), on the encoder's own grid."""

    name = "encoder"
    mode = "model"
    uses_neighbourhoods = False
    needs_centroids = True
    stage_names = ("embed", "descriptors")

    def __init__(self, net: Any):
        self.net = net

    def voxel_size(self, config: SegmentConfig) -> Optional[float]:
        v = getattr(self.net, "voxel_size", None)
        return float(v) if isinstance(v, numbers.Real) and v > 0 else config.model_voxel_size

    def layout(self, config: SegmentConfig, n_features: int) -> DescriptorLayout:
        xyz = 3 if config.model_xyz_weight else 0
        return DescriptorLayout(
            width=_embed_dim(self.net) + xyz,
            xyz_columns=slice(-3, None) if xyz else None,
            xyz_weight=float(config.model_xyz_weight),
            feature_columns=None,
            feature_weight=float(config.weights.features),
        )

    def describe(self, graph: VoxelGraph, request: DescribeRequest) -> np.ndarray:
        r = request
        w = r.config.model_xyz_weight
        desc = self._embed(graph.centroids, graph.features, r.threads, r.progress, 3 if w else 0)
        r.done("embed")
        if w:
            np.multiply(graph.local, np.float32(w / r.spatial_scale), out=desc[:, -3:])
        r.done("descriptors")
        return desc

    def _embed(
        self,
        voxel_xyz: np.ndarray,
        feats: np.ndarray | None,
        threads: int,
        progress: bool,
        extra_cols: int,
    ) -> np.ndarray:
        """Learned per-voxel embeddings with ``extra_cols`` more (uninitialised) columns: the
        encoder writes straight into the left block, so no (M, d) copy is made."""
        net = self.net
        f32 = None if feats is None else feats.astype(np.float32)
        d = getattr(net, "out_dim", None)
        if isinstance(d, numbers.Integral) and d > 0:
            buf = np.empty((len(voxel_xyz), int(d) + extra_cols), dtype=np.float32)
            embed(net, voxel_xyz, f32, threads=threads, progress=progress, out=buf[:, : int(d)])
            return buf
        emb = embed(net, voxel_xyz, f32, threads=threads, progress=progress)
        emb = np.ascontiguousarray(as_array(emb, "embeddings"), dtype=np.float32)
        if emb.ndim != 2 or len(emb) != len(voxel_xyz):
            raise InputError(
                f"model: embed returned {describe(emb)}, expected ({len(voxel_xyz)}, d)"
            )
        if extra_cols:
            emb = np.concatenate([emb, np.empty((len(emb), extra_cols), dtype=np.float32)], axis=1)
        return emb


def learned_provider(model: Any) -> HybridProvider | EncoderProvider:
    """The provider of "default", a checkpoint path or a model object (loaded here)."""
    net = load_model(model)
    return HybridProvider(net) if is_hybrid(net) else EncoderProvider(net)


providers.register_provider(providers.LEARNED, learned_provider)
