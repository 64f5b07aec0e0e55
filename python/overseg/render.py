"""Bird's-eye-view pictures of superpoints: :func:`render_bev`.

Each pixel shows the top-most point that falls into it (``ops.rasterize_bev`` maps points to
pixels; the point of maximum z wins). Superpoints get deterministic pseudo-random colours (a
hash of the id, so a superpoint keeps its colour whatever else is in the picture), superpoint
boundaries are drawn dark. With semantic labels a second panel shows the error map of the
paper's Fig. 3: points whose label differs from the majority label of their superpoint in
red, the others grey.

:func:`render_bev` returns the bare panels (one picture pixel per raster cell, for code that
works on the pixels); :func:`render_figure` draws the same panels as a figure a reader can
decode: a title per panel with the superpoint count, a scale bar, and a legend for the colours
of the error map. Every picture the command line writes is a :func:`render_figure`.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from . import ops
from .colorize import hash_ids
from .errors import InputError
from .validation import as_array, as_index_array, as_path, as_points, check_positive, describe

__all__ = ["render_bev", "render_figure", "superpoint_colors", "error_mask", "save_png"]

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
    ids = as_index_array(ids, "ids")
    x = hash_ids(ids)
    rgb = np.stack([(x >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=1)
    rgb = rgb.astype(np.int64)
    rgb = 50 + rgb * 190 // 255  # avoid near-black (boundaries) and near-white (background)
    out = rgb.astype(np.uint8)
    out[ids < 0] = 128
    return out


def error_mask(labels: np.ndarray, superpoints: np.ndarray) -> np.ndarray:
    """True for labeled points whose label differs from their superpoint's majority label."""
    lab = as_index_array(labels, "labels")
    sp = as_index_array(superpoints, "superpoints", length=len(lab))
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
    """Empty pixels (-1) take the point of an occupied 4-neighbour (one pass, closes scan gaps)."""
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

    arr = as_array(image, "image")
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InputError(f"image: expected an (H, W, 3) uint8 array, got {describe(arr)}")
    path = as_path(path, "path")
    img = Image.fromarray(np.ascontiguousarray(arr), mode="RGB")
    img.save(os.fspath(path), format="PNG")


class _Panels:
    """The raster panels of one picture and what a figure says about them."""

    def __init__(self, panel, error, metres_per_pixel, upscale, n_superpoints, wrong_share):
        self.panel = panel  # (H, W, 3) uint8, already upscaled
        self.error = error  # (H, W, 3) uint8 or None
        self.metres_per_pixel = metres_per_pixel  # of the upscaled picture
        self.upscale = upscale
        self.n_superpoints = n_superpoints
        self.wrong_share = wrong_share  # share of labeled points in red (None without labels)


def _panels(cloud, superpoints, labels, pixel_size, boundaries, upscale, threads) -> _Panels:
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
        raise InputError(
            f"pixel_size: {pixel_size} m gives a picture over 20000 pixels wide "
            f"for a {extent:.0f} m scene"
        )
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
    err_img = None
    wrong_share = None
    if lab is not None:
        wrong = error_mask(lab, sp)
        err = np.tile(BACKGROUND, (h * w, 1))
        t = top[occupied]
        labeled_top = (lab[t] >= 0)[:, None]
        col = np.where(wrong[t][:, None], ERROR, np.where(labeled_top, CORRECT, UNLABELED))
        err[occupied] = col
        err_img = err.reshape(h, w, 3)
        n_labeled = int((lab >= 0).sum())
        wrong_share = float(wrong.sum()) / n_labeled if n_labeled else 0.0
    if upscale is None:
        upscale = max(1, int(np.ceil(MIN_SIDE / max(h, w)))) if pixel_size_given is None else 1
    if upscale > 1:  # nearest-neighbour enlargement keeps small scenes readable
        panel = np.repeat(np.repeat(panel, upscale, axis=0), upscale, axis=1)
        if err_img is not None:
            err_img = np.repeat(np.repeat(err_img, upscale, axis=0), upscale, axis=1)
    n_sp = len(np.unique(sp[sp >= 0]))
    return _Panels(panel, err_img, pixel_size / upscale, upscale, n_sp, wrong_share)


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
    """Top-down picture of superpoints (and of their label errors), bare panels.

    The raster itself, one picture pixel per ``pixel_size`` cell (times ``upscale``), with no
    title, legend or scale bar: for code that works on the pixels. :func:`render_figure`
    draws the same panels with those.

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
    threads : int
        Kernel threads (0 = all cores).

    Returns
    -------
    numpy.ndarray
        (H, W, 3) uint8 image (W doubled plus a gap when the error panel is drawn).
    """
    p = _panels(cloud, superpoints, labels, pixel_size, boundaries, upscale, threads)
    image = p.panel
    if p.error is not None:
        gap = np.tile(BACKGROUND, (p.panel.shape[0], GAP * p.upscale, 1))
        image = np.concatenate([p.panel, gap, p.error], axis=1)
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if path is not None:
        save_png(image, path)
    return image


TEXT = (20, 20, 20)
FRAME = (150, 150, 150)
LEGEND_NOTE = "one colour per superpoint, boundaries dark"


def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)  # Pillow's bundled scalable font: no system fonts


def _nice_length(limit: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``limit`` (metres of the scale bar)."""
    if limit <= 0:
        return 0.0
    base = 10.0 ** np.floor(np.log10(limit))
    for f in (5.0, 2.0, 1.0):
        if f * base <= limit:
            return float(f * base)
    return float(base)


def _metres(length: float) -> str:
    if length >= 1000:
        return f"{length / 1000:g} km"
    if length >= 1:
        return f"{length:g} m"
    return f"{length * 100:g} cm"


def _scale_bar(draw, x0: int, y1: int, width: int, metres_per_pixel: float, font, pad: int):
    """A black bar with its length in metres, on a white box at the lower left of a panel."""
    length = _nice_length(0.25 * width * metres_per_pixel)
    if length <= 0:
        return
    bar = max(1, int(round(length / metres_per_pixel)))
    label = _metres(length)
    tw = int(draw.textlength(label, font=font))
    th = font.size
    box_w = max(bar, tw) + 2 * pad
    box_h = th + 3 * pad + max(3, pad // 2)
    bx, by = x0 + pad, y1 - pad - box_h
    draw.rectangle([bx, by, bx + box_w, by + box_h], fill=(255, 255, 255), outline=FRAME)
    draw.text((bx + pad, by + pad // 2), label, fill=TEXT, font=font)
    ty = by + box_h - pad - max(3, pad // 2)
    draw.rectangle([bx + pad, ty, bx + pad + bar - 1, ty + max(3, pad // 2)], fill=(0, 0, 0))


def render_figure(
    cloud: Any,
    superpoints: Any,
    labels: Any = None,
    *,
    title: str | None = None,
    pixel_size: float | None = None,
    path: str | os.PathLike | None = None,
    boundaries: bool = True,
    upscale: int | None = None,
    threads: int = 0,
) -> np.ndarray:
    """The picture of :func:`render_bev` as a figure a reader can decode.

    Each panel gets a title (the superpoint panel names the superpoint count, the error panel
    the share of labeled points drawn red), a scale bar in metres, and a legend below it: the
    superpoint panel says what its colours and dark lines are, the error map has a swatch per
    colour (red: the point's label differs from the majority label of its superpoint, grey:
    it agrees, light grey: unlabeled point).

    Parameters
    ----------
    cloud, superpoints, labels, pixel_size, boundaries, upscale, threads
        As for :func:`render_bev`.
    title : str, optional
        A line above the panels (e.g. the file name and point count).
    path : path, optional
        Write the figure there as PNG.

    Returns
    -------
    numpy.ndarray
        (H, W, 3) uint8 image: the panels of :func:`render_bev`, pixel for pixel, framed by
        their titles, scale bars and legends.
    """
    from PIL import Image, ImageDraw

    p = _panels(cloud, superpoints, labels, pixel_size, boundaries, upscale, threads)
    ph, pw = p.panel.shape[:2]
    size = int(np.clip(round(max(pw, 400) / 36), 14, 30))
    font, small, big = _font(size), _font(max(12, size * 4 // 5)), _font(size * 6 // 5)
    pad = max(4, size // 2)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))

    columns = [(f"superpoints: {p.n_superpoints:,}", p.panel, [(None, LEGEND_NOTE)])]
    if p.error is not None:
        share = 100.0 * (p.wrong_share or 0.0)
        columns.append((
            f"error map: {share:.1f} % of labeled points red",
            p.error,
            [(ERROR, "label differs from its superpoint's majority"),
             (CORRECT, "label agrees with the majority"),
             (UNLABELED, "unlabeled point")],
        ))
    swatch = small.size
    widths = []
    for head, img, legend in columns:
        text_w = max(
            [probe.textlength(head, font=font)]
            + [probe.textlength(t, font=small) + (swatch + pad if c is not None else 0)
               for c, t in legend]
        )
        widths.append(max(img.shape[1], int(np.ceil(text_w))))
    gap = 3 * pad
    title_h = big.size + 2 * pad if title else 0
    head_h = font.size + 2 * pad
    legend_h = max(len(c[2]) for c in columns) * (small.size + pad) + pad
    width = 2 * pad + sum(widths) + gap * (len(columns) - 1)
    height = title_h + head_h + ph + legend_h + 2 * pad
    fig = Image.new("RGB", (width, height), tuple(int(v) for v in BACKGROUND))
    draw = ImageDraw.Draw(fig)
    if title:
        draw.text((pad, pad), title, fill=TEXT, font=big)
    x = pad
    for (head, img, legend), col_w in zip(columns, widths):
        y = title_h + pad
        draw.text((x, y), head, fill=TEXT, font=font)
        y += head_h
        fig.paste(Image.fromarray(np.ascontiguousarray(img), mode="RGB"), (x, y))
        draw.rectangle([x - 1, y - 1, x + img.shape[1], y + ph], outline=FRAME)
        _scale_bar(draw, x, y + ph, img.shape[1], p.metres_per_pixel, small, pad)
        ly = y + ph + pad
        for color, text in legend:
            tx = x
            if color is not None:
                c = tuple(int(v) for v in color)
                draw.rectangle([x, ly + 2, x + swatch, ly + 2 + swatch - 4], fill=c, outline=FRAME)
                tx = x + swatch + pad
            draw.text((tx, ly), text, fill=TEXT, font=small)
            ly += small.size + pad
        x += col_w + gap
    image = np.asarray(fig, dtype=np.uint8).copy()
    if path is not None:
        save_png(image, path)
    return image
