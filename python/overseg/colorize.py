"""Superpoints as colours: :func:`superpoint_palette`, :func:`colorize`.

Every superpoint gets one colour of :data:`PALETTE` (well separated in CIELAB), so that any
viewer shows the segmentation, including those that only display RGB. The colour is stable:
a superpoint starts from the palette entry picked by a hash of its id, and keeps it unless a
neighbouring superpoint already holds that entry; then it takes the free entry farthest (in
CIELAB) from its neighbours' colours. Neighbours are superpoints whose points share a voxel or
lie in voxels that are k-nearest neighbours of each other, so two touching superpoints never
share a colour (unless one has more neighbours than the palette has colours).

:func:`colorize` writes the colours into a copy of a cloud as ``red``/``green``/``blue``,
keeping the original colours as ``orig_red``/``orig_green``/``orig_blue``; clouds read from
LAS files whose point format has no RGB are moved to the matching format with RGB.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import ops
from .errors import InputError
from .pipeline import choose_voxel_size
from .validation import as_index_array, as_points

__all__ = [
    "PALETTE",
    "superpoint_adjacency",
    "superpoint_palette",
    "superpoint_rgb",
    "colorize",
    "ORIGINAL_COLOR_FIELDS",
]

PALETTE_SIZE = 20
ADJACENCY_K = 8  # voxel neighbours linked when building the superpoint adjacency
ADJACENCY_VOXEL_FACTOR = 3.0  # adjacency voxels: this many times the geometric-mode voxel
#: attributes that keep the input's colours after :func:`colorize`
ORIGINAL_COLOR_FIELDS = ("orig_red", "orig_green", "orig_blue")
_RGB = ("red", "green", "blue")
# LAS point formats without RGB -> the format with the same fields plus RGB
_LAS_RGB_FORMAT = {0: 2, 1: 3, 4: 5, 6: 7, 9: 10}


def _srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) sRGB in [0, 1] -> CIELAB (D65)."""
    c = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = c @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack(
        [116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1
    )


def _make_palette(n: int) -> np.ndarray:
    """``n`` colours picked greedily, each the farthest (CIELAB) from those already picked,
    among sRGB colours of lightness 40-85 (readable on black and on white backgrounds)."""
    g = np.linspace(0.0, 1.0, 12)
    cand = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    lab = _srgb_to_lab(cand)
    keep = (lab[:, 0] >= 40) & (lab[:, 0] <= 85)
    cand, lab = cand[keep], lab[keep]
    chosen = [int(np.argmax(np.hypot(lab[:, 1], lab[:, 2])))]  # most saturated first
    dmin = np.linalg.norm(lab - lab[chosen[0]], axis=1)
    for _ in range(n - 1):
        nxt = int(np.argmax(dmin))
        chosen.append(nxt)
        dmin = np.minimum(dmin, np.linalg.norm(lab - lab[nxt], axis=1))
    return np.round(cand[chosen] * 255).astype(np.uint8)


#: (PALETTE_SIZE, 3) uint8 colours, pairwise well separated in CIELAB
PALETTE = _make_palette(PALETTE_SIZE)
_PALETTE_LAB = _srgb_to_lab(PALETTE / 255.0)
_PALETTE_DIST = np.linalg.norm(_PALETTE_LAB[:, None] - _PALETTE_LAB[None], axis=-1)


def hash_ids(ids: np.ndarray) -> np.ndarray:
    """64-bit mix of each id (splitmix64 finaliser): a stable pseudo-random number per id."""
    x = ids.astype(np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        x = x + np.uint64(0x9E3779B97F4A7C15)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    return x


def superpoint_adjacency(
    xyz: Any, superpoints: Any, *, voxel_size: float | None = None, threads: int = 0
) -> np.ndarray:
    """(E, 2) int64 pairs ``a < b`` of touching superpoint ids.

    Points are grouped into voxels (``voxel_size``; default: three times the geometric-mode voxel
    of :func:`overseg.choose_voxel_size`); two superpoints touch when they share a voxel or when
    the majority superpoints of two voxels that are among each other's ``ADJACENCY_K``
    nearest voxels (by mean position) differ.
    """
    pts = as_points(xyz, "xyz")
    n = len(pts)
    ids = as_index_array(superpoints, "superpoints", length=n, low=-1)
    if n == 0:
        return np.zeros((0, 2), np.int64)
    if voxel_size is None:
        voxel_size = ADJACENCY_VOXEL_FACTOR * choose_voxel_size(pts, model=None)
    g = ops.voxelize(pts, voxel_size, threads=threads)
    maj = ops.voxel_majority(ids, g, threads=threads)
    own = maj[g.inverse]
    other = (own != ids) & (ids >= 0)
    parts = [np.stack([own[other], ids[other]], 1)]  # superpoints sharing a voxel
    if g.n_voxels > 1:
        local = np.ascontiguousarray(g.means - g.origin, dtype=np.float32)
        ve = maj[ops.knn_edges(local, min(ADJACENCY_K, g.n_voxels - 1), threads=threads)]
        parts.append(ve[ve[:, 0] != ve[:, 1]])
    e = np.concatenate(parts)
    e = e[(e[:, 0] >= 0) & (e[:, 1] >= 0)]
    if len(e) == 0:
        return np.zeros((0, 2), np.int64)
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    if hi.max() < 2**31:  # one int64 key per pair: a 1-D unique instead of a row-wise one
        key = np.unique((lo << 32) | hi)
        return np.stack([key >> 32, key & 0xFFFFFFFF], 1)
    return np.unique(np.stack([lo, hi], 1), axis=0)


def superpoint_palette(ids: Any, edges: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Palette entry of each distinct superpoint id.

    Parameters
    ----------
    ids : integer array
        Superpoint ids (any values >= 0; repeats allowed).
    edges : (E, 2) integer array, optional
        Pairs of touching ids (:func:`superpoint_adjacency`); without them every id keeps
        its hash colour.

    Returns
    -------
    (unique_ids, index): sorted distinct ids and the (len(unique_ids),) uint8 index into
    :data:`PALETTE` of each. Neighbours get different entries whenever the palette allows.
    """
    uniq = np.unique(as_index_array(ids, "ids"))
    s = len(uniq)
    color = (hash_ids(uniq) % np.uint64(PALETTE_SIZE)).astype(np.int64)
    if edges is None or s < 2:
        return uniq, color.astype(np.uint8)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    a = np.searchsorted(uniq, e[:, 0]).clip(0, s - 1)
    b = np.searchsorted(uniq, e[:, 1]).clip(0, s - 1)
    ok = (uniq[a] == e[:, 0]) & (uniq[b] == e[:, 1]) & (a != b)
    a, b = a[ok], b[ok]
    if len(a) == 0:
        return uniq, color.astype(np.uint8)
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    offsets = np.searchsorted(src, np.arange(s + 1))
    # only superpoints that share their hash colour with a neighbour are revisited (in id order)
    clash = np.zeros(s, bool)
    same = color[a] == color[b]
    clash[np.maximum(a[same], b[same])] = True
    col = color.tolist()
    nbr = dst.tolist()
    off = offsets.tolist()
    dist = _PALETTE_DIST.tolist()
    for v in np.flatnonzero(clash).tolist():
        used = {col[u] for u in nbr[off[v] : off[v + 1]]}
        if col[v] not in used:
            continue
        free = [c for c in range(PALETTE_SIZE) if c not in used]
        if not free:  # more neighbours than colours: the entry its neighbours use least
            counts = [0] * PALETTE_SIZE
            for u in nbr[off[v] : off[v + 1]]:
                counts[col[u]] += 1
            col[v] = min(range(PALETTE_SIZE), key=lambda c: (counts[c], c))
            continue
        col[v] = max(free, key=lambda c: (min(dist[c][u] for u in used), -c))
    return uniq, np.asarray(col, dtype=np.uint8)


def superpoint_rgb(xyz: Any, superpoints: Any, *, threads: int = 0) -> np.ndarray:
    """(N, 3) uint8 colour of each point's superpoint (neighbour-aware palette colouring;
    points with id -1 are grey)."""
    pts = as_points(xyz, "xyz")
    ids = as_index_array(superpoints, "superpoints", length=len(pts), low=-1)
    out = np.full((len(ids), 3), 128, np.uint8)
    valid = ids >= 0
    if not valid.any():
        return out
    edges = superpoint_adjacency(pts, ids, threads=threads)
    uniq, index = superpoint_palette(ids[valid], edges)
    out[valid] = PALETTE[index[np.searchsorted(uniq, ids[valid])]]
    return out


def _las_rgb_header(meta: dict[str, Any]) -> dict[str, Any]:
    """meta with its LAS header moved to a point format with RGB (when it has none)."""
    header = meta.get("las_header")
    if header is None or meta.get("format") not in ("las", "laz"):
        return meta
    pf = int(header.point_format.id)
    if pf not in _LAS_RGB_FORMAT:
        return meta
    import laspy

    new_header = laspy.convert(laspy.LasData(header), point_format_id=_LAS_RGB_FORMAT[pf]).header
    meta = dict(meta)
    meta["las_header"] = new_header
    meta["point_format"] = _LAS_RGB_FORMAT[pf]
    return meta


def colorize(
    cloud: Any,
    superpoints: Any = None,
    *,
    field: str = "superpoint",
    bits: int | None = None,
    threads: int = 0,
):
    """A copy of ``cloud`` with its superpoints as RGB.

    Parameters
    ----------
    cloud : PointCloud
    superpoints : (N,) int, optional
        Ids to colour; by default the cloud's attribute ``field``.
    field : str
        Attribute holding the ids when ``superpoints`` is None (default ``"superpoint"``).
    bits : 8 or 16, optional
        Colour depth: 16 (uint16, 0-65535, what LAS files hold) or 8 (uint8, what PLY
        viewers expect). Default: 16 for clouds read from LAS and inputs with uint16
        colours, else 8. Pick it from the output format when writing another format.

    Returns
    -------
    PointCloud with ``red``/``green``/``blue`` set to the superpoint colours. The
    input's own colours are kept as ``orig_red``/``orig_green``/``orig_blue`` (colourising a
    colourised cloud again keeps the first originals). Clouds from LAS files with a point
    format lacking RGB (0, 1, 4, 6, 9) get the matching format with RGB (2, 3, 5, 7, 10).
    """
    from .io import PointCloud

    if not isinstance(cloud, PointCloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
    if superpoints is None:
        if field not in cloud.attributes:
            raise InputError(
                f"field: the cloud has no field {field!r} "
                f"(fields: {', '.join(sorted(cloud.attributes)) or 'none'})"
            )
        superpoints = cloud.attributes[field]
    if bits not in (None, 8, 16):
        raise InputError(f"bits: expected 8, 16 or None, got {bits!r}")
    ids = as_index_array(superpoints, "superpoints", length=len(cloud), low=-1)
    rgb = superpoint_rgb(cloud.xyz, ids, threads=threads)
    attrs = dict(cloud.attributes)
    had_rgb = all(c in attrs for c in _RGB)
    src_dtype = np.asarray(attrs["red"]).dtype if had_rgb else None
    if had_rgb and not all(o in attrs for o in ORIGINAL_COLOR_FIELDS):
        for c, o in zip(_RGB, ORIGINAL_COLOR_FIELDS):
            attrs[o] = attrs[c]
    wide = (
        bits == 16
        if bits is not None
        else (cloud.meta.get("las_header") is not None or src_dtype == np.uint16)
    )
    for j, c in enumerate(_RGB):
        attrs[c] = rgb[:, j].astype(np.uint16) * np.uint16(257) if wide else rgb[:, j].copy()
    return PointCloud(
        xyz=cloud.xyz, attributes=attrs, labels=cloud.labels, meta=_las_rgb_header(cloud.meta)
    )
