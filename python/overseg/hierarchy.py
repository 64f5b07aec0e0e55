"""Nested superpoint levels from one agglomeration: coarser levels continue the greedy.

The merge key of :func:`overseg.ops.cluster_superpoints` depends only on the two regions'
masses, weighted mean features and shared boundary weight. A region of the greedy is
therefore fully described by (summed weight, weighted mean, boundaries to its neighbours),
and continuing the exact greedy from a partition with S regions is the same as running the
exact greedy on the *contracted* graph of that partition: one node per region with its mean
feature and summed weight, one edge per pair of adjacent regions with the summed weight of
the edges joining them (:func:`contract`). Region ids of the kernel are numbered by smallest
member node, and so are the contracted nodes, so ties break in the same order too.

:func:`nest` runs that continuation level after level (finest to coarsest): every level is a
union of regions of the one before (nested by construction), every region stays connected,
and each level has exactly its count unless the graph has more connected components. The
cost after the first level is one pass over the edges per level plus a greedy on a graph of
S nodes.

The input of :func:`nest` is a :class:`RegionGraph`: anything that can provide node
statistics (summed weights, weighted mean features) and weighted region adjacency can be
nested, e.g. the contracted voxel graph of one :func:`overseg.segment` run or a superpoint
graph stitched from tiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from . import ops
from .errors import InputError
from .validation import (
    as_array,
    as_edges,
    as_float_matrix,
    as_index_array,
    as_list,
    as_weights,
    check_count,
    check_nonnegative,
    check_threads,
    describe,
)
from .voxel_graph import GraphFields, VoxelGraph

__all__ = [
    "RegionGraph",
    "Level",
    "Hierarchy",
    "contract",
    "region_graph_from_sums",
    "nest",
    "nest_voxels",
    "level_scales",
    "check_counts",
    "check_regularizations",
    "compose",
]

#: edges processed per chunk in :func:`contract` (bounds the temporaries at ~100 MB)
CONTRACT_CHUNK = 1 << 22


@dataclass
class RegionGraph:
    """Weighted region adjacency with per-region statistics.

    Attributes
    ----------
    features : (S, C) float64
        Weighted mean feature of each region.
    weights : (S,) float64
        Summed node weight of each region (> 0).
    edges : (K, 2) int64
        Unique pairs ``(a, b)``, ``a < b``, of adjacent regions, sorted.
    boundary : (K,) float64
        Summed weight of the node edges joining ``a`` and ``b`` (1 per edge by default):
        the ``s_ab`` of the merge key.
    """

    features: np.ndarray
    weights: np.ndarray
    edges: np.ndarray
    boundary: np.ndarray

    def __len__(self) -> int:
        return int(len(self.weights))

    def __post_init__(self) -> None:
        self.features = as_float_matrix(self.features, "features").astype(np.float64, copy=False)
        s = len(self.features)
        self.weights = np.asarray(as_array(self.weights, "weights"), dtype=np.float64)
        if self.weights.shape != (s,):
            raise InputError(
                f"weights: expected shape ({s},) (one per region), got {describe(self.weights)}"
            )
        if s and not (np.isfinite(self.weights).all() and (self.weights > 0).all()):
            raise InputError("weights: expected finite values > 0")
        self.edges = as_edges(self.edges, "edges", n_nodes=s)
        self.boundary = np.asarray(as_array(self.boundary, "boundary"), dtype=np.float64)
        if self.boundary.shape != (len(self.edges),):
            raise InputError(
                f"boundary: expected shape ({len(self.edges)},) (one per edge), "
                f"got {describe(self.boundary)}"
            )
        if len(self.boundary) and not (
            np.isfinite(self.boundary).all() and (self.boundary >= 0).all()
        ):
            raise InputError("boundary: expected finite values >= 0")


@dataclass
class Level:
    """One level of a hierarchy returned by ``segment(..., return_details=True)``.

    Attributes
    ----------
    labels : (N,) int64
        Superpoint id of every input point, 0..S-1 (numbered by smallest member voxel).
    voxel_labels : (M,) int64
        Superpoint id of every voxel.
    centroids : (S, 3) float64
        Mean input coordinate of each superpoint's points.
    sizes : (S,) int64
        Points per superpoint.
    parent : (S,) int64 or None
        Id of each superpoint in the next (coarser) level; None for the coarsest.
    n_superpoints : int
        S.
    target : int or None
        The requested count (None for a regularization level).
    regularization : float or None
        The requested stopping key (None for a count level).
    """

    labels: np.ndarray
    voxel_labels: np.ndarray
    centroids: np.ndarray
    sizes: np.ndarray
    parent: np.ndarray | None
    n_superpoints: int
    target: int | None = None
    regularization: float | None = None

    def __len__(self) -> int:
        return int(len(self.labels))


@dataclass
class Hierarchy(GraphFields):
    """Nested levels of one :func:`overseg.segment` run, finest first (``return_details=True``).

    ``levels[l + 1]`` is a union of ``levels[l]`` superpoints: ``levels[l].parent`` maps one
    onto the other, and
    ``levels[l + 1].voxel_labels == levels[l].parent[levels[l].voxel_labels]``.
    ``graph`` is the run's :class:`overseg.voxel_graph.VoxelGraph`, shared by the levels;
    ``voxel_inverse``, ``voxel_centroids``, ``voxel_counts``, ``edges``, ``voxel_size`` and
    ``origin`` read it, as on :class:`overseg.Segmentation`.
    """

    levels: list
    graph: VoxelGraph
    mode: str
    timings: dict
    cpu_timings: dict
    config: Any = None

    @property
    def labels(self) -> list:
        """Per-level (N,) point ids, finest first."""
        return [lv.labels for lv in self.levels]

    @property
    def n_superpoints(self) -> list:
        return [lv.n_superpoints for lv in self.levels]

    def __len__(self) -> int:
        return int(len(self.voxel_inverse))

    @classmethod
    def from_segmentations(
        cls,
        segs: Sequence[Any],
        parents: Sequence[np.ndarray],
        targets: Sequence[Any],
        regularizations: Sequence[Any],
    ) -> "Hierarchy":
        """One :class:`Level` per single-level result (sharing one voxel graph)."""
        first = segs[0]
        levels = [
            Level(
                labels=sg.labels,
                voxel_labels=sg.voxel_labels,
                centroids=sg.centroids,
                sizes=sg.sizes,
                parent=parents[lvl] if lvl < len(parents) else None,
                n_superpoints=sg.n_superpoints,
                target=targets[lvl],
                regularization=regularizations[lvl],
            )
            for lvl, sg in enumerate(segs)
        ]
        return cls(
            levels=levels,
            graph=first.graph,
            mode=first.mode,
            timings=first.timings,
            cpu_timings=first.cpu_timings,
            config=getattr(first, "config", None),
        )


def _labels(labels: Any, n: int) -> tuple[np.ndarray, int]:
    lab = as_array(labels, "labels")
    if lab.shape != (n,) or not (np.issubdtype(lab.dtype, np.integer) or lab.size == 0):
        raise InputError(f"labels: expected ({n},) integer ids (one per node), got {describe(lab)}")
    lab = lab.astype(np.int64, copy=False)
    if n == 0:
        return lab, 0
    lo, hi = int(lab.min()), int(lab.max())
    if lo < 0:
        raise InputError(f"labels: expected ids >= 0, found {lo}")
    s = hi + 1
    if np.bincount(lab, minlength=s).min() == 0:
        raise InputError("labels: expected consecutive ids 0..S-1 (some id in between has no node)")
    return lab, s


def contract(
    edges: Any,
    labels: Any,
    features: Any,
    weights: Any = None,
    edge_weights: Any = None,
) -> RegionGraph:
    """The region graph of a partition of a node graph.

    Parameters
    ----------
    edges : (E, 2) integer array
        Node graph (direction, duplicates and self-loops allowed, as for
        :func:`overseg.ops.cluster_superpoints`; duplicates add up in the boundary).
    labels : (N,) integer array
        Region id of every node, 0..S-1, every id used.
    features : (N, C) float array
    weights : (N,) positive floats, optional (default 1)
    edge_weights : (E,) non-negative floats, optional (default 1)

    Returns
    -------
    RegionGraph
        Weighted means (float64), summed weights, unique sorted region pairs and the summed
        weight of the node edges between them (edges inside one region are dropped).
    """
    feats = as_float_matrix(features, "features")
    n = len(feats)
    lab, s = _labels(labels, n)
    e = (
        edges
        if isinstance(edges, np.ndarray) and edges.dtype in (np.int32, np.int64) and edges.ndim == 2
        else None
    )
    if e is None or e.shape[1] != 2 or (len(e) and (int(e.min()) < 0 or int(e.max()) >= n)):
        e = as_edges(edges, "edges", n_nodes=n)
    w = np.ones(n) if weights is None else as_weights(weights, "weights", n, "node", positive=True)
    ew = None
    if edge_weights is not None:
        ew = as_weights(edge_weights, "edge_weights", len(e), "edge", positive=False)

    mass = np.bincount(lab, weights=w, minlength=s)
    mean = np.empty((s, feats.shape[1]), dtype=np.float64)
    for c in range(feats.shape[1]):
        mean[:, c] = np.bincount(lab, weights=w * feats[:, c], minlength=s)
    mean /= np.maximum(mass, np.finfo(np.float64).tiny)[:, None]

    # region pairs of the edges that cross a boundary, chunk by chunk (the node graph can
    # be ~10x the node count); region ids fit in int32 whenever node ids do
    lab_small = lab.astype(np.int32) if s < 2**31 else lab
    keys, kw = [], []
    for b in range(0, len(e), CONTRACT_CHUNK):
        ec = e[b : b + CONTRACT_CHUNK]
        la = lab_small[ec[:, 0]]
        lb = lab_small[ec[:, 1]]
        cross = la != lb
        la, lb = la[cross].astype(np.int64), lb[cross].astype(np.int64)
        keys.append(np.minimum(la, lb) * s + np.maximum(la, lb))
        if ew is not None:
            kw.append(ew[b : b + CONTRACT_CHUNK][cross])
    allkeys = np.concatenate(keys) if keys else np.zeros(0, dtype=np.int64)
    uniq, inv = np.unique(allkeys, return_inverse=True)
    bnd = np.bincount(
        inv.reshape(-1),
        weights=np.concatenate(kw) if ew is not None and kw else None,
        minlength=len(uniq),
    )
    pairs = (
        np.stack([uniq // max(s, 1), uniq % max(s, 1)], axis=1)
        if len(uniq)
        else np.zeros((0, 2), dtype=np.int64)
    )
    return RegionGraph(features=mean, weights=mass, edges=pairs, boundary=bnd.astype(np.float64))


def region_graph_from_sums(
    region_ids: Any,
    weights: Any,
    weighted_feature_sums: Any,
    pairs: Any,
    boundary: Any = None,
    *,
    n_regions: int | None = None,
) -> RegionGraph:
    """A :class:`RegionGraph` from partial sums, e.g. one contribution per tile of a tiled run.

    Parameters
    ----------
    region_ids : (K,) integer array
        Global region id of each contribution (repeats add up: a region cut by tile borders
        has one row per tile).
    weights : (K,) floats > 0
        Summed node weight of the contribution.
    weighted_feature_sums : (K, C) floats
        ``sum(w_i f_i)`` over the contribution's nodes.
    pairs : (P, 2) integer array
        Adjacent region pairs, any direction, repeats add up (one row per node edge, or
        per tile with the tile's count in ``boundary``); self-pairs are dropped.
    boundary : (P,) floats >= 0, optional
        Boundary weight of each row (default 1).
    n_regions : int, optional
        Number of regions (default ``max(region_ids) + 1``); every id must have a contribution.
    """
    ids = as_array(region_ids, "region_ids")
    if ids.ndim != 1 or not (np.issubdtype(ids.dtype, np.integer) or ids.size == 0):
        raise InputError(f"region_ids: expected (K,) integer ids, got {describe(ids)}")
    ids = ids.astype(np.int64, copy=False)
    k = len(ids)
    if k and int(ids.min()) < 0:
        raise InputError("region_ids: expected ids >= 0")
    s = int(n_regions) if n_regions is not None else (int(ids.max()) + 1 if k else 0)
    if k and int(ids.max()) >= s:
        raise InputError(f"region_ids: expected ids < n_regions={s}")
    w = np.asarray(as_array(weights, "weights"), dtype=np.float64)
    if w.shape != (k,):
        raise InputError(f"weights: expected shape ({k},), got {describe(w)}")
    fs = as_float_matrix(weighted_feature_sums, "weighted_feature_sums").astype(
        np.float64, copy=False
    )
    if len(fs) != k:
        raise InputError(f"weighted_feature_sums: expected {k} rows, got {describe(fs)}")
    mass = np.bincount(ids, weights=w, minlength=s)
    if s and not (mass > 0).all():
        raise InputError("region_ids: every region needs a contribution with a positive weight")
    mean = np.stack(
        [np.bincount(ids, weights=fs[:, c], minlength=s) for c in range(fs.shape[1])], axis=1
    )
    mean = mean.reshape(s, fs.shape[1]) / np.maximum(mass, np.finfo(np.float64).tiny)[:, None]
    pr = as_edges(pairs, "pairs", n_nodes=s)
    b = (
        np.ones(len(pr))
        if boundary is None
        else np.asarray(as_array(boundary, "boundary"), dtype=np.float64)
    )
    if b.shape != (len(pr),):
        raise InputError(f"boundary: expected shape ({len(pr)},), got {describe(b)}")
    keep = pr[:, 0] != pr[:, 1]
    pr, b = pr[keep], b[keep]
    key = np.minimum(pr[:, 0], pr[:, 1]) * max(s, 1) + np.maximum(pr[:, 0], pr[:, 1])
    uniq, inv = np.unique(key, return_inverse=True)
    bnd = np.bincount(inv.reshape(-1), weights=b, minlength=len(uniq))
    edges = (
        np.stack([uniq // max(s, 1), uniq % max(s, 1)], axis=1)
        if len(uniq)
        else np.zeros((0, 2), dtype=np.int64)
    )
    return RegionGraph(features=mean, weights=mass, edges=edges, boundary=bnd)


def check_counts(counts: Any, name: str = "n_superpoints") -> list[int]:
    """Validated superpoint counts of a hierarchy: positive integers, strictly decreasing.

    Levels are given finest first and are not reordered (``labels[l]`` belongs to
    ``counts[l]``): an unsorted or repeated list is refused rather than silently sorted.
    """
    if (
        isinstance(counts, (str, bytes))
        or not isinstance(counts, Sequence)
        and not isinstance(counts, np.ndarray)
    ):
        raise InputError(f"{name}: expected a sequence of positive integers, got {counts!r}")
    out = [check_count(c, f"{name}[{i}]") for i, c in enumerate(counts)]
    if not out:
        raise InputError(f"{name}: expected at least one count, got an empty list")
    if any(b >= a for a, b in zip(out, out[1:])):
        raise InputError(
            f"{name}: expected strictly decreasing counts, finest level first "
            f"(e.g. [20000, 4000, 1000]), got {out!r}"
        )
    return out


def check_regularizations(values: Any, name: str = "regularization") -> list[float]:
    """Validated regularizations of a hierarchy: finite, >= 0, strictly increasing (finest
    first)."""
    if (
        isinstance(values, (str, bytes))
        or not isinstance(values, Sequence)
        and not isinstance(values, np.ndarray)
    ):
        raise InputError(f"{name}: expected a sequence of numbers >= 0, got {values!r}")
    out = [check_nonnegative(v, f"{name}[{i}]") for i, v in enumerate(values)]
    if not out:
        raise InputError(f"{name}: expected at least one value, got an empty list")
    if any(b <= a for a, b in zip(out, out[1:])):
        raise InputError(
            f"{name}: expected strictly increasing values, finest level first, got {out!r}"
        )
    return out


def nest(
    graph: RegionGraph,
    n_superpoints: Sequence[int] | None = None,
    regularization: Sequence[float] | None = None,
    *,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    boundary_exponent: float = 0.0,
    coarsen: float | None = None,
    feature_scales: Sequence[Any] | None = None,
    threads: int = 0,
) -> list[np.ndarray]:
    """Coarser and coarser partitions of a region graph, each a union of the previous one.

    Level ``l`` runs :func:`overseg.ops.cluster_superpoints` on the contracted graph of
    level ``l - 1`` (level -1 being ``graph`` itself) with the target ``n_superpoints[l]``
    or the stopping key ``regularization[l]``: with ``coarsen=None`` this is exactly the
    continuation of the greedy that produced ``graph``'s regions (see the module
    docstring). Two remarks: with ``size_exponent != 0`` the size reference ``w_ref`` is
    total weight / target as in a separate run (with ``regularization`` levels: / the
    region count of the level below); ``coarsen`` (the kernel's parallel pre-phase) only
    acts where a level has more than ``coarsen`` x its target regions, and makes the result
    differ slightly from the exact continuation.

    Parameters
    ----------
    graph : RegionGraph
    n_superpoints : strictly decreasing positive integers, optional
    regularization : strictly increasing numbers >= 0, optional (exactly one of the two)
    size_exponent, boundary_weight, boundary_exponent : the merge-key knobs, as in
        :func:`overseg.ops.cluster_superpoints` (use the values of the finer run).
    coarsen : float, optional
    feature_scales : one (C,) multiplier (or None) per level, optional
        Level ``l`` clusters ``features * feature_scales[l]`` (the contracted means are
        kept unscaled). E.g. :func:`overseg.segment` weakens its xyz columns at coarser
        levels as a separate run at that count would; all ones = the exact continuation.
    threads : int

    Returns
    -------
    list of (S_{l-1},) int64
        ``parents[l][i]``: the level-``l`` region that region ``i`` of level ``l - 1``
        belongs to (``parents[0]`` maps the nodes of ``graph``), ids 0..S_l-1 numbered by
        smallest member node.
    """
    if not isinstance(graph, RegionGraph):
        raise InputError(f"graph: expected a RegionGraph, got {type(graph).__name__}")
    if (n_superpoints is None) == (regularization is None):
        raise InputError(
            "n_superpoints/regularization: expected exactly one of them (a list per level)"
        )
    stops: list[tuple[int | None, float | None]]
    if n_superpoints is not None:
        stops = [(c, None) for c in check_counts(n_superpoints)]
    else:
        stops = [(None, r) for r in check_regularizations(regularization)]
    threads = check_threads(threads)
    c = graph.features.shape[1]
    scales: list[np.ndarray | None] = [None] * len(stops)
    if feature_scales is not None:
        if len(feature_scales) != len(stops):
            raise InputError(
                f"feature_scales: expected one entry per level ({len(stops)}), "
                f"got {len(feature_scales)}"
            )
        for lvl, fs in enumerate(feature_scales):
            if fs is None:
                continue
            arr = np.asarray(as_array(fs, "feature_scales"), dtype=np.float64)
            if arr.shape != (c,) or not np.isfinite(arr).all():
                raise InputError(
                    f"feature_scales[{lvl}]: expected {c} finite multipliers, got {describe(arr)}"
                )
            scales[lvl] = arr
    parents = []
    g = graph
    for (target, reg), scale in zip(stops, scales):
        n = len(g)
        if n == 0:
            parents.append(np.zeros(0, dtype=np.int64))
            continue
        lab = ops.cluster_superpoints(
            g.edges,
            g.features if scale is None else g.features * scale,
            weights=g.weights,
            edge_weights=g.boundary,
            n_superpoints=min(target, n) if target is not None else None,
            regularization=reg,
            size_exponent=size_exponent,
            boundary_weight=boundary_weight,
            boundary_exponent=boundary_exponent,
            coarsen=coarsen,
            threads=threads,
        )
        lab = np.asarray(lab, dtype=np.int64)
        parents.append(lab)
        g = contract(g.edges, lab, g.features, g.weights, g.boundary)
    return parents


def compose(labels: np.ndarray, parents: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Per-level ids of the nodes of ``labels``: ``[labels, parents[0][labels], ...]``."""
    out = [as_index_array(labels, "labels", low=0)]
    for i, p in enumerate(as_list(parents, "parents", "a list of parent arrays")):
        name = f"parents[{i}]"
        parent = as_index_array(p, name, low=0)
        if out[-1].size and int(out[-1].max()) >= len(parent):
            raise InputError(
                f"{name}: expected one id per region of the level below "
                f"({int(out[-1].max()) + 1}), got {describe(parent)}"
            )
        out.append(parent[out[-1]])
    return out


def level_scales(
    n_features: int, xyz_columns: slice | None, n_superpoints: Sequence[int]
) -> list[np.ndarray] | None:
    """``feature_scales`` of :func:`nest` for the levels after the first of ``n_superpoints``.

    Level ``l`` multiplies the xyz columns (those holding ``xyz / spatial_scale`` of the
    finest level) by ``sqrt(count_l / count_0)``: the spatial scale a separate run at
    ``count_l`` would use (its expected superpoint side). None without xyz columns.
    """
    check_count(n_features, "n_features", minimum=0)
    if xyz_columns is not None and not isinstance(xyz_columns, slice):
        raise InputError(f"xyz_columns: expected a slice or None, got {describe(xyz_columns)}")
    check_counts(n_superpoints)
    if xyz_columns is None:
        return None
    scales = []
    for c in n_superpoints[1:]:
        sc = np.ones(n_features)
        sc[xyz_columns] = math.sqrt(c / n_superpoints[0])
        scales.append(sc)
    return scales


def nest_voxels(
    edges: np.ndarray,
    descriptors: np.ndarray,
    weights: np.ndarray,
    finest: np.ndarray,
    n_superpoints: Sequence[int] | None = None,
    regularization: Sequence[float] | None = None,
    *,
    xyz_columns: slice | None = None,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    threads: int = 0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """All levels of :func:`overseg.segment` from its finest voxel labels.

    ``n_superpoints`` / ``regularization``: every level's count (or key), finest first;
    ``finest`` is the clustering at the first one. ``xyz_columns``: the descriptor columns
    holding ``xyz / spatial_scale``; with counts, level ``l`` multiplies them by
    ``sqrt(count_l / count_0)``, which gives the spatial scale a separate run at
    ``count_l`` would use (its expected superpoint side). Every coarser level is the exact
    greedy on the contracted graph of the level before.

    Returns (voxel labels per level, finest included; parents of every level but the last).
    """
    if n_superpoints is not None:
        check_counts(n_superpoints)
    elif regularization is not None:
        check_regularizations(regularization)
    finest = as_index_array(finest, "finest", low=0)
    stops = n_superpoints if n_superpoints is not None else regularization
    if stops is None or len(stops) < 2:
        return [finest], []
    graph = contract(edges, finest, descriptors, weights)
    scales = (
        None
        if n_superpoints is None
        else level_scales(graph.features.shape[1], xyz_columns, n_superpoints)
    )
    parents = nest(
        graph,
        None if n_superpoints is None else n_superpoints[1:],
        None if regularization is None else regularization[1:],
        size_exponent=size_exponent,
        boundary_weight=boundary_weight,
        feature_scales=scales,
        threads=threads,
    )
    return compose(finest, parents), parents
