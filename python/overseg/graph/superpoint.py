"""The :class:`SuperpointGraph` type, its feature tables and its ``.npz`` file
(:func:`save_graphs`, :func:`load_graphs`); built by :mod:`overseg.graph.build`."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path
from ..validation import as_list, as_path

__all__ = ["SuperpointGraph", "save_graphs", "load_graphs", "NODE_FEATURES", "EDGE_FEATURES"]

#: columns of :meth:`SuperpointGraph.node_features` (then one column per attribute)
NODE_FEATURES = (
    "centroid_x",
    "centroid_y",
    "centroid_z",
    "log_size",
    "extent_x",
    "extent_y",
    "extent_z",
    "linearity",
    "planarity",
    "scattering",
    "verticality",
    "normal_x",
    "normal_y",
    "normal_z",
)
#: columns of :meth:`SuperpointGraph.edge_features`
EDGE_FEATURES = (
    "log_boundary_size",
    "centroid_offset_x",
    "centroid_offset_y",
    "centroid_offset_z",
    "offset_mean_x",
    "offset_mean_y",
    "offset_mean_z",
    "offset_std_x",
    "offset_std_y",
    "offset_std_z",
    "log_size_ratio",
    "normal_angle",
)

_NPZ_VERSION = 1


@dataclass
class SuperpointGraph:
    """One level of superpoints as a graph (all numpy arrays).

    Attributes
    ----------
    centroid : (S, 3) float64
        Mean point coordinate (input frame).
    size : (S,) int64
        Points per superpoint.
    extent : (S, 3) float64
        Axis-aligned bounding box size of the points.
    eigenvalues : (S, 3) float64
        ``l1 >= l2 >= l3`` of the population covariance of the points.
    linearity, planarity, scattering, verticality : (S,) float64
        Eigen-features of the covariance, as in :func:`overseg.ops.geometric_features`
        (a superpoint without extent: 0, 0, 1, 0).
    normal : (S, 3) float64
        Unit eigenvector of ``l3``, ``n_z >= 0`` (``(0, 0, 1)`` without extent).
    attributes : (S, C) float64
        Mean of each per-point attribute (C = 0 when none were given).
    attribute_names : tuple of str
    majority_label : (S,) int64 or None
        Most frequent label among the superpoint's labelled points (labels >= 0; ties to
        the smallest label; -1 when none is labelled). None when no labels were given.
    majority_share : (S,) float64 or None
        Share of the labelled points that carry the majority label (0 when none).
    edge_index : (2, E) int64
        Directed edges ``src -> dst``, both directions of every adjacent pair, sorted by
        (src, dst).
    boundary_size : (E,) int64
        Node-graph edges joining the two superpoints.
    centroid_offset : (E, 3) float64
    offset_mean, offset_std : (E, 3) float64
        Mean and population standard deviation of the boundary offsets (per axis).
    size_ratio : (E,) float64
        ``size[dst] / size[src]``.
    normal_angle : (E,) float64
        Angle between the unoriented normals, radians in [0, pi/2].
    parent : (S,) int64 or None
        Id of each superpoint in the next coarser level (None for the coarsest or a single
        level).
    level : int
        0 = finest.
    """

    centroid: np.ndarray
    size: np.ndarray
    extent: np.ndarray
    eigenvalues: np.ndarray
    linearity: np.ndarray
    planarity: np.ndarray
    scattering: np.ndarray
    verticality: np.ndarray
    normal: np.ndarray
    attributes: np.ndarray
    attribute_names: tuple
    majority_label: np.ndarray | None
    majority_share: np.ndarray | None
    edge_index: np.ndarray
    boundary_size: np.ndarray
    centroid_offset: np.ndarray
    offset_mean: np.ndarray
    offset_std: np.ndarray
    size_ratio: np.ndarray
    normal_angle: np.ndarray
    parent: np.ndarray | None = None
    level: int = 0

    @property
    def n_superpoints(self) -> int:
        return int(len(self.size))

    @property
    def n_edges(self) -> int:
        """Directed edges (twice the number of adjacent pairs)."""
        return int(self.edge_index.shape[1])

    def __len__(self) -> int:
        return self.n_superpoints

    def node_features(self, *, center: bool = True) -> tuple[np.ndarray, tuple]:
        """(S, F) float32 matrix of :data:`NODE_FEATURES` then the attribute means, and the names.

        ``center``: centroids relative to the mean centroid (large UTM coordinates would
        lose precision in float32 and mean nothing to a model).
        """
        cen = self.centroid - (self.centroid.mean(axis=0) if center and len(self.centroid) else 0.0)
        cols = [
            cen,
            np.log(np.maximum(self.size, 1))[:, None],
            self.extent,
            np.stack([self.linearity, self.planarity, self.scattering, self.verticality], axis=1),
            self.normal,
            self.attributes,
        ]
        x = np.concatenate(
            [np.asarray(c, dtype=np.float64).reshape(len(self.size), -1) for c in cols], axis=1
        )
        return x.astype(np.float32), NODE_FEATURES + tuple(self.attribute_names)

    def edge_features(self) -> tuple[np.ndarray, tuple]:
        """(E, 12) float32 matrix of :data:`EDGE_FEATURES` (log boundary size, log size ratio)."""
        e = self.n_edges
        cols = [
            np.log(np.maximum(self.boundary_size, 1))[:, None],
            self.centroid_offset,
            self.offset_mean,
            self.offset_std,
            np.log(self.size_ratio)[:, None] if e else np.zeros((0, 1)),
            self.normal_angle[:, None],
        ]
        x = np.concatenate([np.asarray(c, dtype=np.float64).reshape(e, -1) for c in cols], axis=1)
        return x.astype(np.float32), EDGE_FEATURES

    def to_dict(self, prefix: str = "") -> dict[str, np.ndarray]:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if f.name == "attribute_names":
                v = np.asarray(list(v), dtype=str)
            out[prefix + f.name] = np.asarray(v)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, np.ndarray], prefix: str = "") -> "SuperpointGraph":
        kw: dict[str, Any] = {}
        for f in fields(cls):
            key = prefix + f.name
            if key not in d:
                if f.name in ("majority_label", "majority_share", "parent"):
                    kw[f.name] = None
                    continue
                raise InputError(f"graph file: missing array {key!r}")
            v = d[key]
            if f.name == "attribute_names":
                v = tuple(str(s) for s in v.tolist())
            elif f.name == "level":
                v = int(v)
            kw[f.name] = v
        return cls(**kw)

    def save(self, path: str | os.PathLike) -> None:
        """Write this graph to ``path`` (``.npz``); :func:`load_graphs` reads it back."""
        save_graphs(path, [self])

    def to_pyg(self, *, center: bool = True) -> Any:
        """A ``torch_geometric.data.Data``: ``x`` (node features), ``edge_index``,
        ``edge_attr``, ``pos`` (centroids), ``size``, ``y`` (majority label, when known),
        ``parent`` (when known); ``x_names`` / ``edge_attr_names`` list the columns.

        Raises ImportError naming the extra when torch_geometric is not installed.
        """
        try:
            import torch
            from torch_geometric.data import Data
        except ImportError as exc:
            raise ImportError(
                f"SuperpointGraph.to_pyg needs torch_geometric ({exc}); install the extra: "
                "pip install 'overseg[pyg]'"
            ) from None
        x, xn = self.node_features(center=center)
        ea, en = self.edge_features()
        data = Data(
            x=torch.from_numpy(x),
            edge_index=torch.from_numpy(np.ascontiguousarray(self.edge_index, dtype=np.int64)),
            edge_attr=torch.from_numpy(ea),
            pos=torch.from_numpy(self.centroid.astype(np.float32)),
        )
        data.sp_size = torch.from_numpy(self.size.astype(np.int64))
        if self.majority_label is not None:
            data.y = torch.from_numpy(self.majority_label.astype(np.int64))
        if self.parent is not None:
            data.parent = torch.from_numpy(self.parent.astype(np.int64))
        data.x_names = list(xn)
        data.edge_attr_names = list(en)
        data.level = self.level
        return data


def save_graphs(path: str | os.PathLike, graphs: Sequence[SuperpointGraph]) -> None:
    """Write the levels of a hierarchy (or one graph) to one ``.npz`` (arrays ``level{l}/name``):
    a path (written atomically; ``.npz`` is added when missing) or an open binary file."""
    if not hasattr(path, "write"):
        as_path(path, "path", "a file name or an open binary file")
    graphs = as_list(graphs, "graphs", "a list of SuperpointGraph")
    d: dict[str, np.ndarray] = {
        "version": np.asarray(_NPZ_VERSION),
        "n_levels": np.asarray(len(graphs)),
    }
    for lvl, g in enumerate(graphs):
        if not isinstance(g, SuperpointGraph):
            raise InputError(f"graphs: expected SuperpointGraph items, got {type(g).__name__}")
        d.update(g.to_dict(prefix=f"level{lvl}/"))
    if hasattr(path, "write"):  # an open binary file (the caller makes the write atomic)
        np.savez_compressed(path, **d)
        return
    # np.savez_compressed adds ".npz" to a name without it; the atomic write keeps that rule
    target = os.fspath(path)
    if not target.endswith(".npz"):
        target += ".npz"
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **d)


def load_graphs(path: str | os.PathLike) -> list[SuperpointGraph]:
    """The graphs written by :func:`save_graphs` / :meth:`SuperpointGraph.save`, finest first."""
    if not hasattr(path, "read"):
        as_path(path, "path", "a file name or an open binary file")
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{os.fspath(path)}: not a superpoint graph .npz ({exc})") from None
    if "n_levels" not in d or int(d.get("version", -1)) != _NPZ_VERSION:
        raise InputError(
            f"{os.fspath(path)}: not a superpoint graph .npz written by overseg.graph.save_graphs"
        )
    return [
        SuperpointGraph.from_dict(d, prefix=f"level{lvl}/") for lvl in range(int(d["n_levels"]))
    ]
