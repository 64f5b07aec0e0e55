"""A dataset sample drawn for a person: the BEV image, the teacher's masks and the refined
regions side by side (``overseg show-sample``)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError

__all__ = ["render_sample", "colorize"]


def colorize(ids: np.ndarray) -> np.ndarray:
    """Deterministic colour per id (uint8 RGB), black for -1."""
    ids = np.asarray(ids, dtype=np.int64)
    h = (ids.astype(np.uint64) * np.uint64(2654435761) + np.uint64(97)) & np.uint64(0xFFFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=-1)
    rgb = rgb.astype(np.uint8)
    rgb = (rgb // 2 + 96).astype(np.uint8)  # keep colours away from black
    rgb[ids < 0] = 0
    return rgb


def _region_image(coord: np.ndarray, region: np.ndarray, shape, pixel_size: float,
                  size: float) -> np.ndarray:
    """Region id of the highest point of each pixel (-1 where empty)."""
    h, w = int(shape[0]), int(shape[1])
    col = np.floor(coord[:, 0] / pixel_size).astype(np.int64)
    row = np.floor((size - coord[:, 1]) / pixel_size).astype(np.int64)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    order = np.argsort(coord[:, 2], kind="stable")
    order = order[ok[order]]
    img = np.full(h * w, -1, dtype=np.int64)
    img[row[order] * w + col[order]] = region[order]
    img = img.reshape(h, w)
    empty = img < 0
    if empty.any() and not empty.all():  # for display: empty pixels take the nearest region (2 px)
        from scipy import ndimage

        dist, (ri, ci) = ndimage.distance_transform_edt(empty, return_indices=True)
        near = empty & (dist <= 2.0)
        img[near] = img[ri[near], ci[near]]
    return img


def render_sample(directory: str | os.PathLike, index: int, *, min_width: int = 360):
    """PIL image: BEV image | teacher masks | refined regions of sample ``index``."""
    from PIL import Image, ImageDraw

    from .store import DistillationDataset

    ds = DistillationDataset(directory, as_numpy=True, images=True)
    if not -len(ds) <= index < len(ds):
        raise InputError(f"INDEX: expected 0..{len(ds) - 1}, got {index}")
    s = ds.read(index)
    meta = ds.samples[index]
    bev = np.asarray(s["bev"])
    masks = np.asarray(s["mask2d"])
    size = float(ds.manifest["settings"]["block_size"])
    reg = _region_image(np.asarray(s["coord"]), np.asarray(s["region"]), bev.shape[:2],
                        meta["pixel_size"], size)
    panels = [bev, colorize(masks), colorize(reg)]
    titles = [
        f"BEV {bev.shape[1]}x{bev.shape[0]} @ {meta['pixel_size']:.2f} m",
        f"teacher: {meta['n_masks']} masks",
        f"refined: {meta['n_regions']} regions",
    ]
    scale = max(1, int(np.ceil(min_width / max(1, bev.shape[1]))))
    ims = [Image.fromarray(p).resize((p.shape[1] * scale, p.shape[0] * scale), Image.NEAREST)
           for p in panels]
    pad, head = 8, 22
    w = sum(im.width for im in ims) + pad * (len(ims) + 1)
    h = max(im.height for im in ims) + head + pad + 18
    canvas = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    x = pad
    for im, title in zip(ims, titles):
        canvas.paste(im, (x, head))
        draw.text((x, 4), title, fill=(0, 0, 0))
        x += im.width + pad
    caption = (f"sample {index}: {os.path.basename(meta['source'])} block "
               f"{tuple(meta['block'])}, {meta['n_points']} points")
    draw.text((pad, h - 16), caption, fill=(0, 0, 0))
    ds.close()
    return canvas
