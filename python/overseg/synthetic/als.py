"""The airborne sensor of the urban scene (``attributes=True``): flight lines, surface normals,
materials and return numbers of every point.

Flight lines run along x at a random altitude of 55-75 m with a 35 degree half field of view
and about 30 % side overlap (at least two lines); each point is recorded by one of the lines
whose swath covers it (``point_source_id`` 1..n), and each line has its own intensity
calibration (see :class:`.materials.Renderer`). Materials: the ground material under the point
(asphalt roads, concrete sidewalks, paving, grass), roofs by type and colour (clay tiles,
slate, flat roofs of bitumen/gravel, and terraces: a corner of 60 % of the flat roofs),
facades for wall points, leaves / needles / bark, hedge for bushes, car paint (reflectance
follows the paint's brightness), metal for poles.

Returns: hard surfaces give one return; a pulse whose footprint (0.15 m) straddles an
object's edge gives two (the point is the first); poles give two (the shaft is thin); tree
pulses follow the geometry's canopy draw: the canopy surface is the first of 1-4 returns,
a point inside the crown an intermediate one of 3-5, a pulse through the canopy the last of
2-4; bushes give 1-3 returns; partial returns carry 0.6 of the energy.
"""

from __future__ import annotations

import math

import numpy as np

from .common import (
    BUILDING,
    BUSH,
    CAR,
    CAR_RGB,
    POLE,
    ROOF_RGB,
    TREE,
    TREE_RGB,
    Terrain,
    hit_objects,
)  # fmt: skip
from .materials import Renderer, Surfaces, material_id
from .urban_layout import HEIGHT_FNS, gather, ground_material

__all__ = ["AlsSensor", "CANOPY_TOP", "CANOPY_INNER", "CANOPY_THROUGH", "VERTICAL"]

#: pulse categories the urban scan records per point (0: a plain top surface)
CANOPY_TOP, CANOPY_INNER, CANOPY_THROUGH, VERTICAL = 1, 2, 3, 4

_GROUND_MAT = np.array(
    [material_id(n) for n in ("asphalt", "concrete", "paving", "grass")], np.int64
)
_M = {
    n: material_id(n)
    for n in (
        "roof_tiles", "roof_slate", "roof_flat", "terrace", "facade", "leaves", "needles",
        "bark", "hedge", "car_paint", "metal",
    )
}  # fmt: skip
_EDGE_H = 0.15  # half footprint (m): the finite-difference step of normals and edges
_EDGE_DZ = 0.3  # a height step over the footprint that splits the pulse


def _choice(rng: np.random.Generator, values, p, m: int) -> np.ndarray:
    return np.asarray(values, np.int64)[rng.choice(len(values), size=m, p=p)]


class AlsSensor:
    """Flight lines, terraces and the renderer of one urban scene (draws from ``rng`` only)."""

    def __init__(self, rng, W: float, H: float, kind, P, terrain: Terrain, lay, rgb, nir):
        self.rng = rng
        self.kind, self.P, self.Pt = kind, P, P.T
        self.terrain, self.lay = terrain, lay
        self.altitude = float(rng.uniform(55.0, 75.0))
        half = self.altitude * math.tan(math.radians(35.0))
        n_lines = max(2, int(math.ceil(H / (1.4 * half))))
        self.spacing = H / n_lines
        self.lines_y = (np.arange(n_lines) + 0.5) * self.spacing
        self.half_swath = max(half, 0.65 * self.spacing)
        self.renderer = Renderer(
            rng, n_lines, r_ref=self.altitude, r0=20.0, sun=True, rgb=rgb, nir=nir
        )
        # terraces: a corner rectangle of 60 % of the flat roofs (main rectangle A)
        n_obj = len(kind)
        flat = (kind == BUILDING) & (P[:, 11] == 0) if n_obj else np.zeros(0, bool)
        has = flat & (rng.random(n_obj) < 0.6)
        fx, fy = rng.uniform(0.35, 0.6, n_obj), rng.uniform(0.35, 0.6, n_obj)
        cx, cy = rng.integers(0, 2, n_obj), rng.integers(0, 2, n_obj)
        w, d = P[:, 1] - P[:, 0], P[:, 3] - P[:, 2]
        tx0 = P[:, 0] + cx * (1 - fx) * w
        ty0 = P[:, 2] + cy * (1 - fy) * d
        self.terrace = np.stack(
            [np.where(has, tx0, 1.0), np.where(has, tx0 + fx * w, -1.0),
             np.where(has, ty0, 1.0), np.where(has, ty0 + fy * d, -1.0)], 1
        )  # fmt: skip

    def meta(self) -> dict:
        return {
            "kind": "als",
            "altitude": self.altitude,
            "lines_y": [float(v) for v in self.lines_y],
            "half_swath": float(self.half_swath),
            "calibration": self.renderer.calibration(),
            "n_terraces": int(np.sum(self.terrace[:, 1] > self.terrace[:, 0])),
        }

    # ------------------------------------------------------------------ pieces

    def _sources(self, y: np.ndarray) -> np.ndarray:
        """Line index (0-based) recording each point: the nearest line or, inside the overlap,
        either of the two covering lines."""
        n_lines = len(self.lines_y)
        i0 = np.clip(np.floor(y / self.spacing), 0, n_lines - 1).astype(np.int64)
        side = np.where(y >= self.lines_y[i0], 1, -1)
        i1 = np.clip(i0 + side, 0, n_lines - 1)
        covered = (i1 != i0) & (np.abs(y - self.lines_y[i1]) <= self.half_swath)
        other = covered & (self.rng.random(len(y)) < 0.5)
        return np.where(other, i1, i0)

    def _ground_normals(self, x, y):
        h = _EDGE_H
        t = self.terrain
        gx = (t(x + h, y) - t(x - h, y)) / (2 * h)
        gy = (t(x, y + h) - t(x, y - h)) / (2 * h)
        n = np.stack([-gx, -gy, np.ones_like(gx)], 1)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def _object_normals(self, x, y, o, kk):
        """Normals of an object's top surface by finite differences, and the edge flag."""
        fn = HEIGHT_FNS[int(kk)]
        g = gather(self.Pt, o)
        h = _EDGE_H
        z0, _ = fn(g, x, y)
        zs = [fn(g, x + dx, y + dy)[0] for dx, dy in ((h, 0), (-h, 0), (0, h), (0, -h))]
        zs = np.stack(zs, 1)
        ok = np.isfinite(z0)[:, None] & np.isfinite(zs)
        with np.errstate(invalid="ignore"):
            step = np.where(ok, np.abs(zs - z0[:, None]), np.inf)
        edge = np.any(step > _EDGE_DZ, axis=1)
        smooth = ~edge
        with np.errstate(invalid="ignore"):
            gx = np.where(smooth, (zs[:, 0] - zs[:, 1]) / (2 * h), 0.0)
            gy = np.where(smooth, (zs[:, 2] - zs[:, 3]) / (2 * h), 0.0)
        n = np.stack([-gx, -gy, np.ones_like(gx)], 1)
        return n / np.linalg.norm(n, axis=1, keepdims=True), edge

    def _wall_normals(self, x, y, o):
        """Outward normal of the footprint edge nearest to each wall point (rectangles A, B)."""
        P = self.P
        dist, nx, ny = [], [], []
        for r0 in (0, 4):
            X0, X1, Y0, Y1 = P[o, r0], P[o, r0 + 1], P[o, r0 + 2], P[o, r0 + 3]
            valid = X1 > X0
            for d, ax, ay in ((np.abs(x - X0), -1, 0), (np.abs(x - X1), 1, 0),
                              (np.abs(y - Y0), 0, -1), (np.abs(y - Y1), 0, 1)):  # fmt: skip
                dist.append(np.where(valid, d, np.inf))
                nx.append(ax)
                ny.append(ay)
        k = np.argmin(np.stack(dist, 1), axis=1)
        n = np.zeros((len(x), 3))
        n[:, 0] = np.asarray(nx)[k]
        n[:, 1] = np.asarray(ny)[k]
        return n

    def _radial_normals(self, x, y, o):
        n = np.zeros((len(x), 3))
        n[:, 0] = x - self.P[o, 0]
        n[:, 1] = y - self.P[o, 1]
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)

    # ------------------------------------------------------------------ one chunk

    def points(self, out, pos, x, y, obj, cat) -> None:
        """Material, normal, returns and attributes of the points ``pos..pos+m`` of ``out``."""
        rng = self.rng
        m = len(x)
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        P = self.P
        has, o, kd, ci = hit_objects(obj, self.kind, P)
        vertical = cat == VERTICAL
        surf = Surfaces(m)
        normal = surf.normal
        edge = np.zeros(m, bool)

        g = ~has
        if g.any():
            lay = self.lay
            gm = ground_material(
                x[g].astype(np.float32), y[g].astype(np.float32),
                lay["lot_type"], lay["nlx"], lay["nly"],
            )  # fmt: skip
            surf.mat[g] = _GROUND_MAT[gm]
            normal[g] = self._ground_normals(x[g], y[g])
        for kk in (BUILDING, CAR, POLE):
            t = np.flatnonzero((kd == kk) & ~vertical)
            if len(t):
                normal[t], edge[t] = self._object_normals(x[t], y[t], o[t], kk)
        # buildings: roofs by type and colour, terraces, facades
        b = np.flatnonzero((kd == BUILDING) & ~vertical)
        if len(b):
            ob = o[b]
            flat = P[ob, 11] == 0
            tr = self.terrace[ob]
            on_t = flat & (x[b] >= tr[:, 0]) & (x[b] <= tr[:, 1])
            on_t &= (y[b] >= tr[:, 2]) & (y[b] <= tr[:, 3])
            tiles = np.isin(ci[b] % 4, (0, 3))
            surf.mat[b] = np.where(
                flat, np.where(on_t, _M["terrace"], _M["roof_flat"]),
                np.where(tiles, _M["roof_tiles"], _M["roof_slate"]),
            )  # fmt: skip
            surf.colour(b[~flat], ROOF_RGB, ci)
        w = np.flatnonzero((kd == BUILDING) & vertical)
        if len(w):
            surf.mat[w] = _M["facade"]
            normal[w] = self._wall_normals(x[w], y[w], o[w])
        # vegetation
        t = np.flatnonzero((kd == TREE) & ~vertical)
        surf.paint(t, np.where(P[o[t], 9] == 1, _M["needles"], _M["leaves"]), TREE_RGB, ci)
        t = np.flatnonzero((kd == TREE) & vertical)
        if len(t):
            surf.mat[t] = _M["bark"]
            normal[t] = self._radial_normals(x[t], y[t], o[t])
        surf.paint(np.flatnonzero(kd == BUSH), _M["hedge"], TREE_RGB, ci)
        surf.leaves(rng, np.flatnonzero(((kd == TREE) & ~vertical) | (kd == BUSH)))
        # cars: paint colour sets the reflectance; poles: metal
        surf.paint_body(np.flatnonzero(kd == CAR), _M["car_paint"], CAR_RGB, ci)
        t = np.flatnonzero(kd == POLE)
        if len(t):
            surf.mat[t] = _M["metal"]
            tv = t[vertical[t]]
            normal[tv] = self._radial_normals(x[tv], y[tv], o[tv])

        rn, nr = self._returns(m, kd, cat, edge, vertical)
        gain = np.where(nr > 1, 0.6 * surf.gain, surf.gain)
        # sensor of each point and the beam from it
        line = self._sources(y)
        xyz = out.xyz[pos:pos + m]
        ray = np.stack(
            [np.zeros(m), xyz[:, 1] - self.lines_y[line], xyz[:, 2] - self.altitude], 1
        )
        src = line + 1
        inten, col, nir = surf.render(self.renderer, ray, src, gain)
        out.put_attributes(pos, surf.mat, inten, col, nir, rn, nr, src)

    def _returns(self, m, kd, cat, edge, vertical):
        rng = self.rng
        rn = np.ones(m, np.int64)
        nr = np.ones(m, np.int64)
        nr[edge] = 2  # the upper surface of a split pulse
        nr[(kd == POLE)] = 2
        t = np.flatnonzero(cat == CANOPY_TOP)
        nr[t] = _choice(rng, (1, 2, 3, 4), (0.12, 0.45, 0.3, 0.13), len(t))
        t = np.flatnonzero(cat == CANOPY_INNER)
        nr[t] = _choice(rng, (3, 4, 5), (0.5, 0.35, 0.15), len(t))
        rn[t] = 2 + (rng.random(len(t)) * (nr[t] - 2)).astype(np.int64)
        t = np.flatnonzero(cat == CANOPY_THROUGH)
        nr[t] = _choice(rng, (2, 3, 4), (0.5, 0.35, 0.15), len(t))
        rn[t] = nr[t]
        t = np.flatnonzero((kd == BUSH) & (cat == 0))
        nr[t] = _choice(rng, (1, 2, 3), (0.4, 0.4, 0.2), len(t))
        inside = (nr[t] > 1) & (rng.random(len(t)) < 0.3)
        rn[t] = np.where(inside, 2 + (rng.random(len(t)) * (nr[t] - 1)).astype(np.int64), 1)
        t = np.flatnonzero((kd == TREE) & vertical)  # trunks under the canopy
        nr[t] = _choice(rng, (2, 3), (0.6, 0.4), len(t))
        rn[t] = nr[t]
        t = np.flatnonzero((kd == BUILDING) & vertical)  # walls: single returns
        nr[t] = 1
        return rn, nr
