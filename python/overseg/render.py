"""Bird's-eye-view pictures of superpoints: :func:`render_bev`.

Each pixel shows the top-most point that falls into it (``ops.rasterize_bev`` maps points to
pixels; the point of maximum z wins). Superpoints get deterministic pseudo-random colours (a
hash of the id, so a superpoint keeps its colour whatever else is in the picture), superpoint
boundaries are drawn dark. With semantic labels a second panel shows the error map of the
paper's Fig. 3: points whose label differs from the majority label of their superpoint in
red, the others grey.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from . import ops
from .colorize import hash_ids
from .errors import InputError
from .validation import as_index_array, as_points, check_positive

__all__ = ["render_bev", "superpoint_colors", "error_mask", "save_png"]

BACKGROUND = np.array([255, 255, 255], dtype=np.uint8)
BOUNDARY_SHADE = 0.35  # boundary pixels keep their hue, darkened to this factor
ERROR = np.array([220, 30, 30], dtype=np.uint8)
CORRECT = np.array([175, 175, 175], dtype=np.uint8)
UNLABELED = np.array([225, 225, 225], dtype=np.uint8)
GAP = 8  # pixels between panels
MAX_SIDE = 1600  # default picture size: longest side in pixels
MIN_SIDE = 800  # automatic pixel size: smaller pictures are enlarged (nearest neighbour)


def superpoint_colors(ids: np.ndarray) -> np.ndarray:
    """(len(ids), 3) uint8 colours from a 64-bit hash of each id (deterministic; -1 -> grey)."""
    x = hash_ids(np.asarray(ids, dtype=np.int64))
    rgb = np.stack([(x >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=1).astype(np.int64)
    rgb = 50 + rgb * 190 // 255  # avoid near-black (boundaries) and near-white (background)
    out = rgb.astype(np.uint8)
    out[np.asarray(ids) < 0] = 128
    return out


def error_mask(labels: np.ndarray, superpoints: np.ndarray) -> np.ndarray:
    """True for labeled points whose label differs from their superpoint's majority label."""
    lab = np.asarray(labels, dtype=np.int64)
    sp = np.asarray(superpoints, dtype=np.int64)
    ok = (lab >= 0) & (sp >= 0)
    wrong = np.zeros(len(lab), dtype=bool)
    if not ok.any():
        return wrong
    nl = int(lab[ok].max()) + 1
    key = sp[ok] * nl + lab[ok]
    uniq, cnt = np.unique(key, return_counts=True)
    usp = uniq // nl
    # majority per superpoint: highest count, ties -> smallest label (uniq is sorted)
    order = np.lexsort((-cnt, usp))
    first = np.ones(len(order), dtype=bool)
    first[1:] = usp[order][1:] != usp[order][:-1]
    best = uniq[order][first]
    maj = np.full(int(sp.max()) + 1, -1, dtype=np.int64)
    maj[best // nl] = best % nl
    wrong[ok] = lab[ok] != maj[sp[ok]]
    return wrong


def _top_points(pixel_index: np.ndarray, z: np.ndarray, n_pixels: int) -> np.ndarray:
    """(n_pixels,) index of the highest point in each pixel, -1 for empty pixels."""
    inside = np.flatnonzero(pixel_index >= 0)
    top = np.full(n_pixels, -1, dtype=np.int64)
    if len(inside) == 0:
        return top
    pix = pixel_index[inside]
    order = np.lexsort((z[inside], pix))  # by pixel, then z ascending
    pix_sorted = pix[order]
    last = np.ones(len(order), dtype=bool)
    last[:-1] = pix_sorted[1:] != pix_sorted[:-1]
    top[pix_sorted[last]] = inside[order[last]]
    return top


def _fill_holes(top: np.ndarray) -> np.ndarray:
    """Empty pixels (-1) with an occupied 4-neighbour take its point (one pass, closes scan gaps)."""
    out = top.copy()
    for shifted in (
        np.pad(top[1:, :], ((0, 1), (0, 0)), constant_values=-1),
        np.pad(top[:-1, :], ((1, 0), (0, 0)), constant_values=-1),
        np.pad(top[:, 1:], ((0, 0), (0, 1)), constant_values=-1),
        np.pad(top[:, :-1], ((0, 0), (1, 0)), constant_values=-1),
    ):
        fill = (out < 0) & (shifted >= 0)
        out[fill] = shifted[fill]
    return out


def _boundary_pixels(ids: np.ndarray) -> np.ndarray:
    """(H, W) bool: occupied pixels whose right or lower occupied neighbour has another id."""
    b = np.zeros(ids.shape, dtype=bool)
    occ = ids >= 0
    dx = occ[:, :-1] & occ[:, 1:] & (ids[:, :-1] != ids[:, 1:])
    dy = occ[:-1, :] & occ[1:, :] & (ids[:-1, :] != ids[1:, :])
    b[:, :-1] |= dx
    b[:-1, :] |= dy
    return b


def save_png(image: np.ndarray, path: str | os.PathLike) -> None:
    """Write an (H, W, 3) uint8 image as PNG (Pillow)."""
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), mode="RGB").save(os.fspath(path), format="PNG")


def render_bev(
    cloud: Any,
    superpoints: Any,
    labels: Any = None,
    *,
    pixel_size: float | None = None,
    path: str | os.PathLike | None = None,
    boundaries: bool = True,
    upscale: int | None = None,
    threads: int = 0,
) -> np.ndarray:
    """Top-down picture of superpoints (and of their label errors).

    Parameters
    ----------
    cloud : (N, 3) array/tensor or a PointCloud
        Coordinates (any scale; recentred in float64).
    superpoints : (N,) int
        Superpoint id per point (-1 = none, drawn grey).
    labels : (N,) int, optional
        Semantic labels (-1 = unlabeled). When given (or when ``cloud`` carries labels), a
        second panel shows the Fig. 3 error map. Pass ``False`` to skip it.
    pixel_size : float, optional
        Metres per pixel; by default the longest side is about 1600 pixels.
    path : path, optional
        Write the picture there as PNG.
    boundaries : bool
        Draw superpoint boundaries dark.
    upscale : int, optional
        Enlarge every pixel to ``upscale x upscale``; default: 1 with an explicit
        ``pixel_size``, else enough for the longest side to reach ~800 pixels.

    Returns
    -------
    (H, W, 3) uint8 image (W doubled plus a gap when the error panel is drawn).
    """
    if hasattr(cloud, "xyz"):
        if labels is None:
            labels = getattr(cloud, "labels", None)
        cloud = cloud.xyz
    xyz = as_points(cloud, "cloud")
    n = len(xyz)
    if n == 0:
        raise InputError("cloud: expected at least one point to render, got 0")
    sp = as_index_array(superpoints, "superpoints", length=n, low=-1)
    lab = None
    if labels is not None and labels is not False:
        lab = as_index_array(labels, "labels", length=n, low=-1)
    lo = xyz.min(axis=0).astype(np.float64)
    local = np.ascontiguousarray(xyz.astype(np.float64) - lo, dtype=np.float32)
    extent = float(max(local[:, 0].max(), local[:, 1].max(), 1e-3))
    pixel_size_given = pixel_size
    if pixel_size is None:
        # about one point per pixel on average over the bounding box, at most MAX_SIDE wide
        area = max(float(local[:, 0].max()) * float(local[:, 1].max()), 1e-6)
        pixel_size = max(extent / MAX_SIDE, 1.2 * (area / n) ** 0.5, 1e-3)
    pixel_size = check_positive(pixel_size, "pixel_size")
    if extent / pixel_size > 20000:
        raise InputError(f"pixel_size: {pixel_size} m gives a picture over 20000 pixels wide for a {extent:.0f} m scene")
    r = ops.rasterize_bev(local, pixel_size, threads=threads)
    h, w = r.image.shape[:2]
    pix = np.asarray(r.pixel_index, dtype=np.int64)
    top = _fill_holes(_top_points(pix, local[:, 2], h * w).reshape(h, w)).reshape(-1)
    occupied = top >= 0
    top_sp = np.full(h * w, -1, dtype=np.int64)
    top_sp[occupied] = sp[top[occupied]]

    panel = np.tile(BACKGROUND, (h * w, 1))
    panel[occupied] = superpoint_colors(top_sp[occupied])
    # gentle height shading keeps the structure readable
    z = local[:, 2]
    zr = float(np.percentile(z, 99) - np.percentile(z, 1)) or 1.0
    shade = 0.75 + 0.25 * np.clip((z[top[occupied]] - np.percentile(z, 1)) / zr, 0, 1)
    panel[occupied] = (panel[occupied] * shade[:, None]).astype(np.uint8)
    panel = panel.reshape(h, w, 3)
    if boundaries:
        b = _boundary_pixels(top_sp.reshape(h, w))
        panel[b] = (panel[b] * BOUNDARY_SHADE).astype(np.uint8)
    image = panel
    if lab is not None:
        wrong = error_mask(lab, sp)
        err = np.tile(BACKGROUND, (h * w, 1))
        t = top[occupied]
        col = np.where(wrong[t][:, None], ERROR, np.where((lab[t] >= 0)[:, None], CORRECT, UNLABELED))
        err[occupied] = col
        gap = np.tile(BACKGROUND, (h, GAP, 1))
        image = np.concatenate([panel, gap, err.reshape(h, w, 3)], axis=1)
    if upscale is None:
        upscale = max(1, int(np.ceil(MIN_SIDE / max(h, w)))) if pixel_size_given is None else 1
    if upscale > 1:  # nearest-neighbour enlargement keeps small scenes readable
        image = np.repeat(np.repeat(image, upscale, axis=0), upscale, axis=1)
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if path is not None:
        save_png(image, path)
    return image
