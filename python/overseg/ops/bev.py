"""Bird's-eye-view rasters, their 8-bit rendering and the lifting of 2D masks back to
points (``cpp/bindings/bev.cpp``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_float_matrix,
    as_index_array,
    as_points,
    check_count,
    check_number,
    check_positive,
    check_threads,
    describe,
)
from .common import call

__all__ = [
    "BevRaster",
    "rasterize_bev",
    "bev_to_uint8",
    "lift_masks",
    "point_bounds",
    "height_over_ground",
    "BEV_MODES",
]


BEV_MODES = ("hillshade", "color", "auto")
_MAX_BEV_PIXELS = 1 << 28
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"))


@dataclass(frozen=True)
class BevRaster:
    """Result of :func:`rasterize_bev`.

    Attributes
    ----------
    image : (H, W, C) float32
        Channels named by ``channels``: ``max_z``, ``min_z``, ``count``, then the mean of
        each attribute column. Empty pixels have count 0 and NaN in every other channel.
    pixel_index : (N,) int64
        ``row * W + col`` of each point, -1 for points outside ``bounds``.
    channels : tuple of str
    bounds : (xmin, ymin, xmax, ymax) float
        The rasterised footprint. Pixel (row, col) covers x in ``[xmin + col * s, xmin +
        (col + 1) * s)`` and y in ``(ymax - (row + 1) * s, ymax - row * s]``: row 0 is the
        max-y (north) edge. The last row/column may reach past ``ymin``/``xmax`` when the
        span is not a multiple of the pixel size.
    pixel_size : float
    """

    image: np.ndarray
    pixel_index: np.ndarray
    channels: tuple
    bounds: tuple
    pixel_size: float

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return (int(self.image.shape[0]), int(self.image.shape[1]))

    def channel(self, name: str) -> np.ndarray:
        """(H, W) view of one channel."""
        if name not in self.channels:
            raise InputError(f"name: expected one of {self.channels}, got {name!r}")
        return self.image[..., self.channels.index(name)]


def _bev_cells(span: float, pixel_size: float) -> int:
    # same rule as overseg::bev_cells: a span that is a multiple of the pixel up to
    # rounding does not get an extra column
    return max(1, int(np.ceil(span / pixel_size - 1e-9)))


def _default_attr_names(c: int) -> tuple:
    if c == 1:
        return ("intensity",)
    if c == 3:
        return ("red", "green", "blue")
    if c == 4:
        return ("intensity", "red", "green", "blue")
    return tuple(f"attr{i}" for i in range(c))


def rasterize_bev(
    xyz: Any,
    pixel_size: float,
    bounds: Optional[Sequence[float]] = None,
    attrs: Any = None,
    *,
    attr_names: Optional[Sequence[str]] = None,
    threads: int = 0,
) -> BevRaster:
    """Bird's-eye-view raster of a cloud (projection pi(x, y, z) = (x, y), paper Eq. 1).

    Parameters
    ----------
    xyz : (N, 3) float32/float64 array or tensor
        Any frame; pixel positions are computed in float64, so UTM coordinates are exact
        to well below a pixel.
    pixel_size : float
        Pixel edge length, > 0.
    bounds : (xmin, ymin, xmax, ymax), optional
        Footprint; points outside the closed rectangle get pixel -1. Default: the xy
        bounding box of the points. ``W = max(1, ceil((xmax - xmin) / pixel_size))``,
        ``H`` likewise from the y span.
    attrs : (N,) or (N, C) float array, optional
        Per-point attributes averaged per pixel (float64 sums, ascending point order).
    attr_names : C strings, optional
        Channel names of ``attrs``. Default by column count: 1 -> ``intensity``,
        3 -> ``red, green, blue``, 4 -> ``intensity, red, green, blue``, otherwise
        ``attr0..``. :func:`bev_to_uint8` looks for these names.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    BevRaster
        Identical for any thread count (points are radix-sorted by pixel and reduced in
        a fixed order).
    """
    pts = as_points(xyz, "xyz")
    ps = check_positive(pixel_size, "pixel_size")
    threads = check_threads(threads)
    n = len(pts)
    if attrs is None:
        att = np.zeros((0, 0), dtype=pts.dtype)
        c = 0
    else:
        a = as_array(attrs, "attrs")
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        att = as_float_matrix(a, "attrs")
        if len(att) != n:
            raise InputError(f"attrs: expected one row per point ({n}), got {len(att)}")
        c = att.shape[1]
        if c == 0:
            att = np.zeros((0, 0), dtype=pts.dtype)
    if attr_names is None:
        names = _default_attr_names(c)
    else:
        names = tuple(str(s) for s in attr_names)
        if len(names) != c:
            raise InputError(
                f"attr_names: expected {c} names (one per attrs column), got {len(names)}"
            )
    channels = ("max_z", "min_z", "count") + names
    if len(set(channels)) != len(channels):
        raise InputError(
            "attr_names: expected names distinct from each other and from max_z/min_z/count, "
            f"got {names}"
        )
    if bounds is None:
        if n == 0:
            return BevRaster(
                np.zeros((0, 0, 3 + c), np.float32),
                np.zeros(0, np.int64),
                channels,
                (0.0, 0.0, 0.0, 0.0),
                ps,
            )
        # per-column reductions (a strided (N, 2) reduction over axis 0 is ~20x slower)
        b = (
            float(pts[:, 0].min()),
            float(pts[:, 1].min()),
            float(pts[:, 0].max()),
            float(pts[:, 1].max()),
        )
    else:
        barr = as_array(bounds, "bounds").astype(np.float64, copy=False).reshape(-1)
        if (
            barr.shape != (4,)
            or not np.isfinite(barr).all()
            or barr[2] < barr[0]
            or barr[3] < barr[1]
        ):
            raise InputError(
                "bounds: expected 4 finite values (xmin, ymin, xmax, ymax) with xmax >= xmin "
                "and ymax >= ymin, "
                f"got {list(barr) if barr.size <= 8 else describe(barr)}"
            )
        b = tuple(float(v) for v in barr)
    w = _bev_cells(b[2] - b[0], ps)
    h = _bev_cells(b[3] - b[1], ps)
    if h * w > _MAX_BEV_PIXELS:
        raise InputError(
            f"pixel_size: {ps} gives a {h} x {w} raster (over 2**28 pixels) for bounds {b}; "
            "choose a larger pixel_size"
        )
    suffix = (
        ("f32" if pts.dtype == np.float32 else "f64")
        + "_"
        + ("f32" if att.dtype == np.float32 else "f64")
    )
    fn = getattr(_core, "rasterize_bev_" + suffix)
    image, pix = call(fn, pts, att, b[0], b[1], b[2], b[3], ps, threads)
    return BevRaster(image, pix, channels, b, ps)


def bev_to_uint8(
    raster: BevRaster,
    *,
    mode: str = "hillshade",
    fill_holes: bool = True,
    max_hole_area: int = 64,
    azimuth: float = 315.0,
    altitude: float = 45.0,
    range_scale: float = 3.0,
    threads: int = 0,
) -> np.ndarray:
    """8-bit RGB picture of a BEV raster for a 2D segmenter (SAM or a graph-based one).

    ``mode="hillshade"`` (default) stacks three cues that separate objects seen from above:

    - R: hillshade of the max-z surface (light from ``azimuth`` 315 deg = north-west,
      ``altitude`` 45 deg; a flat pixel is ``round(255 * sin(45 deg)) = 180``), so roof
      planes, ridges and walls show as edges;
    - G: max-z stretched between its 2nd and 98th percentile over the occupied pixels
      (robust to outliers; 128 when the block is flat);
    - B: mean ``intensity`` stretched the same way when the raster has that channel, else
      the height range ``max_z - min_z`` per pixel, ``range_scale`` metres = 255 (large
      in vegetation and at walls, near 0 on roofs and ground).

    ``mode="color"`` returns the mean ``red/green/blue`` (or ``r/g/b``) channels scaled
    by 255, or by 65535 when any value exceeds 255 (16-bit LAS colour): the closest to
    the natural images SAM was trained on. ``mode="auto"`` picks "color" when the raster
    has colour channels, else "hillshade".

    Parameters
    ----------
    raster : BevRaster
    mode : {"hillshade", "color", "auto"}
    fill_holes : bool
        Fill empty regions (4-connected) of at most ``max_hole_area`` pixels from their
        neighbours (mean of the occupied 8-neighbours, from the rim inwards) before
        shading; larger empty areas stay black (0, 0, 0).
    max_hole_area : int
        Largest hole, in pixels, that is filled.
    azimuth, altitude : float
        Light direction of the hillshade, degrees (azimuth clockwise from north).
    range_scale : float
        Height range (metres) shown at full blue.
    threads : int

    Returns
    -------
    (H, W, 3) uint8
    """
    if not isinstance(raster, BevRaster):
        raise InputError(
            f"raster: expected a BevRaster from ops.rasterize_bev, got {type(raster).__name__}"
        )
    if mode not in BEV_MODES:
        raise InputError(f"mode: expected one of {BEV_MODES}, got {mode!r}")
    max_hole_area = check_count(max_hole_area, "max_hole_area", minimum=0)
    azimuth = check_number(azimuth, "azimuth")
    altitude = check_number(altitude, "altitude")
    range_scale = check_positive(range_scale, "range_scale")
    threads = check_threads(threads)
    ch = tuple(raster.channels)
    img = np.asarray(raster.image)
    if img.ndim != 3 or img.shape[2] != len(ch):
        raise InputError(f"raster.image: expected shape (H, W, {len(ch)}), got {describe(img)}")
    for need in ("max_z", "min_z", "count"):
        if need not in ch:
            raise InputError(f"raster.channels: expected a {need!r} channel, got {ch}")
    h, w = img.shape[:2]
    if h == 0 or w == 0:
        return np.zeros((h, w, 3), np.uint8)
    colors = next((names for names in _COLOR_NAMES if all(nm in ch for nm in names)), None)
    if mode == "auto":
        mode = "color" if colors is not None else "hillshade"
    if mode == "color" and colors is None:
        raise InputError(
            f"mode: 'color' needs red/green/blue (or r/g/b) channels, the raster has {ch}"
        )
    idx = [
        ch.index("max_z"),
        ch.index("min_z"),
        ch.index("count"),
        ch.index("intensity") if "intensity" in ch else -1,
    ]
    idx += [ch.index(c) for c in colors] if colors is not None else [-1, -1, -1]
    image = np.ascontiguousarray(img, dtype=np.float32)
    return call(
        _core.bev_render,
        image,
        idx,
        1 if mode == "color" else 0,
        bool(fill_holes),
        int(max_hole_area),
        float(raster.pixel_size),
        float(azimuth),
        float(altitude),
        float(range_scale),
        threads,
    )


def lift_masks(label_image: Any, pixel_index: Any, *, threads: int = 0) -> np.ndarray:
    """Per-point region id from a 2D label image (paper Eq. 2: S_j = {p | pi(p) in M_j}).

    Parameters
    ----------
    label_image : (H, W) integer array
        Region id per pixel, -1 = no region (e.g. a teacher's mask image).
    pixel_index : (N,) integer array
        Pixel ``row * W + col`` of each point (``BevRaster.pixel_index``), -1 = none.
    threads : int

    Returns
    -------
    (N,) int64
        ``label_image.flat[pixel_index]``, -1 where the pixel index or the label is -1.
    """
    lab = as_array(label_image, "label_image")
    if lab.ndim != 2:
        raise InputError(f"label_image: expected a 2-D (H, W) integer array, got {describe(lab)}")
    dtype = np.int32 if lab.dtype == np.int32 else np.int64
    lab = as_index_array(lab, "label_image", ndim=2, low=-1, dtype=dtype)
    pix = as_index_array(pixel_index, "pixel_index", low=-1, high=max(lab.size, 0) or 0)
    threads = check_threads(threads)
    fn = _core.lift_masks_i32 if lab.dtype == np.int32 else _core.lift_masks_i64
    return call(fn, lab, pix, threads)


def point_bounds(xyz: Any, *, threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the per-axis minimum and maximum of (N, 3) points as float64 (3,) arrays,
    exact (the values of ``xyz[:, a].min()`` / ``.max()``) and over the threads; ``+inf`` /
    ``-inf`` for no points."""
    pts = as_points(xyz, "xyz")
    fn = _core.point_bounds_f32 if pts.dtype == np.float32 else _core.point_bounds_f64
    lo, hi = call(fn, pts, check_threads(threads))
    return np.array(lo, dtype=np.float64), np.array(hi, dtype=np.float64)


def height_over_ground(xyz: Any, pixel: Any, ground: Any, *, threads: int = 0) -> np.ndarray:
    """(N,) float32 height of every point over a ground raster, in one pass over the threads:
    ``np.maximum(z - g, 0.0).astype(np.float32)`` with ``g = ground.ravel()[pixel]`` in
    float64 (``ground.ravel()[0]`` for a pixel < 0; the lowest z where ``g`` is not finite),
    bit for bit (what :func:`overseg.spatial.height_above_ground` needs after its minimum
    filter).

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 points (z in column 2)
    pixel : (N,) integer flat raster index of every point (e.g. ``rasterize_bev``'s
        ``pixel_index``), < ``ground.size``
    ground : float raster (any shape), read as float64
    threads : int
    """
    pts = as_points(xyz, "xyz")
    pix = as_index_array(pixel, "pixel", length=len(pts))
    g = np.ascontiguousarray(np.asarray(ground, dtype=np.float64).reshape(-1))
    if len(pts) and g.size == 0:
        raise InputError("ground: expected a non-empty raster")
    fn = _core.height_over_ground_f32 if pts.dtype == np.float32 else _core.height_over_ground_f64
    return call(fn, pts, pix, g, check_threads(threads))
