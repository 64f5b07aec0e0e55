"""Lift 2D masks to points (paper Eq. 2) and refine the regions in 3D.

1. :func:`lift`: each point takes the mask id of the pixel it projects to
   (:func:`overseg.ops.lift_masks`); -1 where no mask covers it.
2. :func:`refine_regions`: points without a mask form one extra region; every region is then
   split into the connected pieces of (same region, same ground-truth label) over a 3D k-NN
   graph limited to ``max_radius`` (:func:`overseg.ops.split_components`). This removes mixed
   regions and separates pieces that share a pixel footprint but not space (a roof and the
   ground under its overhang). Finally regions smaller than ``min_region`` points are merged
   into an adjacent region with the same label (:func:`overseg.ops.merge_small`), or into the
   nearest large same-label region within ``merge_radius``; same-label fragments still below
   ``min_region`` that lie within ``group_radius`` of each other are then grouped (a sparse
   stand of small tree crowns is one region of canopy, not a scatter of dropped points);
   what is still below ``min_region`` after that is marked -1 (``drop_small=True``): the
   distillation loss ignores -1, so fragments no teacher mask can vouch for teach the
   student nothing.

The graph radius can follow the point spacing (``build_dataset`` turns this and
``drop_small`` on): ``max_radius`` is raised to ``spacing_factor``
times the median nearest-neighbour distance of the block (a 0.3 pts/m2 scan has ~1.8 m
spacing: a fixed 1 m graph would leave every point alone), and ``merge_radius`` to twice
the graph radius.

Labels are used only here. Unlabeled points (label -1: unclassified, noise, classes a label
map ignores) carry no ground truth, so by default (``unlabeled="propagate"``) they do not cut
regions: inside its lifted region each one takes, hop by hop over the graph, the majority
label of its already-labelled neighbours; those that no labelled point of their region reaches
then take, the same way, the label of labelled neighbours in *other* regions (they split off
as a piece of their region and the small-region merge joins them to that neighbour); only
unlabeled points no labelled point reaches at all form a class of their own (as with
``unlabeled="class"``, where every unlabeled point does). Every point ends in one region or,
for fragments below ``min_region`` with no same-label region to join, in none (-1); every
region is connected in the graph and holds one ground-truth label among its labelled points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import ops
from ..errors import InputError
from ..validation import as_edges, as_index_array, as_points, check_count

__all__ = [
    "lift",
    "RefineResult",
    "refine_regions",
    "block_graph",
    "graph_radius",
    "propagate_labels",
]


def lift(label_image, pixel_index, *, threads: int = 0) -> np.ndarray:
    """Per-point mask id (int64), -1 where the point's pixel has no mask or it is outside."""
    return np.asarray(ops.lift_masks(label_image, pixel_index, threads=threads), dtype=np.int64)


def graph_radius(
    xyz, max_radius: float = 1.0, spacing_factor: float = 3.0, *, threads: int = 0
) -> float:
    """``max_radius`` raised to ``spacing_factor`` x the median nearest-neighbour distance."""
    pts = as_points(xyz, "xyz")
    if len(pts) < 2 or not spacing_factor > 0:
        return float(max_radius)
    _, dist = ops.knn(np.ascontiguousarray(pts, dtype=np.float32), 1, threads=threads)
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    d = d[np.isfinite(d) & (d >= 0)]
    spacing = float(np.median(d)) if len(d) else 0.0
    return max(float(max_radius), float(spacing_factor) * spacing)


def block_graph(xyz, *, k: int = 10, max_radius: float = 1.0, threads: int = 0) -> np.ndarray:
    """Undirected k-NN edges (E, 2) of a block, limited to ``max_radius`` metres."""
    pts = as_points(xyz, "xyz")
    return np.asarray(
        ops.knn_edges(pts, int(k), max_radius=float(max_radius), threads=threads), dtype=np.int64
    )


def propagate_labels(edges, region, labels, *, max_hops: int = 64) -> np.ndarray:
    """Fill unlabeled (-1) nodes with the majority label of labelled graph neighbours of the
    same region (any region when ``region`` is None), one hop at a time (ties -> smaller
    label); unreached nodes stay -1."""
    lab = as_index_array(labels, "labels").copy()
    e = as_edges(edges, "edges", n_nodes=len(lab))
    if region is not None:
        reg = as_index_array(region, "region", length=len(lab))
        e = e[reg[e[:, 0]] == reg[e[:, 1]]]
    max_hops = check_count(max_hops, "max_hops", minimum=0)
    a = np.concatenate([e[:, 0], e[:, 1]])
    b = np.concatenate([e[:, 1], e[:, 0]])
    for _ in range(int(max_hops)):
        take = (lab[a] < 0) & (lab[b] >= 0)
        if not take.any():
            break
        tgt, src = a[take], lab[b[take]]
        # majority label per target node, ties to the smaller label
        key, cnt = np.unique(np.stack([tgt, src], 1), axis=0, return_counts=True)
        order = np.lexsort((key[:, 1], -cnt, key[:, 0]))
        key = key[order]
        first = np.r_[True, key[1:, 0] != key[:-1, 0]]
        lab[key[first, 0]] = key[first, 1]
    return lab


@dataclass(frozen=True)
class RefineResult:
    """Output of :func:`refine_regions`.

    Attributes
    ----------
    region : (n,) int64
        Refined region ids 0..K-1; -1 for the points of fragments below ``min_region`` that
        had no same-label region to join (``drop_small=True``).
    lifted : (n,) int64
        Ids straight from the masks (-1 = no mask).
    edges : (E, 2) int64
        The 3D graph used.
    n_split : int
        Regions after splitting, before merging.
    n_small_points : int
        Points left in regions below ``min_region`` after merging (the points marked -1 when
        ``drop_small``).
    radius : float
        Graph radius used (m).
    """

    region: np.ndarray
    lifted: np.ndarray
    edges: np.ndarray
    n_split: int
    n_small_points: int = 0
    radius: float = 0.0

    @property
    def n_regions(self) -> int:
        return int(self.region.max()) + 1 if len(self.region) else 0

    @property
    def small_share(self) -> float:
        """Share of points in regions below ``min_region`` after merging."""
        return self.n_small_points / len(self.region) if len(self.region) else 0.0


def refine_regions(
    xyz,
    lifted,
    labels,
    *,
    edges=None,
    k: int = 10,
    max_radius: float = 1.0,
    min_region: int = 20,
    merge_radius: float = 2.0,
    group_radius: float | None = None,
    unlabeled: str = "propagate",
    spacing_factor: float = 0.0,
    drop_small: bool = False,
    threads: int = 0,
) -> RefineResult:
    """Split lifted regions by GT label and 3D connectivity, then merge small ones.

    Parameters
    ----------
    xyz : (n, 3) block coordinates.
    lifted : (n,) region id per point from :func:`lift` (-1 = no mask).
    labels : (n,) ground-truth label per point (-1 = unlabeled).
    edges : optional precomputed (E, 2) graph; built with :func:`block_graph` otherwise.
    k, max_radius : graph parameters (``max_radius`` is raised by ``spacing_factor``).
    min_region : regions with fewer points are merged into an adjacent same-label region.
    merge_radius : a small region left without a same-label graph neighbour joins the region
        of the nearest same-label point of a large region within this distance (m); the
        joining pair is added to ``edges`` so regions stay connected in the returned graph.
        0 = off.
    group_radius : small same-label regions still left within this distance of each other
        are then grouped into one region (the joining pairs are added to ``edges`` too); None
        = 1.5 x the (spacing-raised) ``merge_radius``: crowns of a sparse stand lie further
        apart than a crown's points; 0 = off.
    unlabeled : ``"propagate"`` (unlabeled points follow their labelled neighbours within the
        region, else in neighbouring regions) or ``"class"`` (unlabeled points are a class of
        their own).
    spacing_factor : graph radius = max(max_radius, spacing_factor x median nearest-neighbour
        distance); merge_radius is raised to twice that radius. 0 = fixed radii.
    drop_small : mark regions still below ``min_region`` after merging -1 (ignored by the
        loss) instead of keeping them.
    """
    if unlabeled not in ("propagate", "class"):
        raise InputError(f"unlabeled: expected 'propagate' or 'class', got {unlabeled!r}")
    pts = as_points(xyz, "xyz")
    n = len(pts)
    reg = as_index_array(lifted, "lifted", length=n, low=-1)
    lab = as_index_array(labels, "labels", length=n, low=-1)
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        return RefineResult(empty, empty, np.zeros((0, 2), dtype=np.int64), 0)
    radius = float(max_radius)
    if edges is None:
        radius = graph_radius(pts, max_radius, spacing_factor, threads=threads)
        edges = block_graph(pts, k=k, max_radius=radius, threads=threads)
    if merge_radius > 0:
        merge_radius = max(float(merge_radius), 2.0 * radius)
    edges = np.asarray(edges, dtype=np.int64)
    # points without a mask: one extra region, split below into its connected pieces
    reg = np.where(reg < 0, (int(reg.max()) + 1) if n else 0, reg)
    if unlabeled == "propagate" and (lab < 0).any():
        lab = propagate_labels(edges, reg, lab)
        if (lab < 0).any():  # no labelled point of their own region reaches them
            lab = propagate_labels(edges, None, lab)
    # (remaining) unlabeled points: a class of their own, split from labelled ones
    lab = np.where(lab < 0, (int(lab.max()) + 1), lab)
    split = np.asarray(ops.split_components(edges, reg, lab, threads=threads), dtype=np.int64)
    n_split = int(split.max()) + 1 if n else 0
    if min_region > 1:
        merged = np.asarray(
            ops.merge_small(edges, split, lab, int(min_region), threads=threads), dtype=np.int64
        )
        if merge_radius > 0:
            merged, links = _attach_fragments(
                pts, merged, lab, int(min_region), float(merge_radius)
            )
            if len(links):
                edges = np.concatenate([edges, links])
        grouping = 1.5 * float(merge_radius) if group_radius is None else float(group_radius)
        if grouping > 0:
            merged, joins = _group_fragments(pts, merged, lab, int(min_region), grouping)
            if len(joins):
                edges = np.concatenate([edges, joins])
    else:
        merged = split
    sizes = np.bincount(merged)
    small = sizes[merged] < int(min_region)
    n_small = int(small.sum())
    if drop_small and n_small:
        keep = _renumber_by_first(merged[~small])
        merged = np.full(n, -1, dtype=np.int64)
        merged[~small] = keep
    return RefineResult(
        merged, np.asarray(lifted, dtype=np.int64).copy(), edges, n_split, n_small, radius
    )


def _renumber_by_first(region: np.ndarray) -> np.ndarray:
    """Ids 0..K-1 in order of each region's smallest member."""
    uniq, first, inv = np.unique(region, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
    return rank[inv.reshape(-1)]


def _attach_fragments(
    pts: np.ndarray, region: np.ndarray, lab: np.ndarray, min_size: int, radius: float
):
    """Join each region smaller than ``min_size`` to the region of the nearest same-label point
    of a region of at least ``min_size`` within ``radius``. Returns (region, (L, 2) links)."""
    from scipy.spatial import cKDTree

    sizes = np.bincount(region)
    small_pt = sizes[region] < min_size
    if not small_pt.any():
        return region, np.zeros((0, 2), dtype=np.int64)
    target = np.arange(len(sizes), dtype=np.int64)
    links = []
    for value in np.unique(lab[small_pt]):
        big = np.flatnonzero(~small_pt & (lab == value))
        frag = np.flatnonzero(small_pt & (lab == value))
        if len(big) == 0:
            continue
        d, j = cKDTree(pts[big].astype(np.float64)).query(
            pts[frag].astype(np.float64), distance_upper_bound=radius
        )
        ok = np.isfinite(d)
        if not ok.any():
            continue
        frag, d, near = frag[ok], d[ok], big[j[ok]]
        # per small region, its point closest to a large region (ties: smaller point ids)
        order = np.lexsort((near, frag, d, region[frag]))
        r = region[frag[order]]
        first = np.r_[True, r[1:] != r[:-1]]
        sel = order[first]
        target[region[frag[sel]]] = region[near[sel]]
        links.append(np.stack([frag[sel], near[sel]], axis=1))
    if not links:
        return region, np.zeros((0, 2), dtype=np.int64)
    out = _renumber_by_first(target[region])
    return out, np.concatenate(links).astype(np.int64)


def _group_fragments(
    pts: np.ndarray, region: np.ndarray, lab: np.ndarray, min_size: int, radius: float
):
    """Union the same-label regions smaller than ``min_size`` that have points within ``radius``
    of each other. Returns (region, (L, 2) links: one point pair per joined region pair)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    sizes = np.bincount(region)
    small_pt = sizes[region] < min_size
    if small_pt.sum() < 2:
        return region, np.zeros((0, 2), dtype=np.int64)
    links = []
    for value in np.unique(lab[small_pt]):
        frag = np.flatnonzero(small_pt & (lab == value))
        if len(frag) < 2:
            continue
        pairs = cKDTree(pts[frag].astype(np.float64)).query_pairs(radius, output_type="ndarray")
        if not len(pairs):
            continue
        a, b = frag[pairs[:, 0]], frag[pairs[:, 1]]
        cross = region[a] != region[b]
        a, b = a[cross], b[cross]
        if not len(a):
            continue
        ra, rb = np.minimum(region[a], region[b]), np.maximum(region[a], region[b])
        # one link per region pair: the pair with the smallest point ids (deterministic)
        order = np.lexsort((np.maximum(a, b), np.minimum(a, b), rb, ra))
        ra, rb, a, b = ra[order], rb[order], a[order], b[order]
        first = np.r_[True, (ra[1:] != ra[:-1]) | (rb[1:] != rb[:-1])]
        links.append(np.stack([a[first], b[first]], axis=1))
    if not links:
        return region, np.zeros((0, 2), dtype=np.int64)
    lk = np.concatenate(links).astype(np.int64)
    s = len(sizes)
    g = coo_matrix((np.ones(len(lk)), (region[lk[:, 0]], region[lk[:, 1]])), shape=(s, s))
    _, comp = connected_components(g, directed=False)
    return _renumber_by_first(comp[region].astype(np.int64)), lk

