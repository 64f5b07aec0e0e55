"""Bird's-eye-view image of a block (paper Eq. 1: pi(x, y, z) = (x, y)).

:func:`render_block` rasterises a block with :func:`overseg.ops.rasterize_bev` at a pixel size
chosen from the point density (:func:`choose_pixel_size`), fills small holes (empty pixels
within ``max_hole`` pixels of an occupied one take the values of the nearest occupied pixel)
and turns it into the 8-bit 3-channel image a 2D segmenter sees, with
:func:`overseg.ops.bev_to_uint8` (height shading, intensity, colour when present).
Filling only changes the picture: each point keeps the pixel it falls in.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .. import ops
from .._validate import as_points, check_positive
from ..errors import InputError

__all__ = ["BlockImage", "choose_pixel_size", "fill_holes", "render_block"]


@dataclass(frozen=True)
class BlockImage:
    """A rendered block.

    Attributes
    ----------
    image : (H, W, 3) uint8
        What the teacher sees.
    pixel_index : (n,) int64
        Pixel of each block point (row * W + col), -1 outside the footprint.
    occupied : (H, W) bool
        Pixels that hold at least one point.
    filled : (H, W) bool
        Pixels with a value after hole filling (occupied or filled).
    bounds : (xmin, ymin, xmax, ymax)
        Footprint in the block's local frame.
    pixel_size : float
    """

    image: np.ndarray
    pixel_index: np.ndarray
    occupied: np.ndarray
    filled: np.ndarray
    bounds: tuple[float, float, float, float]
    pixel_size: float

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.image.shape[0]), int(self.image.shape[1]))


def choose_pixel_size(
    xy,
    *,
    pixel_range: tuple[float, float] = (0.1, 0.25),
    points_per_pixel: float = 2.0,
) -> float:
    """Pixel size giving about ``points_per_pixel`` points per occupied pixel, clipped to range.

    The density is measured over the occupied 1 m cells, so a half-empty block is not
    mistaken for a sparse one.
    """
    arr = np.asarray(xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise InputError(f"xy: expected shape (N, 2) or (N, 3), got shape {arr.shape}")
    lo, hi = float(pixel_range[0]), float(pixel_range[1])
    if not (0 < lo <= hi):
        raise InputError(f"pixel_range: expected 0 < min <= max, got {pixel_range!r}")
    check_positive(points_per_pixel, "points_per_pixel")
    if len(arr) == 0:
        return hi
    cells = np.floor(arr[:, :2] - arr[:, :2].min(axis=0)).astype(np.int64)
    key = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]
    area = float(len(np.unique(key)))  # m^2 of occupied 1 m cells
    density = len(arr) / max(area, 1.0)
    size = float(np.sqrt(points_per_pixel / density))
    return float(np.clip(size, lo, hi))


def fill_holes(image: np.ndarray, occupied: np.ndarray, max_hole: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Copy the nearest occupied pixel into empty pixels at most ``max_hole`` pixels away.

    Returns the filled image (same dtype) and the mask of pixels that now hold a value.
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.all() or not occ.any() or max_hole <= 0:
        return image.copy(), occ.copy()
    dist, (ri, ci) = ndimage.distance_transform_edt(~occ, return_indices=True)
    take = (~occ) & (dist <= max_hole)
    out = image.copy()
    out[take] = image[ri[take], ci[take]]
    return out, occ | take


def render_block(
    xyz_local,
    *,
    bounds: tuple[float, float, float, float],
    pixel_size: float,
    attrs=None,
    max_hole: int = 3,
    threads: int = 0,
) -> BlockImage:
    """Rasterise a block (local float32 coordinates) into the teacher's 8-bit image.

    Parameters
    ----------
    xyz_local : (n, 3) block coordinates relative to the block origin.
    bounds : footprint (xmin, ymin, xmax, ymax) in the same frame.
    pixel_size : pixel edge in metres.
    attrs : optional (n, C) per-point attributes averaged per pixel (intensity, colour).
    max_hole : largest gap (pixels) that hole filling bridges.
    """
    pts = as_points(xyz_local, "xyz_local")
    raster = ops.rasterize_bev(pts, float(pixel_size), bounds=tuple(float(b) for b in bounds), attrs=attrs, threads=threads)
    img = np.asarray(raster.image)
    count_ch = list(raster.channels).index("count")
    occupied = img[..., count_ch] > 0
    filled_img, filled = fill_holes(img, occupied, max_hole=max_hole)
    raster_filled = dataclasses.replace(raster, image=np.ascontiguousarray(filled_img, dtype=img.dtype))
    image = np.asarray(ops.bev_to_uint8(raster_filled), dtype=np.uint8)
    if image.shape != img.shape[:2] + (3,):
        raise RuntimeError(f"bev_to_uint8 returned shape {image.shape}, expected {img.shape[:2] + (3,)}")
    image = image.copy()
    image[~filled] = 0
    return BlockImage(
        image=image,
        pixel_index=np.asarray(raster.pixel_index, dtype=np.int64),
        occupied=occupied,
        filled=filled,
        bounds=tuple(float(b) for b in raster.bounds),
        pixel_size=float(raster.pixel_size),
    )
