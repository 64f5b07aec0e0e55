"""A learned contour prior: a per-edge boundary probability for the voxel graph (issue 21).

:class:`BoundaryPrior` is a small MLP (numpy inference, weights in one ``.npz`` of a few
kB) that reads, for every k-NN edge (i, j) of the voxel graph:

- the geometric descriptor columns of geometric mode except xyz and the feature columns
  (eigen-features, normal, height): ``|g_i - g_j|`` and ``(g_i + g_j) / 2``;
- the attribute slots :data:`ATTRIBUTE_SLOTS` of the voxel means, read by column name
  (the names of :func:`overseg.attributes.point_attributes`: intensity, red, green, blue,
  nir and the return columns return_ratio, number_of_returns, is_last, is_single):
  intensity, colour and NIR robustly standardised per scan (affine-invariant, so raw values
  and ``point_attributes``' normalised ones give the same slots; clipped to +-``CLIP``),
  the return columns as given (``point_attributes``' fixed scales); ``|a_i - a_j|`` and the
  two voxels' mean neighbour contrast (:func:`overseg.attributes.neighbour_differences`,
  how noisy the attribute is there), zero where absent;
- one presence flag per attribute group (:data:`ATTRIBUTE_GROUPS`: intensity, rgb, nir,
  returns), so one model serves scans with and without each attribute (trained with
  attributes dropped at random; an absent attribute is never zero-filled silently: its
  flag says so);
- ``|dz|`` and the horizontal distance of the edge in voxel units.

Output: ``p_ij``, the probability that the two voxels belong to different ground-truth
classes (or, trained on that target, to different refined teacher regions).
:class:`BoundaryProvider` is geometric mode's descriptors plus per-edge weights
``(1 - p) ** gamma`` for the clustering's boundary term (``boundary_exponent``); see
``docs/guide/training.md`` (learned boundaries) for what it measured.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from .. import providers
from ..attributes import CLIP, RETURN_COLUMNS, neighbour_differences
from ..config import SegmentConfig
from ..errors import InputError
from ..voxel_graph import DescriptorLayout, VoxelGraph

__all__ = [
    "ATTRIBUTE_SLOTS",
    "ATTRIBUTE_GROUPS",
    "BoundaryPrior",
    "BoundaryProvider",
    "EdgeInputs",
    "attribute_slots",
    "edge_inputs",
    "edge_probabilities",
    "geometric_columns",
    "drop_groups",
    "drop_voxel_groups",
    "voxel_inputs",
    "BoundaryEmbedding",
    "MLP",
    "load_prior",
    "load_models",
    "save_models",
    "boundary_provider",
]

#: the attribute columns the prior reads, in this order (point_attributes' names)
ATTRIBUTE_SLOTS: tuple[str, ...] = ("intensity", "red", "green", "blue", "nir") + RETURN_COLUMNS
#: presence groups: a group is present or absent as a whole
ATTRIBUTE_GROUPS: dict[str, tuple[int, ...]] = {
    "intensity": (0,), "rgb": (1, 2, 3), "nir": (4,), "returns": (5, 6, 7, 8)}  # fmt: skip
#: groups whose columns are used as given (fixed scales), not standardised per scan
FIXED_SCALE_GROUPS: tuple[str, ...] = ("returns",)
#: the feature-column names assumed for a features array of that many columns (the CLI's
#: ``--features auto`` order: intensity first, then red, green, blue)
DEFAULT_NAMES: dict[int, tuple[str, ...]] = {
    1: ("intensity",),
    3: ("red", "green", "blue"),
    4: ("intensity", "red", "green", "blue"),
}


@dataclass(frozen=True)
class EdgeInputs:
    """The prior's per-edge inputs ``x`` (E, F) float32 and the attribute groups present."""

    x: np.ndarray
    present: tuple[str, ...]


def geometric_columns(layout: DescriptorLayout) -> np.ndarray:
    """Indices of the descriptor columns that are neither xyz nor features."""
    cols = np.arange(layout.width)
    keep = np.ones(layout.width, bool)
    for sl in (layout.xyz_columns, layout.feature_columns):
        if sl is not None:
            keep[cols[sl]] = False
    return cols[keep]


def _robust(x: np.ndarray) -> np.ndarray:
    med, spread = providers.robust_center_spread(x)
    return (x - med) / spread


def attribute_slots(
    features: Optional[np.ndarray], names: Optional[Sequence[str]] = None
) -> tuple[np.ndarray, tuple[str, ...]]:
    """(M, len(ATTRIBUTE_SLOTS)) attribute slots and the groups present.

    ``features``: voxel means (M, C) or None; ``names`` their column names (default by the
    column count, :data:`DEFAULT_NAMES`; other counts use no attribute; unknown names are
    ignored). A group is present when all its columns are named and finite and, for the
    standardised groups, none is constant (for the returns: not all of them).
    """
    if features is None:
        return np.zeros((0, len(ATTRIBUTE_SLOTS))), ()
    f = np.asarray(features, dtype=np.float64)
    if f.ndim == 1:
        f = f[:, None]
    m = len(f)
    if names is None:
        names = DEFAULT_NAMES.get(f.shape[1], ())
    names = [str(n).lower() for n in names]
    if names and len(names) != f.shape[1]:
        raise InputError(f"names: expected {f.shape[1]} names, got {len(names)}")
    out = np.zeros((m, len(ATTRIBUTE_SLOTS)))
    present = []
    for group, slots in ATTRIBUTE_GROUPS.items():
        idx = [names.index(ATTRIBUTE_SLOTS[s]) if ATTRIBUTE_SLOTS[s] in names else -1
               for s in slots]  # fmt: skip
        if min(idx) < 0:
            continue
        block = f[:, idx]
        flat = block.max(0) - block.min(0) <= 0 if m else np.ones(len(idx), bool)
        fixed = group in FIXED_SCALE_GROUPS
        if not np.isfinite(block).all() or (flat.all() if fixed else flat.any()):
            continue
        out[:, list(slots)] = block if fixed else np.clip(_robust(block), -CLIP, CLIP)
        present.append(group)
    return out, tuple(present)


def _edge_parts(descriptors, layout, local, neighbors, features, names, drop):
    """The per-voxel parts of :func:`edge_inputs`: geometric columns, attributes, their
    neighbour contrast, the flags, the groups present and the voxel positions."""
    g = np.asarray(descriptors, dtype=np.float32)[:, geometric_columns(layout)]
    a, noise, flags, present = _voxel_attributes(features, names, drop, neighbors)
    return g, a, noise, flags, present, np.asarray(local, dtype=np.float64)


def _voxel_attributes(features, names, drop, neighbors):
    """Masked attribute slots (M, 4), their neighbour contrast (M, 4), flags, groups present."""
    attrs, present = attribute_slots(features, names)
    present = tuple(p for p in present if p not in set(drop))
    n_slots = len(ATTRIBUTE_SLOTS)
    flags = np.zeros(len(ATTRIBUTE_GROUPS), np.float32)
    if not present:
        return None, None, flags, present
    mask = np.zeros(n_slots, bool)
    for gi, (group, slots) in enumerate(ATTRIBUTE_GROUPS.items()):
        if group in present:
            mask[list(slots)] = True
            flags[gi] = 1.0
    a = np.where(mask, attrs, 0.0)
    noise, _ = neighbour_differences(a, neighbors)
    return a, noise, flags, present


def edge_inputs(
    descriptors: np.ndarray,
    layout: DescriptorLayout,
    local: np.ndarray,
    neighbors: np.ndarray,
    edges: np.ndarray,
    voxel_size: float,
    features: Optional[np.ndarray] = None,
    names: Optional[Sequence[str]] = None,
    drop: Sequence[str] = (),
) -> EdgeInputs:
    """The prior's inputs for every edge (see the module docstring); ``drop``: attribute
    groups to treat as absent (training's attribute dropout, or a caller's choice).
    ``layout``: the geometric layout (columns beyond its width, e.g. an embedding, unused)."""
    g, a, noise, flags, present, loc = _edge_parts(descriptors, layout, local, neighbors,
                                                   features, names, drop)  # fmt: skip
    x = _edge_rows(g, a, noise, flags, loc, np.asarray(edges, dtype=np.int64), voxel_size)
    return EdgeInputs(x, present)


def _edge_rows(g, a, noise, flags, loc, e, voxel_size) -> np.ndarray:
    i, j = e[:, 0], e[:, 1]
    n_slots = len(ATTRIBUTE_SLOTS)
    a_diff = np.zeros((len(e), n_slots), np.float32)
    a_noise = np.zeros((len(e), n_slots), np.float32)
    if a is not None:
        a_diff = np.abs(a[i] - a[j]).astype(np.float32)
        a_noise = (0.5 * (noise[i] + noise[j])).astype(np.float32)
    d = (loc[j] - loc[i]) / float(voxel_size)
    geo = [
        np.abs(g[i] - g[j]),
        0.5 * (g[i] + g[j]),
        a_diff,
        a_noise,
        np.broadcast_to(flags, (len(e), len(flags))),
        np.abs(d[:, 2:3]).astype(np.float32),
        np.hypot(d[:, 0], d[:, 1])[:, None].astype(np.float32),
    ]
    return np.ascontiguousarray(np.concatenate(geo, axis=1), np.float32)


def edge_probabilities(
    prior: "BoundaryPrior", *args: Any, chunk: int = 1 << 18, **kwargs: Any
) -> tuple[np.ndarray, tuple[str, ...]]:
    """``prior.probability(edge_inputs(*args, **kwargs).x)`` and the groups present, built
    ``chunk`` edges at a time (the (E, F) input matrix is never held whole); the other
    arguments are :func:`edge_inputs`'."""
    import inspect

    b = inspect.signature(edge_inputs).bind(*args, **kwargs)
    b.apply_defaults()
    k = b.arguments
    g, a, noise, flags, present, loc = _edge_parts(k["descriptors"], k["layout"], k["local"],
                                                   k["neighbors"], k["features"], k["names"],
                                                   k["drop"])  # fmt: skip
    e = np.asarray(k["edges"], dtype=np.int64)
    p = np.empty(len(e), np.float32)
    for s in range(0, len(e), chunk):
        p[s : s + chunk] = prior.probability(
            _edge_rows(g, a, noise, flags, loc, e[s : s + chunk], k["voxel_size"])
        )
    return p, present


def voxel_inputs(
    descriptors: np.ndarray,
    layout: DescriptorLayout,
    neighbors: np.ndarray,
    features: Optional[np.ndarray] = None,
    names: Optional[Sequence[str]] = None,
    drop: Sequence[str] = (),
) -> EdgeInputs:
    """The embedding's per-voxel inputs (M, n_geo + 2 * len(ATTRIBUTE_SLOTS) +
    len(ATTRIBUTE_GROUPS)): geometric columns, attribute slots,
    their neighbour contrast (0 where absent) and the presence flags."""
    g = np.asarray(descriptors, dtype=np.float32)[:, geometric_columns(layout)]
    m, n_slots = len(g), len(ATTRIBUTE_SLOTS)
    a, noise, flags, present = _voxel_attributes(features, names, drop, neighbors)
    if not present:
        a = noise = np.zeros((m, n_slots), np.float32)
    x = np.concatenate([g, a.astype(np.float32), noise.astype(np.float32),
                        np.broadcast_to(flags, (m, len(flags)))], axis=1)  # fmt: skip
    return EdgeInputs(np.ascontiguousarray(x, np.float32), present)


def _zero_groups(x: np.ndarray, groups: Sequence[str], tail: int) -> np.ndarray:
    """``x`` with the attribute columns and flags of ``groups`` zeroed; the attribute block
    (slots, contrast, flags) ends ``tail`` columns before the last column."""
    if not groups:
        return x
    x = np.array(x, dtype=np.float32, copy=True)
    n_slots, n_groups = len(ATTRIBUTE_SLOTS), len(ATTRIBUTE_GROUPS)
    a0 = x.shape[1] - tail - n_groups - 2 * n_slots  # first attribute column
    for gi, (group, slots) in enumerate(ATTRIBUTE_GROUPS.items()):
        if group in groups:
            for s in slots:
                x[:, a0 + s] = 0.0
                x[:, a0 + n_slots + s] = 0.0
            x[:, a0 + 2 * n_slots + gi] = 0.0
    return x


def drop_voxel_groups(v: np.ndarray, groups: Sequence[str]) -> np.ndarray:
    """:func:`voxel_inputs` with the attribute ``groups`` made absent."""
    return _zero_groups(v, groups, 0)


def drop_groups(x: np.ndarray, groups: Sequence[str]) -> np.ndarray:
    """Inputs ``x`` of :func:`edge_inputs` with the attribute ``groups`` made absent (their
    columns 0, their flag 0): what ``edge_inputs(..., drop=groups)`` gives."""
    return _zero_groups(x, groups, 2)


def n_inputs(n_geometric: int) -> int:
    """Width of :func:`edge_inputs` for ``n_geometric`` geometric columns."""
    return 2 * n_geometric + 2 * len(ATTRIBUTE_SLOTS) + len(ATTRIBUTE_GROUPS) + 2


@dataclass
class MLP:
    """A ReLU MLP ``x -> (N, out)`` with input standardisation, numpy inference (float32).

    ``mean``/``std`` standardise the inputs; ``weights`` (in, out) / ``biases`` the layers.
    ``meta``: training provenance (files, epochs, scores).
    """

    mean: np.ndarray
    std: np.ndarray
    weights: list
    biases: list
    meta: dict = field(default_factory=dict)

    @property
    def n_inputs(self) -> int:
        return int(self.weights[0].shape[0])

    def forward(self, x: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.n_inputs:
            raise InputError(f"x: expected (N, {self.n_inputs}) inputs, got {x.shape}")
        out = np.empty((len(x), self.weights[-1].shape[1]), np.float32)
        for s in range(0, len(x), chunk):
            h = (x[s : s + chunk] - self.mean) / self.std
            for k, (w, b) in enumerate(zip(self.weights, self.biases)):
                h = h @ w + b
                if k < len(self.weights) - 1:
                    np.maximum(h, 0.0, out=h)
            out[s : s + chunk] = h
        return out

    def _arrays(self, prefix: str) -> dict:
        out = {f"{prefix}mean": self.mean, f"{prefix}std": self.std}
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            out[f"{prefix}w{k}"] = w
            out[f"{prefix}b{k}"] = b
        return out

    @staticmethod
    def _parts(z, prefix: str, n: int) -> dict:
        return {
            "mean": z[f"{prefix}mean"].astype(np.float32),
            "std": z[f"{prefix}std"].astype(np.float32),
            "weights": [z[f"{prefix}w{k}"].astype(np.float32) for k in range(n)],
            "biases": [z[f"{prefix}b{k}"].astype(np.float32) for k in range(n)],
        }


@dataclass
class BoundaryPrior(MLP):
    """The contour prior: :func:`edge_inputs` -> logit of a class change (one output).
    The clustering gets ``(1 - p) ** gamma`` as edge weights and ``boundary_exponent``."""

    gamma: float = 1.0
    boundary_exponent: float = 0.5
    provider = "boundary"  # providers.resolve(prior) -> BoundaryProvider (class attribute)

    def logits(self, x: np.ndarray) -> np.ndarray:
        return self.forward(x)[:, 0]

    def probability(self, x: np.ndarray) -> np.ndarray:
        """p = sigmoid(logit), (E,) float32 in [0, 1]."""
        z = self.logits(x)
        return (0.5 * (1.0 + np.tanh(0.5 * z))).astype(np.float32)

    def edge_weights(self, p: np.ndarray) -> np.ndarray:
        """The clustering's per-edge boundary weights ``(1 - p) ** gamma`` (>= 1e-3)."""
        return np.clip(1.0 - np.asarray(p, np.float64), 1e-3, 1.0) ** self.gamma

    def save(self, path: str) -> None:
        save_models(path, prior=self)

    @classmethod
    def load(cls, path: str) -> "BoundaryPrior":
        prior, _ = load_models(path)
        if prior is None:
            raise InputError(f"{path}: holds no boundary prior")
        return prior


@dataclass
class BoundaryEmbedding(MLP):
    """A per-voxel embedding (:func:`voxel_inputs` -> d columns) trained so that
    ``||z_i - z_j||^2`` scores a class change (Siamese); appended to the descriptors after a
    per-scan standardisation to unit total variance, times ``weight``."""

    weight: float = 1.0
    provider = "boundary"

    @property
    def dim(self) -> int:
        return int(self.weights[-1].shape[1])

    def embed(self, v: np.ndarray) -> np.ndarray:
        z = self.forward(v)
        z -= z.mean(0)
        tot = float(np.sqrt((z.astype(np.float64) ** 2).sum(1).mean())) if len(z) else 0.0
        if tot > 0:
            z *= np.float32(self.weight / tot)
        return z


def save_models(path: str, prior: Optional[BoundaryPrior] = None,
                embedding: Optional[BoundaryEmbedding] = None) -> None:  # fmt: skip
    """One ``.npz`` with a prior and / or an embedding (atomic write)."""
    import json

    from ..io.atomic import atomic_path

    arrays, cfg = {}, {}
    if prior is not None:
        arrays.update(prior._arrays("p_"))
        cfg["prior"] = {"layers": len(prior.weights), "gamma": prior.gamma,
                        "boundary_exponent": prior.boundary_exponent, "meta": prior.meta}
    if embedding is not None:
        arrays.update(embedding._arrays("e_"))
        cfg["embedding"] = {"layers": len(embedding.weights), "weight": embedding.weight,
                            "meta": embedding.meta}  # fmt: skip
    arrays["config"] = np.frombuffer(json.dumps(cfg).encode(), np.uint8)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def load_models(path: str) -> tuple[Optional[BoundaryPrior], Optional[BoundaryEmbedding]]:
    """The prior and the embedding of a :func:`save_models` file (None where absent)."""
    import json

    with np.load(path) as z:
        cfg = json.loads(bytes(z["config"]).decode())
        prior = emb = None
        if "prior" in cfg:
            c = cfg["prior"]
            prior = BoundaryPrior(**MLP._parts(z, "p_", int(c["layers"])),
                                  meta=dict(c.get("meta", {})), gamma=float(c["gamma"]),
                                  boundary_exponent=float(c["boundary_exponent"]))  # fmt: skip
        if "embedding" in cfg:
            c = cfg["embedding"]
            emb = BoundaryEmbedding(**MLP._parts(z, "e_", int(c["layers"])),
                                    meta=dict(c.get("meta", {})), weight=float(c["weight"]))
    return prior, emb


#: the bundled prior's file (python/overseg/weights/); used only when it exists
BUNDLED = os.path.join(os.path.dirname(os.path.dirname(__file__)), "weights",
                       "overseg_boundary.npz")  # fmt: skip


def load_prior(model: Any) -> tuple[Optional[BoundaryPrior], Optional[BoundaryEmbedding]]:
    """(prior, embedding) of a BoundaryPrior / BoundaryEmbedding, a (prior, embedding)
    pair, "boundary" (the bundled file) or a :func:`save_models` path."""
    if isinstance(model, BoundaryPrior):
        return model, None
    if isinstance(model, BoundaryEmbedding):
        return None, model
    if isinstance(model, tuple) and len(model) == 2:
        return model[0], model[1]
    path = os.fspath(model)
    if path == "boundary":
        path = BUNDLED
    if not os.path.exists(path):
        raise FileNotFoundError(f"boundary prior {path!r} not found")
    return load_models(path)


class BoundaryProvider(providers.GeometricProvider):
    """Geometric mode's descriptors (+ the embedding's columns on the right) and the
    prior's per-edge weights for the clustering (either part may be None).

    ``feature_names``: names of the ``features`` columns (default: the graph's
    ``feature_names``, which ``segment(points, attributes=...)`` sets to the attribute
    columns' names; else by their count, :data:`DEFAULT_NAMES`); ``drop``: attribute groups
    not to use. ``last_attributes``: the attribute groups the last call used.
    """

    name = "boundary"
    mode = "boundary"

    def __init__(self, prior: Optional[BoundaryPrior] = None,
                 embedding: Optional[BoundaryEmbedding] = None, feature_names=None,
                 drop: Sequence[str] = ()):  # fmt: skip
        if prior is None and embedding is None:
            raise InputError("BoundaryProvider: needs a prior, an embedding or both")
        self.prior = prior
        self.embedding = embedding
        self.feature_names = None if feature_names is None else tuple(feature_names)
        self.drop = tuple(drop)
        self.last_attributes: tuple[str, ...] = ()

    def _names(self, graph: VoxelGraph):
        return self.feature_names if self.feature_names is not None else graph.feature_names

    def layout(self, config: SegmentConfig, n_features: int) -> DescriptorLayout:
        extra = self.embedding.dim if self.embedding is not None else 0
        return providers.geometric_layout(config, n_features, extra=extra)

    def describe(self, graph: VoxelGraph, request: providers.DescribeRequest) -> np.ndarray:
        if self.embedding is None:
            return super().describe(graph, request)
        d = self.embedding.dim
        r = request
        desc = self.columns(graph, r.spatial_scale, r.config, r.threads, extra_cols=d)
        base = providers.geometric_layout(r.config, providers.feature_count(graph))
        names = self._names(graph)
        v = voxel_inputs(desc, base, graph.neighbors, graph.features, names, self.drop)
        self.last_attributes = v.present
        desc[:, desc.shape[1] - d :] = self.embedding.embed(v.x)
        r.done("descriptors")
        return desc

    def edge_weights(self, graph: VoxelGraph, config: Optional[SegmentConfig] = None):
        """(edge weights (E,), boundary_exponent) for :func:`overseg.pipeline.cluster`, or
        None without a prior."""
        if self.prior is None:
            return None
        cfg = providers.check_config(config)
        base = providers.geometric_layout(cfg, providers.feature_count(graph))
        p, present = edge_probabilities(
            self.prior, graph.descriptors, base, graph.local, graph.neighbors, graph.edges,
            graph.voxel_size, graph.features, self._names(graph), self.drop,
        )  # fmt: skip
        self.last_attributes = present
        return self.prior.edge_weights(p), float(self.prior.boundary_exponent)

    def __repr__(self) -> str:
        return f"BoundaryProvider(prior={self.prior is not None}, " \
            f"embedding={self.embedding is not None})"


def boundary_provider(model: Any) -> BoundaryProvider:
    """The provider factory registered as ``"boundary"`` in :mod:`overseg.providers`."""
    prior, emb = load_prior(model)
    return BoundaryProvider(prior, emb)


providers.register_provider("boundary", boundary_provider)
