"""Labeled procedural LiDAR scenes for tests, demos, training and benchmarks.

:func:`generate_scene` builds a scene layout (terrain, buildings, trees, bushes, cars,
poles, or rooms with furniture), then simulates a scan of it, fully vectorised in numpy
and processed in chunks, so the cost is linear in the number of points (10M points in a
few seconds, memory a small multiple of the output):

``"urban"``
    UAV/airborne (ALS) top-down scan of a city quarter: a street grid with blocks cut
    into lots holding buildings (rectangular or L-shaped footprints; flat, gable or hip
    roofs), parks with broadleaf and conifer trees, gardens with bushes, parking lots;
    parked cars, poles/street lights and street trees along the roads. Pulses are uniform
    per m^2 (``density``, default 25 pts/m^2); each returns the highest surface under it,
    tree crowns let a share of pulses through (to the ground or inside the crown), and
    walls, poles and trunks get the sparse points an off-nadir scanner sees.
``"street"``
    Mobile mapping (MLS): a vehicle drives along a street with a profile scanner
    (rays in the plane perpendicular to the trajectory) and every ray is cast against the
    scene: facades with windows, parked cars, poles, street trees, front-yard bushes, road,
    curbs and sidewalks. Density falls with range and occlusion shadows appear naturally.
``"indoor"``
    Terrestrial scan of a floor of rooms (floor, four walls, ceiling) with tables,
    cabinets, crates and shelves; one scanner station per room, rays cast against the
    room and its furniture.

Semantic labels (``cloud.labels``, int64) follow :data:`CLASS_NAMES`; an ASPRS-like LAS
classification code of each class is :data:`ASPRS_CODES` (codes >= 64 are ASPRS
"user definable") and is stored in ``attributes["classification"]`` (uint8). Every object
has its own instance id (``attributes["instance"]``, int32; -1 for terrain). Intensity is
``attributes["intensity"]`` (uint16, class and object dependent with noise); ``rgb=True``
adds ``red``/``green``/``blue`` (uint16, LAS convention value*256).
The result is deterministic for given arguments and seed.

``attributes=True`` replaces that plain intensity and colour by material-dependent LiDAR
attributes (:mod:`.materials`; the sensors in :mod:`.als`, :mod:`.mls` and the indoor
stations): ``material`` (:data:`MATERIAL_NAMES`), intensity with incidence and range falloff
and a calibration per ``point_source_id`` (flight line, scanner head, station),
``return_number`` / ``number_of_returns``, shaded colours and optionally ``nir``. They come
from a random stream of their own, so the points and labels do not change.

Modules: :mod:`.common` (object table, terrain, cell index, output arrays, palettes),
:mod:`.urban_layout` and :mod:`.urban` (the ALS scene), :mod:`.street` (MLS),
:mod:`.indoor` (TLS), :mod:`.materials`, :mod:`.als`, :mod:`.mls` (attributes).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import PointCloud
from ..labelmaps import SYNTHETIC_CLASSES
from ..validation import check_count, check_nonnegative, check_positive
from . import indoor, street, urban
from .common import Output
from .materials import MATERIAL_NAMES

__all__ = [
    "CLASS_NAMES",
    "ASPRS_CODES",
    "CLASS_COLORS",
    "SCENE_KINDS",
    "MATERIAL_NAMES",
    "generate_scene",
]

#: Semantic classes of the synthetic scenes (label id -> name); the table itself lives in
#: :data:`overseg.labelmaps.SYNTHETIC_CLASSES` (the ``"synthetic"`` label map).
CLASS_NAMES: dict[int, str] = dict(enumerate(SYNTHETIC_CLASSES))

#: LAS classification code written for each class (ASPRS: 2 ground, 3 low vegetation,
#: 5 high vegetation, 6 building; 64+ user definable).
ASPRS_CODES: dict[int, int] = {0: 2, 1: 6, 2: 5, 3: 3, 4: 64, 5: 65, 6: 66, 7: 67, 8: 68, 9: 69}

#: A display colour per class (RGB 0-255).
CLASS_COLORS: dict[int, tuple[int, int, int]] = {
    0: (150, 130, 100),
    1: (220, 80, 60),
    2: (40, 150, 50),
    3: (140, 200, 80),
    4: (60, 90, 220),
    5: (240, 200, 30),
    6: (170, 150, 120),
    7: (200, 200, 210),
    8: (240, 240, 240),
    9: (160, 60, 180),
}

SCENE_KINDS = ("urban", "street", "indoor")

UTM_OFFSET = (500000.0, 5000000.0, 0.0)

_ATTRIBUTE_STREAM = 0x41545452  # second seed word of the attributes' random stream


def _check_kind(kind: Any) -> str:
    if not isinstance(kind, str) or kind not in SCENE_KINDS:
        raise InputError(f"kind: expected one of {SCENE_KINDS}, got {kind!r}")
    return kind


def _extent_xy(extent: Any, name: str = "extent") -> tuple[float, float] | None:
    if extent is None:
        return None
    if isinstance(extent, (int, float)) and not isinstance(extent, bool):
        vals = (float(extent), float(extent))
    else:
        try:
            vals = tuple(float(v) for v in extent)
        except (TypeError, ValueError):
            raise InputError(
                f"{name}: expected a size in metres or a (width, depth) pair, got {extent!r}"
            ) from None
        if len(vals) == 1:
            vals = (vals[0], vals[0])
        elif len(vals) == 4:
            vals = (vals[2] - vals[0], vals[3] - vals[1])
        elif len(vals) != 2:
            raise InputError(
                f"{name}: expected a size, a (width, depth) pair or (xmin, ymin, xmax, ymax), "
                f"got {extent!r}"
            )
    if not all(np.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"{name}: expected positive finite sizes, got {extent!r}")
    return vals  # type: ignore[return-value]


def generate_scene(
    kind: str = "urban",
    n_points: int = 200_000,
    seed: int = 0,
    extent: None | float | Sequence[float] = None,
    utm_offset: bool | Sequence[float] = False,
    *,
    density: float | None = None,
    rgb: bool = False,
    noise: float = 0.02,
    attributes: bool = False,
    nir: bool = False,
) -> PointCloud:
    """A labeled synthetic LiDAR scan.

    Parameters
    ----------
    kind:
        ``"urban"`` (UAV/ALS top-down), ``"street"`` (mobile mapping along a street) or
        ``"indoor"`` (rooms with furniture, terrestrial scanner).
    n_points:
        Exact number of points returned.
    seed:
        Random seed; equal arguments give identical clouds.
    extent:
        Scene size. ``"urban"``: side (m), (width, depth) or (xmin, ymin, xmax, ymax)
        (which also places the scene at (xmin, ymin));
        ``"street"``: street length (m); ``"indoor"``: floor plan (width, depth). When
        None the scene grows with ``n_points`` at the kind's default density (urban 25
        pulses/m^2, street ~5000 points per metre of street, indoor ~150k points per room).
    utm_offset:
        True adds (500000, 5000000, 0) to the coordinates; a 3-sequence adds that offset.
    density:
        Urban pulses per m^2, street points per metre of street, indoor points per room
        (ignored when ``extent`` fixes the size).
    rgb:
        Also produce ``red``/``green``/``blue`` attributes (uint16).
    noise:
        Sensor noise standard deviation in metres (vertical / along the range).
    attributes:
        Material-dependent LiDAR attributes (:mod:`overseg.synthetic.materials`): every point
        gets a ``material`` (uint8, :data:`MATERIAL_NAMES`), an ``intensity`` drawn from the
        material's reflectance with incidence-angle and range falloff and the calibration of
        the sensor that recorded it (``point_source_id``, uint16: the urban flight line, the
        street scanner head, the indoor station), ``return_number`` and
        ``number_of_returns`` (uint8: canopies, hedges, poles and edges give several returns,
        hard surfaces one) and, with ``rgb``, colours from the material shaded by the sun.
        The attributes come from a random stream of their own: the points, labels and
        instances are the same as with ``attributes=False`` (which keeps the plain
        class-dependent intensity and palette colours of earlier releases, bit for bit).
    nir:
        With ``attributes``, also a near-infrared ``nir`` attribute (uint16, 0-65535).

    Returns
    -------
    PointCloud with ``labels`` (int64 classes of :data:`CLASS_NAMES`), attributes
    ``intensity`` (uint16), ``instance`` (int32, -1 for terrain), ``classification``
    (uint8 ASPRS-like code, :data:`ASPRS_CODES`) and optionally ``red``/``green``/``blue``;
    ``meta`` holds the scene parameters and class names (with ``attributes``: also
    ``materials`` and the ``sensor``: flight lines / heads / stations and their calibration).
    """
    kind = _check_kind(kind)
    n = check_count(n_points, "n_points", minimum=0)
    seed = check_count(seed, "seed", minimum=0)
    ext = _extent_xy(extent)
    if density is not None:
        density = check_positive(density, "density")
    noise = check_nonnegative(noise, "noise")
    if utm_offset is True:
        offset = np.array(UTM_OFFSET)
    elif utm_offset is False or utm_offset is None:
        offset = np.zeros(3)
    else:
        try:
            offset = np.asarray(utm_offset, dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise InputError(
                f"utm_offset: expected a bool or 3 numbers, got {utm_offset!r}"
            ) from None
        if not np.all(np.isfinite(offset)):
            raise InputError(f"utm_offset: expected finite numbers, got {utm_offset!r}")
    if not isinstance(attributes, (bool, np.bool_)):
        raise InputError(f"attributes: expected True or False, got {attributes!r}")
    if not isinstance(nir, (bool, np.bool_)):
        raise InputError(f"nir: expected True or False, got {nir!r}")
    if nir and not attributes:
        raise InputError("nir: the near-infrared channel needs attributes=True")
    rng = np.random.default_rng(int(seed))
    # the attributes' own stream: the geometry's draws are the same with and without it
    arng = np.random.default_rng([int(seed), _ATTRIBUTE_STREAM]) if attributes else None
    nir = bool(nir)
    if n == 0:
        out, info = Output(0, rgb), {"extent": (0.0, 0.0, 0.0, 0.0)}
        if attributes:
            out.enable_attributes(nir)
    elif kind == "urban":
        out, info = urban.scan(n, rng, ext, float(density or 25.0), rgb, float(noise), arng, nir)
    elif kind == "street":
        out, info = street.scan(
            n, rng, ext, float(density or 5000.0), rgb, float(noise), arng, nir
        )
    else:
        out, info = indoor.scan(
            n, rng, ext, float(density or 150_000.0), rgb, float(noise), arng, nir
        )
    xyz = out.xyz
    if extent is not None and not isinstance(extent, (int, float)) and len(tuple(extent)) == 4:
        offset = offset + np.array(
            [float(extent[0]), float(extent[1]), 0.0]
        )  # (xmin, ymin, ...) origin
    if np.any(offset):
        xyz += offset
    codes = np.zeros(max(CLASS_NAMES) + 1, np.uint8)
    for k, v in ASPRS_CODES.items():
        codes[k] = v
    attrs: dict[str, np.ndarray] = {
        "intensity": out.intensity,
        "classification": codes[out.labels],
        "instance": out.instance,
    }
    if out.rgb is not None:
        attrs["red"] = np.ascontiguousarray(out.rgb[:, 0])
        attrs["green"] = np.ascontiguousarray(out.rgb[:, 1])
        attrs["blue"] = np.ascontiguousarray(out.rgb[:, 2])
    if out.attributes:
        attrs["return_number"] = out.return_number
        attrs["number_of_returns"] = out.number_of_returns
        attrs["point_source_id"] = out.point_source_id
        attrs["material"] = out.material
        if out.nir is not None:
            attrs["nir"] = out.nir
    x0, y0, x1, y1 = info["extent"]
    meta = {
        "format": "synthetic",
        "kind": kind,
        "seed": int(seed),
        "n_points": n,
        "extent": (x0 + offset[0], y0 + offset[1], x1 + offset[0], y1 + offset[1]),
        "offset": tuple(float(v) for v in offset),
        "class_names": dict(CLASS_NAMES),
        "asprs_codes": dict(ASPRS_CODES),
        **{k: v for k, v in info.items() if k != "extent"},
    }
    if out.attributes:
        meta["attributes"] = True
        meta["materials"] = dict(MATERIAL_NAMES)
    return PointCloud(xyz=xyz, attributes=attrs, labels=out.labels, meta=meta)
