"""Material-dependent LiDAR attributes of the synthetic scenes (``attributes=True``).

Every point of a scene gets a material (:data:`MATERIAL_NAMES`, finer than its class: asphalt
and grass are both ``ground``, a flat roof and a terrace are both ``building``). From the
material, the surface normal, the beam and the sensor that recorded the point,
:meth:`Renderer.render` draws

- **intensity**: the material's reflectance (mean and relative spread per material, times an
  optional per-object factor), times ``|cos|`` of the incidence angle (Lambertian), times a
  range falloff ``(r0^2 + r_ref^2) / (r0^2 + r^2)`` (1 at the scene's reference range), then
  the calibration of the sensor that recorded the point (a gain and an offset per
  ``point_source_id``: flight line, scanner head or station), plus a small additive noise;
- **RGB** (with ``rgb=True``): the material's colour (or a per-object palette colour), shaded
  by the sun (``0.45 + 0.55 max(n . sun, 0)``) or, indoors, by a soft ambient term, with
  multiplicative and per-channel noise;
- **NIR** (with ``nir=True``): the material's near-infrared reflectance with the same shading.

Return numbers are decided by the scene (it knows which pulses pass a canopy or straddle an
edge); see each scene module. All draws use the renderer's own random generator, a stream
separate from the geometry, so the points of a scene are the same with and without
``attributes=True``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "MATERIAL_NAMES", "MATERIALS", "Renderer", "Surfaces", "random_normals", "material_id",
    "material_rgb",
]  # fmt: skip

# name, reflectance (0-1, normal incidence at the reference range), relative spread,
# colour (RGB 0-255), NIR reflectance (0-1)
MATERIALS: tuple[tuple[str, float, float, tuple[int, int, int], float], ...] = (
    ("asphalt", 0.10, 0.10, (70, 70, 75), 0.10),  # roads
    ("concrete", 0.30, 0.08, (165, 160, 150), 0.32),  # sidewalks, curbs
    ("paving", 0.26, 0.10, (150, 140, 125), 0.28),  # plazas, parking, yards
    ("grass", 0.46, 0.15, (85, 125, 55), 0.58),  # lawns, parks, gardens
    ("roof_tiles", 0.32, 0.10, (160, 65, 50), 0.36),  # pitched roofs, clay or concrete tiles
    ("roof_slate", 0.20, 0.08, (95, 95, 100), 0.18),  # pitched roofs, slate or sheet
    ("roof_flat", 0.15, 0.08, (85, 85, 90), 0.14),  # flat roofs: bitumen, gravel
    ("terrace", 0.42, 0.06, (180, 150, 115), 0.40),  # decking / stone tiles on flat roofs
    ("facade", 0.45, 0.06, (210, 200, 185), 0.34),  # plaster and brick walls
    ("glass", 0.05, 0.30, (40, 50, 60), 0.04),  # windows
    ("leaves", 0.40, 0.25, (45, 95, 40), 0.62),  # broadleaf crowns
    ("needles", 0.30, 0.22, (35, 80, 45), 0.48),  # conifer crowns
    ("bark", 0.22, 0.12, (90, 70, 50), 0.30),  # trunks
    ("hedge", 0.33, 0.25, (70, 120, 45), 0.55),  # bushes, hedges
    ("car_paint", 0.40, 0.30, (150, 150, 155), 0.30),  # times the paint's brightness
    ("metal", 0.50, 0.10, (120, 120, 125), 0.45),  # poles, street lights
    ("floor_wood", 0.40, 0.06, (150, 110, 70), 0.45),
    ("floor_tile", 0.55, 0.05, (130, 130, 135), 0.50),
    ("wall_paint", 0.65, 0.04, (225, 220, 210), 0.60),
    ("ceiling", 0.70, 0.04, (240, 240, 240), 0.65),
    ("wood", 0.35, 0.08, (120, 80, 50), 0.42),  # furniture
    ("laminate", 0.60, 0.06, (200, 200, 195), 0.55),
    ("plastic", 0.20, 0.10, (60, 60, 70), 0.15),
    ("fabric", 0.30, 0.12, (90, 110, 140), 0.35),
)

#: Material ids of the ``material`` attribute (uint8) -> name.
MATERIAL_NAMES: dict[int, str] = {i: m[0] for i, m in enumerate(MATERIALS)}
_ID = {m[0]: i for i, m in enumerate(MATERIALS)}
_REFL = np.array([m[1] for m in MATERIALS], np.float64)
_SPREAD = np.array([m[2] for m in MATERIALS], np.float64)
_RGB = np.array([m[3] for m in MATERIALS], np.float64)
_NIR = np.array([m[4] for m in MATERIALS], np.float64)


def material_id(name: str) -> int:
    """The id of a material by name (KeyError for an unknown name)."""
    return _ID[name]


def material_rgb(mat: np.ndarray) -> np.ndarray:
    """(m, 3) colours (0-255, float64) of material ids ``mat``."""
    return _RGB[np.asarray(mat, np.int64)]


def random_normals(rng: np.random.Generator, m: int) -> np.ndarray:
    """(m, 3) unit vectors uniform on the sphere (leaf orientations)."""
    v = rng.standard_normal((m, 3))
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


class Renderer:
    """Draws intensity, colour and NIR of points from their material and geometry.

    Parameters
    ----------
    rng:
        The attribute stream (never the geometry's).
    n_sources:
        Sensors (flight lines, scanner heads, stations) with ids ``1..n_sources``; each gets a
        calibration gain in [0.8, 1.25] and offset in [-0.03, 0.05] (reflectance units).
    r_ref, r0:
        Reference range (falloff 1) and the near-range softening of the ``1/r^2`` falloff (m).
    sun:
        Outdoors: shade colours by a random sun (elevation 30-60 degrees); indoors: ambient.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        n_sources: int,
        *,
        r_ref: float,
        r0: float,
        sun: bool,
        rgb: bool,
        nir: bool,
    ) -> None:
        self.rng = rng
        self.n_sources = int(n_sources)
        self.gain = np.concatenate([[1.0], rng.uniform(0.8, 1.25, self.n_sources)])
        self.offset = np.concatenate([[0.0], rng.uniform(-0.03, 0.05, self.n_sources)])
        self.r_ref, self.r0 = float(r_ref), float(r0)
        if sun:
            el = np.radians(rng.uniform(30.0, 60.0))
            az = rng.uniform(0.0, 2 * np.pi)
            self.sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        else:
            self.sun = None
        self.rgb, self.nir = bool(rgb), bool(nir)

    def calibration(self) -> list[dict]:
        """Gain and offset of each sensor (for ``meta``)."""
        return [
            {"point_source_id": i, "gain": float(self.gain[i]), "offset": float(self.offset[i])}
            for i in range(1, self.n_sources + 1)
        ]

    def _shade(self, normal: np.ndarray) -> np.ndarray:
        if self.sun is None:
            return 0.8 + 0.2 * np.abs(normal[:, 2])
        return 0.45 + 0.55 * np.maximum(normal @ self.sun, 0.0)

    def render(
        self,
        mat: np.ndarray,
        normal: np.ndarray,
        ray: np.ndarray,
        src: np.ndarray,
        *,
        gain: np.ndarray | None = None,
        base_rgb: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Intensity (0-1), colour (0-255, or None) and NIR (0-1, or None) of ``m`` points.

        ``mat`` (m,) material ids; ``normal`` (m, 3) unit surface normals; ``ray`` (m, 3)
        sensor-to-point vectors (their length is the range); ``src`` (m,) sensor ids;
        ``gain`` (m,) an optional per-object reflectance factor; ``base_rgb`` (m, 3) optional
        per-object colours replacing the material's.
        """
        rng = self.rng
        m = len(mat)
        mat = np.asarray(mat, np.int64)
        rr = np.linalg.norm(ray, axis=1)
        cosi = np.abs(np.einsum("ij,ij->i", normal, ray)) / np.maximum(rr, 1e-9)
        cosi = np.clip(cosi, 0.05, 1.0)
        fall = (self.r0**2 + self.r_ref**2) / (self.r0**2 + rr * rr)
        refl = _REFL[mat] if gain is None else _REFL[mat] * gain
        refl = refl * np.maximum(1.0 + _SPREAD[mat] * rng.standard_normal(m), 0.02)
        inten = refl * cosi * fall
        inten = self.gain[src] * inten + self.offset[src] + 0.005 * rng.standard_normal(m)
        col = nir = None
        shade = self._shade(normal) if (self.rgb or self.nir) else None
        if self.rgb:
            base = _RGB[mat] if base_rgb is None else np.asarray(base_rgb, np.float64)
            col = base * (shade * (1.0 + 0.05 * rng.standard_normal(m)))[:, None]
            col += 5.0 * rng.standard_normal((m, 3))
        if self.nir:
            nir = _NIR[mat] * shade * (1.0 + 0.08 * rng.standard_normal(m))
        return inten, col, nir


_LUMA = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 luminance of an RGB colour


class Surfaces:
    """The surface of ``m`` points that a scene fills in, class of object by class of object:
    material ids ``mat``, unit normals ``normal`` (up until set), base colours ``base`` where
    ``custom`` is set (an object's palette colour; elsewhere the material's own) and a
    per-object reflectance factor ``gain`` (1 until set)."""

    def __init__(self, m: int) -> None:
        self.mat = np.zeros(m, np.int64)
        self.normal = np.zeros((m, 3))
        self.normal[:, 2] = 1.0
        self.base = np.zeros((m, 3))
        self.custom = np.zeros(m, bool)
        self.gain = np.ones(m)

    def colour(self, idx: np.ndarray, palette: np.ndarray, ci: np.ndarray) -> None:
        """Points ``idx`` take their object's colour: ``palette`` at its colour index ``ci``."""
        self.base[idx] = palette[ci[idx] % len(palette)]
        self.custom[idx] = True

    def paint(self, idx: np.ndarray, material: Any, palette: np.ndarray, ci: np.ndarray) -> None:
        """Points ``idx`` get ``material`` (an id, or one per point) and their object's colour."""
        self.mat[idx] = material
        self.colour(idx, palette, ci)

    def paint_body(self, idx: np.ndarray, material: int, palette: np.ndarray,
                   ci: np.ndarray) -> None:
        """As :meth:`paint`, and the colour also sets the reflectance (car paint: a light car
        reflects more than a dark one): ``gain`` 0.25 + 1.5 x the colour's luminance (0-1)."""
        self.paint(idx, material, palette, ci)
        self.gain[idx] = 0.25 + 1.5 * (self.base[idx] @ _LUMA / 255.0)

    def leaves(self, rng: np.random.Generator, idx: np.ndarray) -> None:
        """Leaf orientations (:func:`random_normals`) as the normals of points ``idx``."""
        if len(idx):
            self.normal[idx] = random_normals(rng, len(idx))

    def render(self, renderer: Renderer, ray: np.ndarray, src: np.ndarray,
               gain: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """:meth:`Renderer.render` of these surfaces, with reflectance factors ``gain``."""
        return renderer.render(
            self.mat, self.normal, ray, src, gain=gain,
            base_rgb=np.where(self.custom[:, None], self.base, material_rgb(self.mat)),
        )  # fmt: skip
