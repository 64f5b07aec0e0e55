"""A learned contour prior: a per-edge boundary probability for the voxel graph (issue 21).

:class:`BoundaryPrior` is a small MLP (numpy inference, weights in one ``.npz`` of a few
kB) that reads, for every k-NN edge (i, j) of the voxel graph:

- the geometric descriptor columns of geometric mode except xyz and the feature columns
  (eigen-features, normal, height): ``|g_i - g_j|`` and ``(g_i + g_j) / 2``;
- the attribute slots :data:`ATTRIBUTE_SLOTS` (intensity, red, green, blue) of the voxel
  means, each robustly standardised per scan (intensity after ``log1p``): ``|a_i - a_j|``
  and the two voxels' mean neighbour contrast (:func:`overseg.attributes.neighbour_differences`,
  how noisy the attribute is there), zero where absent;
- one presence flag per attribute group (:data:`ATTRIBUTE_GROUPS`: intensity, rgb), so one
  model serves scans with and without each attribute (trained with attributes dropped at
  random; an absent attribute is never zero-filled silently: its flag says so);
- ``|dz|`` and the horizontal distance of the edge in voxel units.

Output: ``p_ij``, the probability that the two voxels belong to different ground-truth
classes. :class:`BoundaryProvider` is geometric mode's descriptors plus per-edge weights
``(1 - p) ** gamma`` for the clustering's boundary term (``boundary_exponent``); see
``docs/notes/learn.md`` for what it measured.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from .. import providers
from ..attributes import neighbour_differences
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
    "geometric_columns",
    "drop_groups",
    "load_prior",
    "boundary_provider",
]

#: the attribute columns the prior reads, in this order
ATTRIBUTE_SLOTS: tuple[str, ...] = ("intensity", "red", "green", "blue")
#: presence groups: a group is present or absent as a whole
ATTRIBUTE_GROUPS: dict[str, tuple[int, ...]] = {"intensity": (0,), "rgb": (1, 2, 3)}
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
    """(M, 4) robustly standardised attribute slots and the groups present.

    ``features``: voxel means (M, C) or None; ``names`` their column names (default by the
    column count, :data:`DEFAULT_NAMES`; other counts use no attribute). A group is present
    when all its columns are named and not constant.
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
        if group == "intensity":
            block = np.log1p(np.maximum(block, 0.0))
        if not np.isfinite(block).all() or (block.max(0) - block.min(0) <= 0).any():
            continue
        out[:, list(slots)] = _robust(block)
        present.append(group)
    return out, tuple(present)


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
    groups to treat as absent (training's attribute dropout, or a caller's choice)."""
    g = np.asarray(descriptors, dtype=np.float32)[:, geometric_columns(layout)]
    e = np.asarray(edges, dtype=np.int64)
    i, j = e[:, 0], e[:, 1]
    attrs, present = attribute_slots(features, names)
    present = tuple(p for p in present if p not in set(drop))
    n_slots = len(ATTRIBUTE_SLOTS)
    flags = np.zeros(len(ATTRIBUTE_GROUPS), np.float32)
    a_diff = np.zeros((len(e), n_slots), np.float32)
    a_noise = np.zeros((len(e), n_slots), np.float32)
    if present:
        mask = np.zeros(n_slots, bool)
        for gi, (group, slots) in enumerate(ATTRIBUTE_GROUPS.items()):
            if group in present:
                mask[list(slots)] = True
                flags[gi] = 1.0
        a = np.where(mask, attrs, 0.0)
        noise, _ = neighbour_differences(a, neighbors)
        a_diff = np.abs(a[i] - a[j]).astype(np.float32)
        a_noise = (0.5 * (noise[i] + noise[j])).astype(np.float32)
    loc = np.asarray(local, dtype=np.float64)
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
    return EdgeInputs(np.ascontiguousarray(np.concatenate(geo, axis=1), np.float32), present)


def drop_groups(x: np.ndarray, groups: Sequence[str]) -> np.ndarray:
    """Inputs ``x`` of :func:`edge_inputs` with the attribute ``groups`` made absent (their
    columns 0, their flag 0): what ``edge_inputs(..., drop=groups)`` gives."""
    if not groups:
        return x
    x = np.array(x, dtype=np.float32, copy=True)
    n_slots, n_groups = len(ATTRIBUTE_SLOTS), len(ATTRIBUTE_GROUPS)
    a0 = x.shape[1] - 2 - n_groups - 2 * n_slots  # first attribute column
    for gi, (group, slots) in enumerate(ATTRIBUTE_GROUPS.items()):
        if group in groups:
            for s in slots:
                x[:, a0 + s] = 0.0
                x[:, a0 + n_slots + s] = 0.0
            x[:, a0 + 2 * n_slots + gi] = 0.0
    return x


def n_inputs(n_geometric: int) -> int:
    """Width of :func:`edge_inputs` for ``n_geometric`` geometric columns."""
    return 2 * n_geometric + 2 * len(ATTRIBUTE_SLOTS) + len(ATTRIBUTE_GROUPS) + 2


@dataclass
class BoundaryPrior:
    """An MLP ``x -> logit`` over :func:`edge_inputs` (ReLU hidden layers), numpy inference.

    ``mean``/``std`` standardise the inputs; ``weights``/``biases`` are the layers (the
    last one has one output). ``meta``: training provenance (files, epochs, scores).
    """

    mean: np.ndarray
    std: np.ndarray
    weights: list
    biases: list
    gamma: float = 1.0
    boundary_exponent: float = 0.5
    meta: dict = field(default_factory=dict)
    provider = "boundary"  # providers.resolve(prior) -> BoundaryProvider (class attribute)

    @property
    def n_inputs(self) -> int:
        return int(self.weights[0].shape[0])

    def logits(self, x: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.n_inputs:
            raise InputError(f"x: expected (E, {self.n_inputs}) inputs, got {x.shape}")
        out = np.empty(len(x), np.float32)
        for s in range(0, len(x), chunk):
            h = (x[s : s + chunk] - self.mean) / self.std
            for k, (w, b) in enumerate(zip(self.weights, self.biases)):
                h = h @ w + b
                if k < len(self.weights) - 1:
                    np.maximum(h, 0.0, out=h)
            out[s : s + chunk] = h[:, 0]
        return out

    def probability(self, x: np.ndarray) -> np.ndarray:
        """p = sigmoid(logit), (E,) float32 in [0, 1]."""
        z = self.logits(x)
        return (0.5 * (1.0 + np.tanh(0.5 * z))).astype(np.float32)

    def edge_weights(self, p: np.ndarray) -> np.ndarray:
        """The clustering's per-edge boundary weights ``(1 - p) ** gamma`` (>= 1e-3)."""
        return np.clip(1.0 - np.asarray(p, np.float64), 1e-3, 1.0) ** self.gamma

    def save(self, path: str) -> None:
        from ..io.atomic import atomic_path

        arrays = {"mean": self.mean, "std": self.std}
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{k}"] = w
            arrays[f"b{k}"] = b
        import json

        arrays["config"] = np.frombuffer(json.dumps({
            "layers": len(self.weights), "gamma": self.gamma,
            "boundary_exponent": self.boundary_exponent, "meta": self.meta,
        }).encode(), np.uint8)  # fmt: skip
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: str) -> "BoundaryPrior":
        import json

        with np.load(path) as z:
            cfg = json.loads(bytes(z["config"]).decode())
            n = int(cfg["layers"])
            return cls(
                mean=z["mean"].astype(np.float32),
                std=z["std"].astype(np.float32),
                weights=[z[f"w{k}"].astype(np.float32) for k in range(n)],
                biases=[z[f"b{k}"].astype(np.float32) for k in range(n)],
                gamma=float(cfg["gamma"]),
                boundary_exponent=float(cfg["boundary_exponent"]),
                meta=dict(cfg.get("meta", {})),
            )


#: the bundled prior's file (python/overseg/weights/); used only when it exists
BUNDLED = os.path.join(os.path.dirname(os.path.dirname(__file__)), "weights",
                       "overseg_boundary.npz")  # fmt: skip


def load_prior(model: Any) -> BoundaryPrior:
    """A :class:`BoundaryPrior` from itself, "boundary" (the bundled file) or an .npz path."""
    if isinstance(model, BoundaryPrior):
        return model
    path = os.fspath(model)
    if path == "boundary":
        path = BUNDLED
    if not os.path.exists(path):
        raise FileNotFoundError(f"boundary prior {path!r} not found")
    return BoundaryPrior.load(path)


class BoundaryProvider(providers.GeometricProvider):
    """Geometric mode's descriptors + the prior's per-edge weights for the clustering.

    ``feature_names``: names of the ``features`` columns (default by their count,
    :data:`DEFAULT_NAMES`); ``drop``: attribute groups not to use. After each
    :meth:`edge_weights` call, ``last_attributes`` holds the attribute groups used.
    """

    name = "boundary"
    mode = "boundary"

    def __init__(self, prior: BoundaryPrior, feature_names=None, drop: Sequence[str] = ()):
        self.prior = prior
        self.feature_names = None if feature_names is None else tuple(feature_names)
        self.drop = tuple(drop)
        self.last_attributes: tuple[str, ...] = ()

    def edge_weights(self, graph: VoxelGraph, config: Optional[SegmentConfig] = None):
        """(edge weights (E,), boundary_exponent) for :func:`overseg.pipeline.cluster`."""
        inp = edge_inputs(
            graph.descriptors, graph.layout, graph.local, graph.neighbors, graph.edges,
            graph.voxel_size, graph.features, self.feature_names, self.drop,
        )  # fmt: skip
        self.last_attributes = inp.present
        p = self.prior.probability(inp.x)
        return self.prior.edge_weights(p), float(self.prior.boundary_exponent)

    def __repr__(self) -> str:
        return f"BoundaryProvider(gamma={self.prior.gamma}, b={self.prior.boundary_exponent})"


def boundary_provider(model: Any) -> BoundaryProvider:
    """The provider factory registered as ``"boundary"`` in :mod:`overseg.providers`."""
    return BoundaryProvider(load_prior(model))


providers.register_provider("boundary", boundary_provider)
