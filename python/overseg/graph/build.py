"""Superpoint graphs from points and a node graph: additive statistics at the finest level,
aggregated through the parent maps of coarser levels (see :mod:`overseg.graph`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..errors import InputError
from ..validation import (
    as_array,
    as_edges,
    as_float_matrix,
    as_index_array,
    as_points,
    check_count,
    check_length,
    check_records,
    describe,
)
from .superpoint import SuperpointGraph

__all__ = [
    "superpoint_graph",
    "superpoint_graphs",
    "graphs_from_details",
    "partial_stats",
    "graphs_from_partials",
]

# ---------------------------------------------------------------- statistics


@dataclass
class _Stats:
    """Additive statistics of one level (coordinates relative to ``origin``)."""

    count: np.ndarray  # (S,) float64
    mean: np.ndarray  # (S, 3)
    m2: np.ndarray  # (S, 3, 3) centred second moments (sums)
    lo: np.ndarray  # (S, 3)
    hi: np.ndarray  # (S, 3)
    attr_sum: np.ndarray  # (S, C)
    hist_key: np.ndarray | None  # (H,) s * n_classes + class index, sorted unique
    hist_count: np.ndarray | None  # (H,)
    pairs: np.ndarray  # (K, 2) a < b
    pair_count: np.ndarray  # (K,)
    pair_sum: np.ndarray  # (K, 3) offsets from a's node to b's node
    pair_sq: np.ndarray  # (K, 3)


def _reduce_pairs(keys: np.ndarray, count: np.ndarray, dsum: np.ndarray, dsq: np.ndarray, s: int):
    uniq, inv = np.unique(keys, return_inverse=True)
    inv = inv.reshape(-1)
    k = len(uniq)
    cnt = np.bincount(inv, weights=count, minlength=k)
    ps = (
        np.stack([np.bincount(inv, weights=dsum[:, a], minlength=k) for a in range(3)], axis=1)
        if k
        else np.zeros((0, 3))
    )
    pq = (
        np.stack([np.bincount(inv, weights=dsq[:, a], minlength=k) for a in range(3)], axis=1)
        if k
        else np.zeros((0, 3))
    )
    pairs = np.stack([uniq // s, uniq % s], axis=1) if k else np.zeros((0, 2), dtype=np.int64)
    return pairs, cnt, ps, pq


def _node_stats(rel, point_sp, s, attributes, labels, n_classes):
    """Per-superpoint point statistics: count, mean, centred second moments, box, attribute
    sums and (with labels) the (superpoint, class) histogram; ``point_sp`` in 0..s-1."""
    count = np.bincount(point_sp, minlength=s).astype(np.float64)
    safe = np.maximum(count, 1.0)
    mean = (
        np.stack([np.bincount(point_sp, weights=rel[:, a], minlength=s) for a in range(3)], axis=1)
        / safe[:, None]
    )
    mean = mean.reshape(s, 3)
    d = rel - mean[point_sp]
    m2 = np.empty((s, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            m2[:, a, b] = m2[:, b, a] = np.bincount(
                point_sp, weights=d[:, a] * d[:, b], minlength=s
            )
    del d
    order = np.argsort(point_sp, kind="stable")
    starts = np.searchsorted(point_sp[order], np.arange(s))
    srt = rel[order]
    lo = np.minimum.reduceat(srt, starts, axis=0) if len(srt) else np.zeros((0, 3))
    hi = np.maximum.reduceat(srt, starts, axis=0) if len(srt) else np.zeros((0, 3))
    del srt, order
    c = 0 if attributes is None else attributes.shape[1]
    attr_sum = np.zeros((s, c))
    for j in range(c):
        attr_sum[:, j] = np.bincount(point_sp, weights=attributes[:, j], minlength=s)
    hist_key = hist_count = None
    if labels is not None:
        ok = labels >= 0
        keys = point_sp[ok] * n_classes + labels[ok]
        hist_key, hist_count = np.unique(keys, return_counts=True)
        hist_count = hist_count.astype(np.float64)
    return count, mean, m2, lo, hi, attr_sum, hist_key, hist_count


def _pair_stats(node_xyz: np.ndarray, node_sp: np.ndarray, edges: np.ndarray, s: int):
    """Node pairs across a boundary, each counted once, offsets oriented from the smaller
    superpoint id: (pairs a < b, count, offset sums, offset squares)."""
    u, v = edges[:, 0], edges[:, 1]
    la, lb = node_sp[u], node_sp[v]
    cross = (la != lb) & (u != v)
    u, v = u[cross], v[cross]
    m = len(node_sp)
    nkey = np.minimum(u, v).astype(np.int64) * m + np.maximum(u, v)
    if not (nkey[1:] > nkey[:-1]).all():  # sorted unique pairs (knn_graph's) need no hashing
        nkey = np.unique(nkey)
    u, v = nkey // max(m, 1), nkey % max(m, 1)
    la, lb = node_sp[u], node_sp[v]
    swap = la > lb
    a_node = np.where(swap, v, u)
    b_node = np.where(swap, u, v)
    delta = node_xyz[b_node] - node_xyz[a_node]
    pa, pb = np.minimum(la, lb), np.maximum(la, lb)
    return _reduce_pairs(pa * s + pb, np.ones(len(pa)), delta, delta * delta, max(s, 1))


def _finest_stats(
    rel: np.ndarray,
    point_sp: np.ndarray,
    s: int,
    node_xyz: np.ndarray,
    node_sp: np.ndarray,
    edges: np.ndarray,
    attributes: np.ndarray | None,
    labels: np.ndarray | None,
    n_classes: int,
) -> _Stats:
    nodes = _node_stats(rel, point_sp, s, attributes, labels, n_classes)
    if s and not (nodes[0] > 0).all():
        raise InputError(
            f"node_labels: superpoint {int(np.argmin(nodes[0]))} has no point "
            "(ids must be 0..S-1, each with points)"
        )
    return _Stats(*nodes, *_pair_stats(node_xyz, node_sp, edges, s))


def _group_nodes(st: _Stats, parent: np.ndarray, s: int, n_classes: int) -> tuple:
    """The node statistics of the groups ``parent`` maps the rows of ``st`` onto (Chan's
    pairwise update for the moments): a coarser level, or the tiles' rows of one superpoint."""
    count = np.bincount(parent, weights=st.count, minlength=s)
    safe = np.maximum(count, 1.0)
    mean = np.stack(
        [np.bincount(parent, weights=st.mean[:, a] * st.count, minlength=s) for a in range(3)],
        axis=1,
    )
    mean = mean.reshape(s, 3) / safe[:, None]
    dm = st.mean - mean[parent]
    within = st.m2 + st.count[:, None, None] * dm[:, :, None] * dm[:, None, :]
    m2 = np.empty((s, 3, 3))
    for a in range(3):
        for b in range(3):
            m2[:, a, b] = np.bincount(parent, weights=within[:, a, b], minlength=s)
    lo = np.full((s, 3), np.inf)
    hi = np.full((s, 3), -np.inf)
    np.minimum.at(lo, parent, st.lo)
    np.maximum.at(hi, parent, st.hi)
    attr_sum = np.zeros((s, st.attr_sum.shape[1]))
    for j in range(st.attr_sum.shape[1]):
        attr_sum[:, j] = np.bincount(parent, weights=st.attr_sum[:, j], minlength=s)
    hist_key = hist_count = None
    if st.hist_key is not None:
        keys = parent[st.hist_key // n_classes] * n_classes + st.hist_key % n_classes
        hist_key, inv = np.unique(keys, return_inverse=True)
        hist_count = np.bincount(inv.reshape(-1), weights=st.hist_count, minlength=len(hist_key))
    return count, mean, m2, lo, hi, attr_sum, hist_key, hist_count


def _coarser_stats(st: _Stats, parent: np.ndarray, n_classes: int) -> _Stats:
    s = int(parent.max()) + 1 if len(parent) else 0
    nodes = _group_nodes(st, parent, s, n_classes)
    pa, pb = parent[st.pairs[:, 0]], parent[st.pairs[:, 1]]
    keep = pa != pb
    pa, pb = pa[keep], pb[keep]
    sign = np.where(pa > pb, -1.0, 1.0)[:, None]
    pairs = _reduce_pairs(
        np.minimum(pa, pb) * s + np.maximum(pa, pb),
        st.pair_count[keep],
        st.pair_sum[keep] * sign,
        st.pair_sq[keep],
        max(s, 1),
    )
    return _Stats(*nodes, *pairs)


def _eigen_features(cov: np.ndarray, no_extent: np.ndarray):
    """linearity, planarity, scattering, verticality, normal, eigenvalues of (S, 3, 3) covariances.

    ``no_extent``: superpoints whose points all coincide (their covariance is round-off).
    """
    s = len(cov)
    lam, vec = np.linalg.eigh(cov) if s else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    lam = np.maximum(lam[:, ::-1], 0.0)  # l1 >= l2 >= l3
    vec = vec[:, :, ::-1]  # columns v1, v2, v3
    flat = no_extent | ~(lam[:, 0] > 0)
    sq = np.sqrt(lam)
    s1 = np.where(flat, 1.0, sq[:, 0])
    lin = np.where(flat, 0.0, (sq[:, 0] - sq[:, 1]) / s1)
    pla = np.where(flat, 0.0, (sq[:, 1] - sq[:, 2]) / s1)
    sca = np.where(flat, 1.0, sq[:, 2] / s1)
    u = np.einsum("sj,sij->si", lam, np.abs(vec))
    un = np.linalg.norm(u, axis=1)
    ver = np.where(flat | ~(un > 0), 0.0, np.abs(u[:, 2]) / np.where(un > 0, un, 1.0))
    n = vec[:, :, 2].copy()
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    flip = (n[:, 2] < 0) | ((n[:, 2] == 0) & ((n[:, 1] < 0) | ((n[:, 1] == 0) & (n[:, 0] < 0))))
    n[flip] *= -1.0
    n[flat] = (0.0, 0.0, 1.0)
    lam[flat] = 0.0
    return lin, pla, sca, ver, n, lam


def _majority(st: _Stats, s: int, n_classes: int, classes: np.ndarray):
    label = np.full(s, -1, dtype=np.int64)
    share = np.zeros(s)
    if st.hist_key is None or len(st.hist_key) == 0:
        return label, share
    sp = st.hist_key // n_classes
    cls = st.hist_key % n_classes
    order = np.lexsort(
        (cls, -st.hist_count, sp)
    )  # per superpoint: largest count, then smallest class
    sp_o = sp[order]
    first = order[np.r_[True, sp_o[1:] != sp_o[:-1]]]
    total = np.bincount(sp, weights=st.hist_count, minlength=s)
    label[sp[first]] = classes[cls[first]]
    share[sp[first]] = st.hist_count[first] / total[sp[first]]
    return label, share


def _graph_from_stats(
    st: _Stats,
    origin: np.ndarray,
    attribute_names: tuple,
    classes: np.ndarray | None,
    n_classes: int,
    level: int,
    parent: np.ndarray | None,
) -> SuperpointGraph:
    s = len(st.count)
    safe = np.maximum(st.count, 1.0)
    cov = st.m2 / safe[:, None, None]
    lin, pla, sca, ver, normal, lam = _eigen_features(cov, (st.hi <= st.lo).all(axis=1))
    maj = share = None
    if classes is not None:
        maj, share = _majority(st, s, n_classes, classes)
    a, b = st.pairs[:, 0], st.pairs[:, 1]
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    cnt = np.concatenate([st.pair_count, st.pair_count])[order]
    dsum = np.concatenate([st.pair_sum, -st.pair_sum])[order]
    dsq = np.concatenate([st.pair_sq, st.pair_sq])[order]
    dmean = dsum / np.maximum(cnt, 1.0)[:, None]
    dstd = np.sqrt(np.maximum(dsq / np.maximum(cnt, 1.0)[:, None] - dmean * dmean, 0.0))
    cos = np.abs(np.einsum("ij,ij->i", normal[src], normal[dst]))
    return SuperpointGraph(
        centroid=st.mean + origin,
        size=st.count.astype(np.int64),
        extent=(st.hi - st.lo) if s else np.zeros((0, 3)),
        eigenvalues=lam,
        linearity=lin,
        planarity=pla,
        scattering=sca,
        verticality=ver,
        normal=normal,
        attributes=st.attr_sum / safe[:, None],
        attribute_names=tuple(attribute_names),
        majority_label=maj,
        majority_share=share,
        edge_index=np.stack([src, dst]).astype(np.int64),
        boundary_size=np.rint(cnt).astype(np.int64),
        centroid_offset=st.mean[dst] - st.mean[src],
        offset_mean=dmean,
        offset_std=dstd,
        size_ratio=st.count[dst] / np.maximum(st.count[src], 1.0),
        normal_angle=np.arccos(np.clip(cos, 0.0, 1.0)),
        parent=parent,
        level=level,
    )


def _ids(x: Any, name: str, n: int, high: int | None = None) -> np.ndarray:
    arr = as_array(x, name)
    if arr.shape != (n,) or not (np.issubdtype(arr.dtype, np.integer) or arr.size == 0):
        raise InputError(f"{name}: expected ({n},) integer ids, got {describe(arr)}")
    arr = arr.astype(np.int64, copy=False)
    if n and (int(arr.min()) < 0 or (high is not None and int(arr.max()) >= high)):
        raise InputError(
            f"{name}: expected ids in [0, {high if high is not None else 'inf'}), "
            f"got range [{arr.min()}, {arr.max()}]"
        )
    return arr


def superpoint_graphs(
    xyz: Any,
    node_labels: Any,
    edges: Any,
    *,
    node_of_point: Any = None,
    node_xyz: Any = None,
    parents: Sequence[Any] = (),
    attributes: Any = None,
    attribute_names: Sequence[str] | None = None,
    labels: Any = None,
) -> list[SuperpointGraph]:
    """The superpoint graph of every level of a hierarchy (one level when ``parents`` is empty).

    Parameters
    ----------
    xyz : (N, 3) float array
        Point coordinates (any frame; float64 recommended for UTM).
    node_labels : (M,) integer array
        Finest-level superpoint id of every graph node, 0..S-1.
    edges : (E, 2) integer array
        Node graph (voxel adjacency of :func:`overseg.segment`); direction and duplicates
        do not matter (each node pair counts once).
    node_of_point : (N,) integer array, optional
        Node of every point (the voxel inverse); default: the nodes are the points.
    node_xyz : (M, 3) float array, optional
        Node coordinates for the boundary offsets (voxel centroids); default: the mean of
        the node's points.
    parents : sequence of integer arrays
        ``parents[l]``: id in level ``l + 1`` of each level-``l`` superpoint.
    attributes : (N,) or (N, C) float array, optional
        Per-point attributes averaged per superpoint.
    attribute_names : names of the attribute columns (default ``attr0``, ``attr1``, ...)
    labels : (N,) integer array, optional
        Semantic label per point (negative = unlabelled) for the majority label.

    Returns
    -------
    list of SuperpointGraph, finest first.
    """
    pts = as_points(xyz, "xyz")
    n = len(pts)
    if node_of_point is None:
        nop = np.arange(n, dtype=np.int64)
        m = n
    else:
        nop = _ids(node_of_point, "node_of_point", n)
        m = int(nop.max()) + 1 if n else 0
    nl = as_array(node_labels, "node_labels")
    if node_of_point is not None and len(nl) > m:
        m = len(nl)
    nl = _ids(nl, "node_labels", m)
    s = int(nl.max()) + 1 if m else 0
    e = as_edges(edges, "edges", n_nodes=m)
    origin = pts[0].astype(np.float64) if n else np.zeros(3)
    rel = pts.astype(np.float64) - origin
    if node_xyz is None:
        cnt = np.maximum(np.bincount(nop, minlength=m), 1)
        nxyz = (
            np.stack([np.bincount(nop, weights=rel[:, a], minlength=m) for a in range(3)], axis=1)
            / cnt[:, None]
        )
    else:
        nxyz = as_float_matrix(node_xyz, "node_xyz").astype(np.float64)
        if nxyz.shape != (m, 3):
            raise InputError(f"node_xyz: expected shape ({m}, 3), got {describe(nxyz)}")
        nxyz = nxyz - origin
    attr = None
    names: tuple = ()
    if attributes is not None:
        attr = as_array(attributes, "attributes")
        if attr.ndim == 1:
            attr = attr[:, None]
        attr = as_float_matrix(attr, "attributes").astype(np.float64)
        if len(attr) != n:
            raise InputError(f"attributes: expected one row per point ({n}), got {describe(attr)}")
        names = (
            tuple(attribute_names)
            if attribute_names is not None
            else tuple(f"attr{j}" for j in range(attr.shape[1]))
        )
        if len(names) != attr.shape[1]:
            raise InputError(f"attribute_names: expected {attr.shape[1]} names, got {len(names)}")
    classes = lab_idx = None
    n_classes = 1
    if labels is not None:
        lab = as_array(labels, "labels")
        if lab.shape != (n,) or not (np.issubdtype(lab.dtype, np.integer) or lab.size == 0):
            raise InputError(f"labels: expected ({n},) integer labels, got {describe(lab)}")
        lab = lab.astype(np.int64, copy=False)
        classes, lab_idx = np.unique(np.where(lab >= 0, lab, -1), return_inverse=True)
        lab_idx = lab_idx.reshape(-1)
        if len(classes) and classes[0] < 0:
            lab_idx = lab_idx - 1  # unlabelled -> -1
            classes = classes[1:]
        n_classes = max(len(classes), 1)
    pars = _check_parents(parents, s)
    st = _finest_stats(rel, nl[nop], s, nxyz, nl, e, attr, lab_idx, n_classes)
    return _graphs_of_levels(st, origin, names, classes, n_classes, pars)


def partial_stats(
    rel: np.ndarray,
    point_sp: np.ndarray,
    node_xyz: np.ndarray,
    node_sp: np.ndarray,
    edges: np.ndarray,
    *,
    attributes: np.ndarray | None = None,
    labels: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """One share (e.g. one tile's) of the finest-level statistics, in global superpoint ids.

    ``rel``/``point_sp``: coordinates (relative to an origin every share uses) and global
    id of the points the share owns (each point in exactly one share); ``node_xyz`` /
    ``node_sp``: every graph node the share sees (its own and its neighbours'), with
    ``edges`` the node edges the share counts (each edge of the global node graph in
    exactly one share). ``attributes`` (n, C) and ``labels`` (n,) (raw ids, negative =
    unlabelled) belong to the owned points. :func:`graphs_from_partials` combines the
    shares exactly as one :func:`superpoint_graphs` call over all points would see them.
    """
    # shape and dtype checks only (no pass over the owned points): a share can be large
    rel = as_points(rel, "rel", finite=False)
    point_sp = as_index_array(point_sp, "point_sp", length=len(rel))
    node_xyz = as_points(node_xyz, "node_xyz", finite=False)
    node_sp = as_index_array(node_sp, "node_sp", length=len(node_xyz), low=0)
    edges = as_edges(edges, "edges", n_nodes=len(node_xyz))
    if attributes is not None:
        attributes = as_float_matrix(attributes, "attributes", finite=False)
        check_length(attributes, len(rel), "attributes")
    if labels is not None:
        labels = as_index_array(labels, "labels", length=len(rel))
    ids, compact = np.unique(point_sp, return_inverse=True)
    compact = compact.reshape(-1)
    k = len(ids)
    count, mean, m2, lo, hi, attr_sum, _, _ = _node_stats(rel, compact, k, attributes, None, 1)
    out = {
        "ids": ids.astype(np.int64),
        "count": count,
        "mean": mean,
        "m2": m2,
        "lo": lo,
        "hi": hi,
        "attr_sum": attr_sum,
    }
    if labels is not None:
        ok = labels >= 0
        sp_ok, lab_ok = point_sp[ok].astype(np.int64), labels[ok].astype(np.int64)
        span = int(lab_ok.max()) + 1 if len(lab_ok) else 1
        # one int64 key per (superpoint, label): a 1-D unique is ~40x faster than rows (axis=0)
        key, hc = np.unique(sp_ok * span + lab_ok, return_counts=True)
        out.update(hist_sp=key // span, hist_label=key % span, hist_count=hc.astype(np.float64))
    s = int(node_sp.max()) + 1 if len(node_sp) else 1
    pairs, pc, ps, pq = _pair_stats(node_xyz, node_sp, edges, s)
    out.update(pairs=pairs.astype(np.int64), pair_count=pc, pair_sum=ps, pair_sq=pq)
    return out


#: the arrays of every :func:`partial_stats` share that :func:`graphs_from_partials` reads
PARTIAL_KEYS = (
    "ids", "count", "mean", "m2", "lo", "hi", "attr_sum", "pairs", "pair_count", "pair_sum",
    "pair_sq",
)  # fmt: skip


def graphs_from_partials(
    parts: Sequence[dict],
    n_superpoints: int,
    *,
    origin: Any,
    parents: Sequence[Any] = (),
    attribute_names: Sequence[str] | None = None,
) -> list[SuperpointGraph]:
    """The superpoint graphs of every level from :func:`partial_stats` shares (finest first).

    ``n_superpoints``: S of the finest level (every id 0..S-1 needs points in some share);
    ``origin``: what the shares' coordinates are relative to; ``parents`` as for
    :func:`superpoint_graphs`.
    """
    s = check_count(n_superpoints, "n_superpoints", minimum=0)
    parts = check_records(parts, "parts", PARTIAL_KEYS, "a list of partial_stats() results")
    cat = {
        k: np.concatenate([p[k] for p in parts]) if parts else None
        for k in ("ids", "count", "mean", "m2", "lo", "hi")
    }
    if not parts:
        raise InputError("parts: expected at least one share of statistics")
    ids = cat["ids"].astype(np.int64)
    if len(ids) and (int(ids.min()) < 0 or int(ids.max()) >= s):
        raise InputError(f"parts: superpoint ids outside [0, {s})")
    attr = np.concatenate([p["attr_sum"] for p in parts])
    rows = _Stats(
        cat["count"],
        cat["mean"],
        cat["m2"],
        cat["lo"],
        cat["hi"],
        attr,
        None,
        None,
        np.zeros((0, 2), np.int64),
        np.zeros(0),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
    )
    count, mean, m2, lo, hi, attr_sum, _, _ = _group_nodes(rows, ids, s, 1)
    if s and not (count > 0).all():
        raise InputError(f"parts: superpoint {int(np.argmin(count))} has no point in any share")
    classes = hist_key = hist_count = None
    n_classes = 1
    if all("hist_sp" in p for p in parts):
        hsp = np.concatenate([p["hist_sp"] for p in parts])
        hlab = np.concatenate([p["hist_label"] for p in parts])
        hcnt = np.concatenate([p["hist_count"] for p in parts])
        classes, cls = np.unique(hlab, return_inverse=True)
        n_classes = max(len(classes), 1)
        hist_key, inv = np.unique(hsp * n_classes + cls.reshape(-1), return_inverse=True)
        hist_count = np.bincount(inv.reshape(-1), weights=hcnt, minlength=len(hist_key))
    pairs = np.concatenate([p["pairs"] for p in parts]).reshape(-1, 2)
    pairs_red = _reduce_pairs(
        pairs[:, 0] * s + pairs[:, 1],
        np.concatenate([p["pair_count"] for p in parts]),
        np.concatenate([p["pair_sum"] for p in parts]).reshape(-1, 3),
        np.concatenate([p["pair_sq"] for p in parts]).reshape(-1, 3),
        max(s, 1),
    )
    st = _Stats(count, mean, m2, lo, hi, attr_sum, hist_key, hist_count, *pairs_red)
    c = attr_sum.shape[1]
    names = (
        tuple(attribute_names)
        if attribute_names is not None
        else tuple(f"attr{j}" for j in range(c))
    )
    if len(names) != c:
        raise InputError(f"attribute_names: expected {c} names, got {len(names)}")
    org = as_float_matrix(as_array(origin, "origin").reshape(1, -1), "origin", cols=3)
    org = org.astype(np.float64, copy=False).reshape(3)
    return _graphs_of_levels(st, org, names, classes, n_classes, _check_parents(parents, s))


def _check_parents(parents, n_finest: int) -> list:
    """Validated parent arrays, level by level (each indexes the previous level's ids)."""
    pars = []
    size = n_finest
    for lvl, p in enumerate(parents):
        pa = _ids(p, f"parents[{lvl}]", size)
        size = int(pa.max()) + 1 if len(pa) else 0
        pars.append(pa)
    return pars


def _graphs_of_levels(st, origin, names, classes, n_classes: int, pars: list) -> list:
    """One graph per level from the finest level's statistics, coarsened through ``pars``."""
    out = []
    for lvl in range(len(pars) + 1):
        par = pars[lvl] if lvl < len(pars) else None
        out.append(_graph_from_stats(st, origin, names, classes, n_classes, lvl, par))
        if par is not None:
            st = _coarser_stats(st, par, n_classes)
    return out


def superpoint_graph(
    xyz: Any,
    superpoints: Any,
    edges: Any,
    *,
    attributes: Any = None,
    attribute_names: Sequence[str] | None = None,
    labels: Any = None,
) -> SuperpointGraph:
    """The superpoint graph of one partition of points over a point graph (``edges`` on points)."""
    return superpoint_graphs(
        xyz,
        superpoints,
        edges,
        attributes=attributes,
        attribute_names=attribute_names,
        labels=labels,
    )[0]


def graphs_from_details(
    details: Any,
    points: Any,
    *,
    attributes: Any = None,
    attribute_names: Sequence[str] | None = None,
    labels: Any = None,
) -> list[SuperpointGraph]:
    """Superpoint graphs of every level of a ``segment(..., return_details=True)`` result.

    ``details``: a :class:`overseg.Segmentation` (one level) or a hierarchy result (several);
    ``points``: the (N, 3+) coordinates that were segmented.
    """
    pts = as_array(points, "points")
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3+), got {describe(pts)}")
    levels = getattr(details, "levels", None)
    finest = levels[0] if levels else details
    if not all(hasattr(o, f) for o, f in ((finest, "voxel_labels"), (details, "voxel_inverse"))):
        raise InputError(
            "details: expected an overseg.Segmentation or Hierarchy of "
            f"segment(..., return_details=True), got {describe(details)}"
        )
    parents = [lv.parent for lv in levels[:-1]] if levels else []
    return superpoint_graphs(
        pts[:, :3],
        finest.voxel_labels,
        details.edges,
        node_of_point=details.voxel_inverse,
        node_xyz=details.voxel_centroids,
        parents=parents,
        attributes=attributes,
        attribute_names=attribute_names,
        labels=labels,
    )
