"""Bird's-eye-view image of a block (paper Eq. 1: pi(x, y, z) = (x, y)).

:func:`render_block` rasterises a block with :func:`overseg.ops.rasterize_bev` at a pixel size
chosen from the point density (:func:`choose_pixel_size`) and turns it into the 8-bit
3-channel image a 2D segmenter sees with :func:`overseg.ops.bev_to_uint8`: hillshade of the
top surface, stretched height and intensity (or the height range), or the points' colour
(``mode="color"``/``"auto"``), after filling empty holes of at most ``max_hole_area`` pixels.
Sparse scans (a few points per m^2, or scan-line patterns) leave gaps between occupied
pixels that are not enclosed holes; they are closed first by :func:`fill_gaps` (each empty
pixel within ``fill_radius`` pixels of an occupied one takes its nearest occupied pixel's
values; the radius follows the density by default). Filling only changes the picture: each
point keeps the pixel it falls in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .. import ops
from ..errors import InputError
from ..validation import (
    as_array,
    as_float_array,
    as_points,
    check_nonnegative,
    check_number,
    check_positive,
    describe,
)

__all__ = [
    "BlockImage",
    "point_density",
    "choose_pixel_size",
    "auto_fill_radius",
    "fill_gaps",
    "render_block",
]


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
        Pixels that show something after hole filling (occupied or filled hole).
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


def point_density(xy) -> float:
    """Points per m^2 over the occupied 1 m cells of ``xy`` (so empty areas do not count)."""
    arr = as_float_array(xy, "xy", ndims=(2,))
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise InputError(f"xy: expected shape (N, 2) or (N, 3), got shape {arr.shape}")
    if len(arr) == 0:
        return 0.0
    cells = np.floor(arr[:, :2] - arr[:, :2].min(axis=0)).astype(np.int64)
    key = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]
    return len(arr) / float(max(len(np.unique(key)), 1))


def auto_fill_radius(
    density: float, pixel_size: float, *, points: float = 2.0, max_radius: int = 4
) -> int:
    """Smallest radius (pixels, 1..max_radius) whose disc holds about ``points`` points."""
    check_number(density, "density")
    check_positive(pixel_size, "pixel_size")
    check_positive(points, "points")
    check_positive(max_radius, "max_radius", integer=True)
    if density <= 0:
        return 1
    r = np.sqrt(points / (np.pi * density * pixel_size**2))
    return int(np.clip(np.ceil(r), 1, max_radius))


def fill_gaps(
    image: np.ndarray, occupied: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Copy the nearest occupied pixel into empty pixels at most ``radius`` pixels away.

    Returns the filled (H, W, C) image and the mask of pixels that now hold a value.
    """
    img = as_array(image, "image")
    occ = as_array(occupied, "occupied").astype(bool, copy=False)
    if img.ndim not in (2, 3) or occ.shape != img.shape[:2]:
        raise InputError(
            f"image/occupied: expected an (H, W[, C]) image and an (H, W) mask, got "
            f"{describe(img)} and {describe(occ)}"
        )
    check_nonnegative(radius, "radius", allow_inf=True)
    if radius <= 0 or occ.all() or not occ.any():
        return image, occ
    dist, (ri, ci) = ndimage.distance_transform_edt(~occ, return_indices=True)
    take = (~occ) & (dist <= radius)
    out = np.array(image, copy=True)
    out[take] = out[ri[take], ci[take]]
    return out, occ | take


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
    arr = as_float_array(xy, "xy", ndims=(2,))
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise InputError(f"xy: expected shape (N, 2) or (N, 3), got shape {arr.shape}")
    lo, hi = float(pixel_range[0]), float(pixel_range[1])
    if not (0 < lo <= hi):
        raise InputError(f"pixel_range: expected 0 < min <= max, got {pixel_range!r}")
    check_positive(points_per_pixel, "points_per_pixel")
    if len(arr) == 0:
        return hi
    density = point_density(arr)
    size = float(np.sqrt(points_per_pixel / density))
    return float(np.clip(size, lo, hi))


def render_block(
    xyz_local,
    *,
    bounds: tuple[float, float, float, float],
    pixel_size: float,
    attrs=None,
    attr_names: Sequence[str] | None = None,
    mode: str = "hillshade",
    fill_radius: float | str = "auto",
    max_hole_area: int = 64,
    threads: int = 0,
) -> BlockImage:
    """Rasterise a block (local float32 coordinates) into the teacher's 8-bit image.

    Parameters
    ----------
    xyz_local : (n, 3) block coordinates relative to the block origin.
    bounds : footprint (xmin, ymin, xmax, ymax) in the same frame.
    pixel_size : pixel edge in metres.
    attrs : optional (n, C) per-point attributes averaged per pixel; ``attr_names`` names
        them (default by column count: intensity / red, green, blue / intensity + colour).
    mode : ``"hillshade"``, ``"color"`` or ``"auto"`` (see :func:`overseg.ops.bev_to_uint8`).
    fill_radius : gap filling radius in pixels (:func:`fill_gaps`); ``"auto"`` from the
        density (:func:`auto_fill_radius`), 0 = none.
    max_hole_area : empty holes up to this many pixels are filled.
    """
    pts = as_points(xyz_local, "xyz_local")
    pixel_size = check_positive(pixel_size, "pixel_size")
    box = as_float_array(bounds, "bounds", ndims=(1,))
    if box.shape != (4,):
        raise InputError(f"bounds: expected (xmin, ymin, xmax, ymax), got {describe(box)}")
    raster = ops.rasterize_bev(
        pts,
        float(pixel_size),
        bounds=tuple(float(b) for b in box),
        attrs=attrs,
        attr_names=None if attr_names is None else tuple(attr_names),
        threads=threads,
    )
    occupied = raster.channel("count") > 0
    if isinstance(fill_radius, str):
        if fill_radius != "auto":
            raise InputError(
                f"fill_radius: expected a number of pixels or 'auto', got {fill_radius!r}"
            )
        fill_radius = auto_fill_radius(point_density(pts), float(pixel_size)) if len(pts) else 0
    if fill_radius > 0:
        img, _ = fill_gaps(raster.image, occupied, float(fill_radius))
        raster = dataclasses.replace(raster, image=np.ascontiguousarray(img, dtype=np.float32))
    image = np.asarray(
        ops.bev_to_uint8(
            raster,
            mode=mode,
            fill_holes=max_hole_area > 0,
            max_hole_area=int(max_hole_area),
            threads=threads,
        ),
        dtype=np.uint8,
    )
    if image.shape != raster.shape + (3,):
        raise RuntimeError(
            f"bev_to_uint8 returned shape {image.shape}, expected {raster.shape + (3,)}"
        )
    filled = occupied | image.any(axis=2)
    return BlockImage(
        image=image,
        pixel_index=np.asarray(raster.pixel_index, dtype=np.int64),
        occupied=occupied,
        filled=filled,
        bounds=tuple(float(b) for b in raster.bounds),
        pixel_size=float(raster.pixel_size),
    )
