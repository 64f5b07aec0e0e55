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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import InputError
from .io import PointCloud

__all__ = [
    "CLASS_NAMES",
    "ASPRS_CODES",
    "CLASS_COLORS",
    "SCENE_KINDS",
    "generate_scene",
]

#: Semantic classes of the synthetic scenes (label id -> name).
CLASS_NAMES: dict[int, str] = {
    0: "ground",
    1: "building",
    2: "vegetation",  # trees: crowns and trunks
    3: "low_vegetation",  # bushes
    4: "car",
    5: "pole",  # poles and street lights
    6: "floor",
    7: "wall",
    8: "ceiling",
    9: "furniture",
}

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

# object kinds (internal)
_BUILDING, _TREE, _BUSH, _CAR, _POLE = 0, 1, 2, 3, 4
_KIND_CLASS = np.array([1, 2, 3, 4, 5], dtype=np.int64)
_NP = 16  # parameter columns per object
_NEG = -np.inf

_CHUNK = 1 << 21  # points per processing chunk


# --------------------------------------------------------------------------- helpers


class _Objects:
    """Struct-of-arrays object table: kind (n,), params (n, _NP), bbox (n, 4) x0 x1 y0 y1."""

    def __init__(self) -> None:
        self._kind: list = []
        self._par: list = []
        self._box: list = []

    def add(self, kind: int, par: np.ndarray, box: np.ndarray) -> None:
        if len(par) == 0:
            return
        self._kind.append(np.full(len(par), kind, dtype=np.int64))
        self._par.append(np.asarray(par, dtype=np.float64))
        self._box.append(np.asarray(box, dtype=np.float64))

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._kind:
            return np.zeros(0, np.int64), np.zeros((0, _NP)), np.zeros((0, 4))
        return np.concatenate(self._kind), np.concatenate(self._par), np.concatenate(self._box)


def _params(n: int, **cols: Any) -> np.ndarray:
    """(n, _NP) parameter matrix from named columns c0..c15."""
    p = np.zeros((n, _NP))
    for k, v in cols.items():
        p[:, int(k[1:])] = v
    return p


class _Terrain:
    """Smooth terrain: a sum of a few random plane waves (cheap, smooth, deterministic)."""

    def __init__(self, rng: np.random.Generator, amplitude: float = 1.5) -> None:
        long_wl = rng.uniform(150.0, 600.0, 4)
        short_wl = rng.uniform(18.0, 40.0, 2)
        wl = np.concatenate([long_wl, short_wl])
        ang = rng.uniform(0, 2 * np.pi, len(wl))
        self.kx = 2 * np.pi / wl * np.cos(ang)
        self.ky = 2 * np.pi / wl * np.sin(ang)
        self.amp = np.concatenate([rng.uniform(0.3, 1.0, 4) * amplitude / 2, rng.uniform(0.03, 0.1, 2)])
        self.phase = rng.uniform(0, 2 * np.pi, len(wl))

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        dt = np.float32 if x.dtype == np.float32 else np.float64
        z = np.zeros(np.shape(x), dt)
        for a, kx, ky, ph in zip(self.amp, self.kx, self.ky, self.phase):
            z += float(a) * np.sin(float(kx) * x + float(ky) * y + float(ph))
        return z


class _CellIndex:
    """Uniform 2-D grid over object bounding boxes, CSR lists of candidate objects per cell."""

    def __init__(self, box: np.ndarray, x0: float, y0: float, w: float, h: float, cell: float) -> None:
        self.x0, self.y0, self.cell = x0, y0, cell
        self.nx = max(1, int(math.ceil(w / cell)))
        self.ny = max(1, int(math.ceil(h / cell)))
        if len(box) == 0:
            self.start = np.zeros(self.nx * self.ny + 1, np.int64)
            self.objs = np.zeros(0, np.int64)
            self.max_count = 0
            return
        cx0 = np.clip(np.floor((box[:, 0] - x0) / cell), 0, self.nx - 1).astype(np.int64)
        cx1 = np.clip(np.floor((box[:, 1] - x0) / cell), 0, self.nx - 1).astype(np.int64)
        cy0 = np.clip(np.floor((box[:, 2] - y0) / cell), 0, self.ny - 1).astype(np.int64)
        cy1 = np.clip(np.floor((box[:, 3] - y0) / cell), 0, self.ny - 1).astype(np.int64)
        nxo = cx1 - cx0 + 1
        nyo = cy1 - cy0 + 1
        cnt = nxo * nyo
        obj = np.repeat(np.arange(len(box)), cnt)
        local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        lx = local % np.repeat(nxo, cnt)
        ly = local // np.repeat(nxo, cnt)
        cells = (np.repeat(cy0, cnt) + ly) * self.nx + np.repeat(cx0, cnt) + lx
        order = np.argsort(cells, kind="stable")
        self.objs = obj[order]
        counts = np.bincount(cells, minlength=self.nx * self.ny)
        self.start = np.concatenate([[0], np.cumsum(counts)])
        self.max_count = int(counts.max()) if len(counts) else 0

    def cells_of(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cx = np.clip(((x - self.x0) / self.cell).astype(np.int64), 0, self.nx - 1)
        cy = np.clip(((y - self.y0) / self.cell).astype(np.int64), 0, self.ny - 1)
        return cy * self.nx + cx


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
            raise InputError(f"{name}: expected a size in metres or a (width, depth) pair, got {extent!r}") from None
        if len(vals) == 1:
            vals = (vals[0], vals[0])
        elif len(vals) == 4:
            vals = (vals[2] - vals[0], vals[3] - vals[1])
        elif len(vals) != 2:
            raise InputError(f"{name}: expected a size, a (width, depth) pair or (xmin, ymin, xmax, ymax), got {extent!r}")
    if not all(np.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"{name}: expected positive finite sizes, got {extent!r}")
    return vals  # type: ignore[return-value]


# --------------------------------------------------------------------------- height functions (top-down)


def _roof(x, y, x0, x1, y0, y1, base, h, slope, roof):
    """Roof height over one rectangle: 0 flat, 1 gable (ridge along the longer side), 2 hip."""
    wide_x = (x1 - x0) >= (y1 - y0)
    d_gable = np.where(wide_x, (y1 - y0) / 2 - np.abs(y - (y0 + y1) / 2), (x1 - x0) / 2 - np.abs(x - (x0 + x1) / 2))
    d_hip = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))
    d = np.where(roof == 1, d_gable, np.where(roof == 2, d_hip, 0.0))
    return base + h + slope * np.maximum(d, 0.0)


def _h_building(g, x, y):
    inA = (x >= g(0)) & (x <= g(1)) & (y >= g(2)) & (y <= g(3))
    inB = (x >= g(4)) & (x <= g(5)) & (y >= g(6)) & (y <= g(7))
    zA = _roof(x, y, g(0), g(1), g(2), g(3), g(8), g(9), g(10), g(11))
    zB = _roof(x, y, g(4), g(5), g(6), g(7), g(8), g(9), g(10), g(11))
    z = np.maximum(np.where(inA, zA, _NEG), np.where(inB, zB, _NEG))
    return z, np.full_like(z, _NEG)


def _h_crown(g, x, y):
    """Crown top and bottom: 0 = irregular ellipsoid (broadleaf), 1 = cone (conifer)."""
    dx = x - g(0)
    dy = y - g(1)
    rho = np.sqrt(dx * dx + dy * dy)
    th = np.arctan2(dy, dx)
    r_eff = g(2) * (1.0 + g(10) * (0.6 * np.sin(3 * th + g(7)) + 0.4 * np.sin(5 * th + g(8))))
    q = rho / r_eff
    inside = q < 1.0
    s = np.sqrt(np.clip(1.0 - q * q, 0.0, 1.0))
    c = g(3)
    zc = g(4)
    cone = g(9) == 1
    top = np.where(cone, zc + c - 2 * c * q, zc + c * s)
    bot = np.where(cone, zc - c, zc - 0.7 * c * s)
    return np.where(inside, top, _NEG), np.where(inside, bot, _NEG)


def _h_car(g, x, y):
    dx = x - g(0)
    dy = y - g(1)
    u = dx * g(2) + dy * g(3)
    v = -dx * g(3) + dy * g(2)
    L, W, H, base = g(4), g(5), g(6), g(7)
    eu = np.abs(2 * u / L)
    ev = np.abs(2 * v / W)
    inside = (eu < 1) & (ev < 1)
    body = base + 0.25 + 0.6 * np.sqrt(np.clip(1 - eu**8, 0, 1)) * np.sqrt(np.clip(1 - ev**8, 0, 1))
    uc = (u - g(8)) / (0.3 * L)
    vc = v / (0.45 * W)
    cab = base + H * np.sqrt(np.clip(1 - uc**4, 0, 1)) * np.sqrt(np.clip(1 - vc**6, 0, 1))
    cab = np.where((np.abs(uc) < 1) & (np.abs(vc) < 1), cab, _NEG)
    z = np.where(inside, np.maximum(body, cab), _NEG)
    return z, np.full_like(z, _NEG)


def _h_pole(g, x, y):
    dx = x - g(0)
    dy = y - g(1)
    top = g(4) + g(3)
    disk = dx * dx + dy * dy < g(2) ** 2
    s = dx * g(5) + dy * g(6)
    w = -dx * g(6) + dy * g(5)
    la = g(7)
    arm = (s > 0) & (s < la) & (np.abs(w) < 0.06)
    head = (s >= la - 0.35) & (s < la + 0.2) & (np.abs(w) < 0.18)
    z = np.where(disk | arm, top, _NEG)
    z = np.where(head & (la > 0), top - 0.05, z)
    return z, np.full_like(z, _NEG)


def _gather(Pt: np.ndarray, o: np.ndarray):
    """Column accessor over a transposed (NP, n_obj) parameter table for objects ``o``."""
    return lambda k: Pt[k][o]


_HEIGHT_FNS = {_BUILDING: _h_building, _TREE: _h_crown, _BUSH: _h_crown, _CAR: _h_car, _POLE: _h_pole}


# --------------------------------------------------------------------------- urban layout

_PERIOD = 60.0  # street grid period (m)
_ROAD_HALF = 6.0  # road centre line to block edge: 4 m carriageway + 2 m sidewalk
_LOT = 24.0
_LOT_BUILDING, _LOT_PARK, _LOT_GARDEN, _LOT_PARKING, _LOT_PLAZA = 0, 1, 2, 3, 4


def _lot_origin(i: np.ndarray) -> np.ndarray:
    """x (or y) of the lower edge of lot i along one axis (two lots per block)."""
    return (i // 2) * _PERIOD + _ROAD_HALF + (i % 2) * _LOT


def _urban_layout(rng: np.random.Generator, W: float, H: float, terrain: _Terrain) -> dict[str, Any]:
    nlx = int(math.ceil(W / _PERIOD)) * 2
    nly = int(math.ceil(H / _PERIOD)) * 2
    lx, ly = np.meshgrid(np.arange(nlx), np.arange(nly), indexing="ij")
    lx, ly = lx.ravel(), ly.ravel()
    ox, oy = _lot_origin(lx), _lot_origin(ly)
    inside = (ox < W) & (oy < H)
    lot_type = np.full(nlx * nly, -1, np.int64)
    n_in = int(inside.sum())
    types = rng.choice(5, size=n_in, p=[0.45, 0.2, 0.15, 0.1, 0.1])
    if n_in >= 4:  # every scene big enough has each kind of lot
        # lots fully inside the extent first, so the forced kinds are not cut off
        full = ((ox + _LOT <= W) & (oy + _LOT <= H))[inside]
        cand = np.flatnonzero(full) if full.sum() >= 4 else np.arange(n_in)
        pos = rng.choice(cand, size=4, replace=False)
        types[pos] = np.arange(4)
    lot_type[inside] = types
    objs = _Objects()

    # -- buildings
    sel = np.flatnonzero(lot_type == _LOT_BUILDING)
    nb = len(sel)
    if nb:
        m = 3.0
        u0, u1 = m, _LOT - m  # usable local range on both axes
        span = u1 - u0
        w = rng.uniform(8.0, span, nb)
        d = rng.uniform(8.0, span, nb)
        a0 = u0 + rng.uniform(0, 1, nb) * (span - w)
        b0 = u0 + rng.uniform(0, 1, nb) * (span - d)
        a1, b1 = a0 + w, b0 + d
        # L-shape: a wing of width bw anchored at one x end of A, reaching the far free side in y
        free_lo = b0 - u0
        free_hi = u1 - b1
        wing = (rng.random(nb) < 0.45) & (np.maximum(free_lo, free_hi) > 3.0)
        bw = np.minimum(rng.uniform(5.0, 9.0, nb), w)
        left = rng.random(nb) < 0.5
        wa0 = np.where(left, a0, a1 - bw)
        wa1 = wa0 + bw
        up = free_hi >= free_lo
        reach = rng.uniform(0.0, 1.0, nb)
        wb0 = np.where(up, b0, u0 + reach)
        wb1 = np.where(up, u1 - reach, b1)
        wa0, wa1 = np.where(wing, wa0, 0.0), np.where(wing, wa1, -1.0)
        wb0, wb1 = np.where(wing, wb0, 0.0), np.where(wing, wb1, -1.0)
        tr = rng.random(nb) < 0.5  # transpose local axes for variety
        gx, gy = ox[sel], oy[sel]

        def place(pa0, pa1, pb0, pb1):
            X0 = np.where(tr, pb0, pa0) + gx
            X1 = np.where(tr, pb1, pa1) + gx
            Y0 = np.where(tr, pa0, pb0) + gy
            Y1 = np.where(tr, pa1, pb1) + gy
            return X0, X1, Y0, Y1

        AX0, AX1, AY0, AY1 = place(a0, a1, b0, b1)
        BX0, BX1, BY0, BY1 = place(wa0, wa1, wb0, wb1)
        BX0 = np.where(wing, BX0, 1.0)
        BX1 = np.where(wing, BX1, -1.0)  # empty rectangle
        roof = rng.choice(3, size=nb, p=[0.4, 0.35, 0.25])
        h = np.where(roof == 0, rng.uniform(5.0, 28.0, nb), rng.uniform(3.5, 9.0, nb))
        slope = np.tan(np.radians(rng.uniform(25.0, 40.0, nb)))
        base = terrain(gx + _LOT / 2, gy + _LOT / 2) - 0.3
        inten = rng.uniform(0.12, 0.6, nb)
        color = rng.integers(0, 4, nb)
        P = _params(nb, c0=AX0, c1=AX1, c2=AY0, c3=AY1, c4=BX0, c5=BX1, c6=BY0, c7=BY1, c8=base,
                    c9=h, c10=slope, c11=roof, c12=inten, c13=color)
        box = np.stack([np.minimum(AX0, np.where(wing, BX0, AX0)), np.maximum(AX1, np.where(wing, BX1, AX1)),
                        np.minimum(AY0, np.where(wing, BY0, AY0)), np.maximum(AY1, np.where(wing, BY1, AY1))], 1)
        objs.add(_BUILDING, P, box)

    def trees(cx, cy, r, c, trunk_h, cone, kind, base_off=0.0):
        n = len(cx)
        base = terrain(cx, cy) + base_off
        zc = np.where(cone, base + trunk_h + c, base + trunk_h + 0.7 * c)
        if kind == _BUSH:
            zc = base + 0.45 * c
        amp = np.where(cone, 0.04, rng.uniform(0.06, 0.15, n))
        P = _params(n, c0=cx, c1=cy, c2=r, c3=c, c4=zc, c5=base, c6=np.clip(0.08 * r, 0.08, 0.3),
                    c7=rng.uniform(0, 2 * np.pi, n), c8=rng.uniform(0, 2 * np.pi, n), c9=cone.astype(float),
                    c10=amp, c11=trunk_h, c12=rng.uniform(0.25, 0.45, n), c13=rng.integers(0, 4, n))
        rr = 1.25 * r
        objs.add(kind, P, np.stack([cx - rr, cx + rr, cy - rr, cy + rr], 1))

    # -- parks: 3x3 sub-cells of 8 m, one tree each (75 %)
    sel = np.flatnonzero(lot_type == _LOT_PARK)
    if len(sel):
        k = len(sel) * 9
        li = np.repeat(sel, 9)
        sub = np.tile(np.arange(9), len(sel))
        keep = rng.random(k) < 0.75
        keep[::9] |= True  # at least one tree per park
        li, sub = li[keep], sub[keep]
        n = len(li)
        cone = rng.random(n) < 0.3
        r = np.where(cone, rng.uniform(1.4, 2.4, n), rng.uniform(1.8, 3.2, n))
        jit = np.maximum(4.0 - 1.3 * r, 0.0)
        cx = ox[li] + (sub % 3) * 8 + 4 + rng.uniform(-1, 1, n) * jit
        cy = oy[li] + (sub // 3) * 8 + 4 + rng.uniform(-1, 1, n) * jit
        c = np.where(cone, r * rng.uniform(1.6, 2.6, n), r * rng.uniform(0.8, 1.3, n))
        trees(cx, cy, r, c, rng.uniform(1.5, 3.5, n), cone, _TREE)

    # -- gardens: 4x4 sub-cells of 6 m, one bush each (45 %)
    sel = np.flatnonzero(lot_type == _LOT_GARDEN)
    if len(sel):
        k = len(sel) * 16
        li = np.repeat(sel, 16)
        sub = np.tile(np.arange(16), len(sel))
        keep = rng.random(k) < 0.45
        keep[::16] |= True
        li, sub = li[keep], sub[keep]
        n = len(li)
        r = rng.uniform(0.5, 1.6, n)
        jit = np.maximum(3.0 - 1.3 * r, 0.0)
        cx = ox[li] + (sub % 4) * 6 + 3 + rng.uniform(-1, 1, n) * jit
        cy = oy[li] + (sub // 4) * 6 + 3 + rng.uniform(-1, 1, n) * jit
        trees(cx, cy, r, rng.uniform(0.4, 1.2, n), np.zeros(n), np.zeros(n, bool), _BUSH)

    def cars(cx, cy, ang):
        n = len(cx)
        van = rng.random(n) < 0.12
        L = np.where(van, rng.uniform(4.8, 5.6, n), rng.uniform(3.8, 4.9, n))
        Wc = np.where(van, rng.uniform(1.9, 2.05, n), rng.uniform(1.65, 1.9, n))
        Hc = np.where(van, rng.uniform(1.9, 2.3, n), rng.uniform(1.35, 1.65, n))
        off = np.where(van, 0.15 * L, rng.uniform(-0.08, 0.05, n) * L)
        base = terrain(cx, cy)
        P = _params(n, c0=cx, c1=cy, c2=np.cos(ang), c3=np.sin(ang), c4=L, c5=Wc, c6=Hc, c7=base, c8=off,
                    c12=rng.uniform(0.2, 0.85, n), c13=rng.integers(0, 6, n))
        rr = 0.5 * np.hypot(L, Wc) + 0.05
        objs.add(_CAR, P, np.stack([cx - rr, cx + rr, cy - rr, cy + rr], 1))

    # -- parking lots: 2 rows x 8 slots of 3 m, cars along y
    sel = np.flatnonzero(lot_type == _LOT_PARKING)
    if len(sel):
        li = np.repeat(sel, 16)
        sub = np.tile(np.arange(16), len(sel))
        keep = rng.random(len(li)) < 0.6
        keep[::16] |= True
        li, sub = li[keep], sub[keep]
        n = len(li)
        cx = ox[li] + (sub % 8) * 3.0 + 1.5 + rng.uniform(-0.3, 0.3, n)
        cy = oy[li] + np.where(sub // 8 == 0, 6.0, 18.0) + rng.uniform(-0.4, 0.4, n)
        ang = np.pi / 2 + rng.uniform(-0.05, 0.05, n) + np.where(rng.random(n) < 0.5, np.pi, 0.0)
        cars(cx, cy, ang)

    # -- along the roads: parked cars (6.5 m slots) and sidewalk poles / street trees (15 m slots)
    road_cars: list = []
    side_objs: list = []
    for axis, length, across in ((0, W, H), (1, H, W)):
        n_roads = int(math.floor(across / _PERIOD)) + 1
        centres = np.arange(n_roads) * _PERIOD
        for slot_len, store in ((6.5, road_cars), (15.0, side_objs)):
            s = np.arange(slot_len / 2, length, slot_len)
            # keep away from crossings
            ms = np.mod(s, _PERIOD)
            ok = (ms > 9.0) & (ms < _PERIOD - 9.0)
            s = s[ok]
            if len(s) == 0 or n_roads == 0:
                continue
            ss, cc, sd = np.meshgrid(s, centres, np.array([-1.0, 1.0]), indexing="ij")
            store.append((axis, ss.ravel(), cc.ravel(), sd.ravel()))
    def road_xy(axis, s, c, lat):
        return (s, c + lat) if axis == 0 else (c + lat, s)

    car_parts = []
    for axis, s, c, sd in road_cars:
        keep = rng.random(len(s)) < 0.35
        car_parts.append((axis, s, c, sd, keep))
    if car_parts and not any(p[4].any() for p in car_parts):
        car_parts[0][4][0] = True
    for axis, s, c, sd, keep in car_parts:
        s, c, sd = s[keep], c[keep], sd[keep]
        n = len(s)
        if n == 0:
            continue
        x, y = road_xy(axis, s + rng.uniform(-0.6, 0.6, n), c, sd * (2.95 + rng.uniform(-0.1, 0.1, n)))
        ang = (0.0 if axis == 0 else np.pi / 2) + rng.uniform(-0.04, 0.04, n) + np.where(sd > 0, np.pi, 0.0)
        cars(x, y, ang)

    side_parts = []
    for axis, s, c, sd in side_objs:
        t = rng.choice(3, size=len(s), p=[0.35, 0.35, 0.3])  # 0 none, 1 pole, 2 tree
        side_parts.append((axis, s, c, sd, t))
    if side_parts and not any((p[4] == 1).any() for p in side_parts):
        side_parts[0][4][0] = 1
    for axis, s, c, sd, t in side_parts:
        s = s + rng.uniform(-2.0, 2.0, len(s))
        pm = t == 1
        n = int(pm.sum())
        if n:
            x, y = road_xy(axis, s[pm], c[pm], sd[pm] * 5.2)
            base = terrain(x, y)
            la = np.where(rng.random(n) < 0.7, rng.uniform(0.6, 1.8, n), 0.0)
            # the arm points to the road centre line
            adx, ady = (np.zeros(n), -sd[pm]) if axis == 0 else (-sd[pm], np.zeros(n))
            r = rng.uniform(0.08, 0.14, n)
            P = _params(n, c0=x, c1=y, c2=r, c3=rng.uniform(6.0, 9.0, n), c4=base, c5=adx, c6=ady, c7=la,
                        c12=rng.uniform(0.35, 0.55, n), c13=0)
            rr = la + 0.3
            objs.add(_POLE, P, np.stack([x - rr, x + rr, y - rr, y + rr], 1))
        tm = t == 2
        n = int(tm.sum())
        if n:
            x, y = road_xy(axis, s[tm], c[tm], sd[tm] * 5.0)
            r = rng.uniform(1.4, 2.3, n)
            trees(x, y, r, r * rng.uniform(0.8, 1.2, n), rng.uniform(2.8, 4.0, n), np.zeros(n, bool), _TREE)

    kind, P, box = objs.finish()
    # objects must touch the extent
    keep = (box[:, 1] > 0) & (box[:, 0] < W) & (box[:, 3] > 0) & (box[:, 2] < H)
    return dict(kind=kind[keep], P=P[keep], box=box[keep], lot_type=lot_type, nlx=nlx, nly=nly)


def _ground_material(x, y, lot_type, nlx, nly):
    """0 asphalt road, 1 sidewalk, 2 pavement, 3 grass."""
    per = np.float32(_PERIOD)
    fx = np.floor(x / per)
    fy = np.floor(y / per)
    mx = x - fx * per
    my = y - fy * per
    d = np.minimum(np.minimum(mx, per - mx), np.minimum(my, per - my))
    ix = fx.astype(np.int64) * 2 + (mx >= _ROAD_HALF + _LOT)
    iy = fy.astype(np.int64) * 2 + (my >= _ROAD_HALF + _LOT)
    np.clip(ix, 0, nlx - 1, out=ix)
    np.clip(iy, 0, nly - 1, out=iy)
    lot_mat = _LOT_MATERIAL[lot_type + 1][ix * nly + iy]
    mat = np.where(d < 4.0, np.int8(0), np.where(d < _ROAD_HALF, np.int8(1), lot_mat))
    return mat


# material of each lot type (index lot_type + 1; -1 = outside the extent)
_LOT_MATERIAL = np.array([2, 2, 3, 3, 0, 2], np.int8)

_GROUND_INTENSITY = np.array([0.10, 0.30, 0.28, 0.42], np.float32)
_GROUND_RGB = np.array([[70, 70, 75], [165, 160, 150], [150, 140, 125], [85, 125, 55]], np.float32)
_ROOF_RGB = np.array([[160, 65, 50], [95, 95, 100], [60, 60, 66], [175, 165, 150]], np.float32)
_WALL_RGB = np.array([210, 200, 185], np.float32)
_TREE_RGB = np.array([[45, 95, 40], [70, 120, 45], [35, 80, 45], [90, 130, 60]], np.float32)
_CAR_RGB = np.array([[200, 200, 205], [30, 30, 35], [150, 20, 25], [30, 60, 140], [120, 120, 125], [230, 230, 230]], np.float32)


def _eval_top(x, y, kind, Pt, index: _CellIndex):
    """Highest surface over (x, y) among candidate objects.

    Returns (z_top, obj_top, z_under, obj_under, crown_bottom): *under* is the best
    surface that is not a tree crown (what a pulse passing through the canopy reaches).
    """
    n = len(x)
    z_top = np.full(n, _NEG, np.float32)
    o_top = np.full(n, -1, np.int64)
    z_und = np.full(n, _NEG, np.float32)
    o_und = np.full(n, -1, np.int64)
    bot = np.full(n, _NEG, np.float32)
    if index.max_count == 0 or n == 0:
        return z_top, o_top, z_und, o_und, bot
    cell = index.cells_of(x, y)
    start = index.start[cell]
    count = index.start[cell + 1] - start
    for k in range(index.max_count):
        sel = np.flatnonzero(count > k)
        if len(sel) == 0:
            break
        obj = index.objs[start[sel] + k]
        kd = kind[obj]
        for kk in np.unique(kd):
            m = kd == kk
            pts = sel[m]
            o = obj[m]
            z, zb = _HEIGHT_FNS[int(kk)](_gather(Pt, o), x[pts], y[pts])
            better = z > z_top[pts]
            z_top[pts] = np.where(better, z, z_top[pts])
            o_top[pts] = np.where(better, o, o_top[pts])
            if kk == _TREE:
                bot[pts] = np.where(better, zb, bot[pts])
            else:
                bu = z > z_und[pts]
                z_und[pts] = np.where(bu, z, z_und[pts])
                o_und[pts] = np.where(bu, o, o_und[pts])
    return z_top, o_top, z_und, o_und, bot


def _vertical_samples(rng, kind, P, terrain, n_target: int, density: float, wall_factor: float, W: float, H: float):
    """Sparse points on walls, pole shafts and trunks (what an off-nadir ALS sees).

    Returns x, y, z, obj arrays of at most ``n_target`` points.
    """
    pieces = []  # (area weights, sampler)
    # walls: 8 edges per building (4 of rectangle A, 4 of the wing B; interior parts rejected)
    bi = np.flatnonzero(kind == _BUILDING)
    areas = []
    if len(bi):
        Pb = P[bi]
        e = []
        for r0 in (0, 4):
            X0, X1, Y0, Y1 = Pb[:, r0], Pb[:, r0 + 1], Pb[:, r0 + 2], Pb[:, r0 + 3]
            valid = X1 > X0
            for (ax, ay, bx, by, nx, ny) in ((X0, Y0, X1, Y0, 0, -1), (X1, Y0, X1, Y1, 1, 0),
                                             (X1, Y1, X0, Y1, 0, 1), (X0, Y1, X0, Y0, -1, 0)):
                ln = np.where(valid, np.hypot(bx - ax, by - ay), 0.0)
                e.append(np.stack([np.arange(len(bi)), ax, ay, bx, by, np.full(len(bi), nx), np.full(len(bi), ny), ln], 1))
        E = np.concatenate(e)
        E = E[E[:, 7] > 0]
        wall_area = E[:, 7] * (Pb[E[:, 0].astype(int), 9] + 1.0)
        pieces.append(("wall", E, wall_area * wall_factor))
        areas.append(wall_area.sum() * wall_factor)
    pi = np.flatnonzero(kind == _POLE)
    if len(pi):
        a = 2 * np.pi * P[pi, 2] * P[pi, 3] * 2.0 * wall_factor
        pieces.append(("pole", pi, a))
    ti = np.flatnonzero(kind == _TREE)
    if len(ti):
        a = 2 * np.pi * P[ti, 6] * P[ti, 11] * 0.5 * wall_factor
        pieces.append(("trunk", ti, a))
    total = sum(float(p[2].sum()) for p in pieces)
    n_want = min(n_target, int(round(total * density)))
    if n_want <= 0:
        return (np.zeros(0),) * 3 + (np.zeros(0, np.int64),)
    xs, ys, zs, os_ = [], [], [], []
    weights = np.array([float(p[2].sum()) for p in pieces])
    counts = rng.multinomial(n_want, weights / weights.sum())
    for (name, ref, w), cnt in zip(pieces, counts):
        if cnt == 0:
            continue
        cw = np.cumsum(w)
        got = 0
        stall = 0
        while got < cnt and stall < 30:  # rejection sampling; gives up on walls outside the extent
            m = min(int((cnt - got) * 1.3) + 8, _CHUNK)
            pick = np.minimum(np.searchsorted(cw, rng.random(m) * cw[-1], side="right"), len(w) - 1)
            if name == "wall":
                E = ref[pick]
                b = bi[E[:, 0].astype(np.int64)]
                t = rng.random(m)
                x = E[:, 1] + t * (E[:, 3] - E[:, 1])
                y = E[:, 2] + t * (E[:, 4] - E[:, 2])
                # inside test with a point nudged inwards: keep boundary of the union only
                xi, yi = x - 0.05 * E[:, 5], y - 0.05 * E[:, 6]
                xo, yo = x + 0.05 * E[:, 5], y + 0.05 * E[:, 6]
                z_in, _ = _h_building(_gather(P.T, b), xi, yi)
                z_out, _ = _h_building(_gather(P.T, b), xo, yo)
                ok = np.isfinite(z_in) & ~np.isfinite(z_out)
                zg = terrain(x, y)
                z = zg + rng.random(m) * (z_in - zg)
                obj = b
                x, y = x + 0.01 * E[:, 5], y + 0.01 * E[:, 6]
            else:
                o = ref[pick]
                r = P[o, 2] if name == "pole" else P[o, 6]
                ang = rng.uniform(0, 2 * np.pi, m)
                x = P[o, 0] + r * np.cos(ang)
                y = P[o, 1] + r * np.sin(ang)
                if name == "pole":
                    z = P[o, 4] + rng.random(m) * P[o, 3]
                else:
                    z = P[o, 5] + rng.random(m) * P[o, 11]
                ok = np.ones(m, bool)
                obj = o
            ok &= (x >= 0) & (x <= W) & (y >= 0) & (y <= H)
            idx = np.flatnonzero(ok)[: cnt - got]
            xs.append(x[idx])
            ys.append(y[idx])
            zs.append(z[idx])
            os_.append(obj[idx])
            got += len(idx)
            stall = stall + 1 if len(idx) == 0 else 0
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(zs), np.concatenate(os_)


def _urban(n: int, rng: np.random.Generator, extent, density: float, rgb: bool, noise: float):
    if extent is None:
        side = math.sqrt(n / density)
        W = H = side
    else:
        W, H = extent
        density = n / (W * H)
    terrain = _Terrain(rng)
    lay = _urban_layout(rng, W, H, terrain)
    kind, P, box = lay["kind"], lay["P"], lay["box"]
    Pt = np.ascontiguousarray(P.T, dtype=np.float32)
    index = _CellIndex(box, 0.0, 0.0, W, H, 4.0)

    wall_factor = 0.25
    vx, vy, vz, vo = _vertical_samples(rng, kind, P, terrain, int(0.2 * n), density, wall_factor, W, H)
    n_top = n - len(vx)

    out = _Output(n, rgb)
    # pulses: uniform per m^2, generated tile by tile (row-major 25 m tiles) for locality
    tile = 25.0
    ntx, nty = int(math.ceil(W / tile)), int(math.ceil(H / tile))
    tx = np.minimum(np.arange(ntx + 1) * tile, W)
    ty = np.minimum(np.arange(nty + 1) * tile, H)
    tw = np.diff(tx)
    th = np.diff(ty)
    area = (th[:, None] * tw[None, :]).ravel()
    tcount = rng.multinomial(n_top, area / area.sum())
    tcum = np.concatenate([[0], np.cumsum(tcount)])
    t_start = 0
    pos = 0
    ntile = len(tcount)
    while t_start < ntile:  # chunks of whole tiles
        t_end = int(np.searchsorted(tcum, tcum[t_start] + _CHUNK, side="right")) - 1
        t_end = min(max(t_end, t_start + 1), ntile)
        cnt = tcount[t_start:t_end]
        m = int(cnt.sum())
        if m:
            tid = np.repeat(np.arange(t_start, t_end), cnt)
            rows, cols = tid // ntx, tid % ntx
            x = tx[cols] + rng.random(m, dtype=np.float32) * tw[cols].astype(np.float32)
            y = ty[rows] + rng.random(m, dtype=np.float32) * th[rows].astype(np.float32)
            xf = x.astype(np.float32)
            yf = y.astype(np.float32)
            zg = terrain(xf, yf)
            z_top, o_top, z_und, o_und, bot = _eval_top(xf, yf, kind, Pt, index)
            # the ground wins where objects are below it (bush rims, buried bases)
            obj = np.where(z_top > zg, o_top, -1)
            z = np.maximum(z_top, zg)
            is_tree = obj >= 0
            is_tree[is_tree] = kind[obj[is_tree]] == _TREE
            tr = np.flatnonzero(is_tree)
            if len(tr):
                u = rng.random(len(tr), dtype=np.float32)
                through = u < 0.22  # pulse passes the canopy: next surface below
                inner = (u >= 0.22) & (u < 0.42)  # return from inside the crown
                rough = u >= 0.42  # canopy surface with leaf roughness
                t = tr[through]
                zu = z_und[t]
                ok = zu > zg[t]
                z[t] = np.where(ok, zu, zg[t])
                obj[t] = np.where(ok, o_und[t], -1)
                t = tr[inner]
                b = bot[t]
                z[t] = b + rng.random(len(t), dtype=np.float32) * (z[t] - b)
                t = tr[rough]
                z[t] -= np.abs(rng.standard_normal(len(t), dtype=np.float32)) * 0.18
            out.put(pos, x, y, z, obj, rng, kind, P, lay, noise)
        pos += m
        t_start = t_end
    for s0 in range(0, len(vx), _CHUNK):
        sl = slice(s0, s0 + _CHUNK)
        out.put(pos + s0, vx[sl], vy[sl], vz[sl], vo[sl], rng, kind, P, lay, noise, vertical=True)
    return out, dict(extent=(0.0, 0.0, W, H), density=density, n_objects=int(len(kind)))


class _Output:
    """Preallocated output arrays filled chunk by chunk."""

    def __init__(self, n: int, rgb: bool) -> None:
        self.xyz = np.empty((n, 3), np.float64)
        self.labels = np.empty(n, np.int64)
        self.instance = np.empty(n, np.int32)
        self.intensity = np.empty(n, np.uint16)
        self.rgb = np.empty((n, 3), np.uint16) if rgb else None
        self.n = n

    def put(self, pos, x, y, z, obj, rng, kind, P, lay, noise, vertical=False):
        """Urban points: labels, instance, noise, intensity and colour from their object."""
        m = len(x)
        sl = slice(pos, pos + m)
        has = obj >= 0
        # a sentinel object row for terrain points keeps the gathers valid without objects
        kind = np.concatenate([kind, [-1]])
        P = np.concatenate([P, np.zeros((1, P.shape[1]))])
        o = np.where(has, obj, len(kind) - 1)
        kd = kind[o]
        self.labels[sl] = np.where(has, _KIND_CLASS[np.maximum(kd, 0)], 0)
        self.instance[sl] = obj
        sn = np.float32(noise * 0.4)
        self.xyz[sl, 0] = x + rng.standard_normal(m, dtype=np.float32) * sn
        self.xyz[sl, 1] = y + rng.standard_normal(m, dtype=np.float32) * sn
        self.xyz[sl, 2] = z + rng.standard_normal(m, dtype=np.float32) * np.float32(noise)
        xf, yf = x.astype(np.float32), y.astype(np.float32)
        mat = _ground_material(xf, yf, lay["lot_type"], lay["nlx"], lay["nly"])
        base_i = np.where(has, P[o, 12].astype(np.float32), _GROUND_INTENSITY[mat])
        if vertical:
            base_i = np.where(kd == _BUILDING, np.float32(0.45), base_i)
        inten = base_i * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.12))
        inten += rng.standard_normal(m, dtype=np.float32) * np.float32(0.02)
        self.intensity[sl] = (np.clip(inten, 0, 1) * 65535).astype(np.uint16)
        if self.rgb is not None:
            ci = P[o, 13].astype(np.int64)
            col = _GROUND_RGB[mat]
            for kk, pal in ((_BUILDING, _ROOF_RGB), (_TREE, _TREE_RGB), (_BUSH, _TREE_RGB), (_CAR, _CAR_RGB)):
                msk = kd == kk
                if msk.any():
                    col[msk] = pal[ci[msk] % len(pal)]
            col[kd == _POLE] = (120, 120, 125)
            if vertical:
                col[kd == _BUILDING] = _WALL_RGB
            col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(8)
            self.rgb[sl] = (np.clip(col, 0, 255) * 256).astype(np.uint16)

    def put_direct(self, pos, xyz, lab, inst, inten, col):
        m = len(xyz)
        sl = slice(pos, pos + m)
        self.xyz[sl] = xyz
        self.labels[sl] = lab
        self.instance[sl] = inst
        self.intensity[sl] = (np.clip(inten, 0, 1) * 65535).astype(np.uint16)
        if self.rgb is not None:
            self.rgb[sl] = (np.clip(col, 0, 255) * 256).astype(np.uint16)

    def finish(self):
        return self


# --------------------------------------------------------------------------- street (MLS)

_FACADE_RGB = np.array([[215, 205, 185], [180, 120, 90], [150, 150, 155], [230, 225, 215]], np.float32)
_INF32 = np.float32(np.inf)


def _street_layout(rng: np.random.Generator, L: float, zt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Objects along a straight street on the x axis (road |y| < 5.5, sidewalks to |y| = 10)."""
    objs = _Objects()
    for side in (-1.0, 1.0):
        # buildings: a row of boxes with random widths, gaps and setbacks
        x = -rng.uniform(0, 10)
        rows = []
        while x < L + 5:
            w = rng.uniform(8.0, 25.0)
            rows.append((x, x + w))
            x += w + (rng.uniform(2.0, 8.0) if rng.random() < 0.3 else 0.0)
        nb = len(rows)
        xb = np.array(rows)
        sb = np.where(rng.random(nb) < 0.5, rng.uniform(0.0, 4.0, nb), 0.0)
        depth = rng.uniform(10.0, 16.0, nb)
        h = rng.uniform(6.0, 24.0, nb)
        mid = xb.mean(1)
        g = zt(mid)
        near = side * (10.0 + sb)
        far = side * (10.0 + sb + depth)
        P = _params(nb, c0=xb[:, 0], c1=xb[:, 1], c2=np.minimum(near, far), c3=np.maximum(near, far),
                    c4=g - 0.5, c5=g + h, c6=side, c7=sb, c12=rng.uniform(0.3, 0.6, nb), c13=rng.integers(0, 4, nb))
        objs.add(_BUILDING, P, np.stack([xb[:, 0], xb[:, 1], np.zeros(nb), np.zeros(nb)], 1))
        # front-yard bushes
        yard = np.flatnonzero(sb >= 1.6)
        if len(yard):
            k = np.floor((xb[yard, 1] - xb[yard, 0]) / 3.0).astype(np.int64)
            bi = np.repeat(yard, k)
            j = np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
            keep = rng.random(len(bi)) < 0.5
            bi, j = bi[keep], j[keep]
            n = len(bi)
            if n:
                r = np.minimum(rng.uniform(0.5, 1.2, n), sb[bi] / 2 - 0.2)
                cx = xb[bi, 0] + 1.5 + 3.0 * j
                cy = side * (10.0 + sb[bi] / 2)
                c = rng.uniform(0.4, 1.0, n)
                base = zt(cx) + 0.12
                P = _params(n, c0=cx, c1=cy, c2=r, c3=c, c4=base + 0.45 * c, c5=base, c12=rng.uniform(0.3, 0.45, n),
                            c13=rng.integers(0, 4, n))
                objs.add(_BUSH, P, np.stack([cx - r, cx + r, np.zeros(n), np.zeros(n)], 1))
        # parked cars in 6.5 m slots
        s_ = np.arange(3.25, L, 6.5)
        s_ = s_[rng.random(len(s_)) < 0.55]
        n = len(s_)
        if n:
            van = rng.random(n) < 0.12
            Lc = np.where(van, rng.uniform(4.8, 5.6, n), rng.uniform(3.8, 4.9, n))
            Wc = np.where(van, rng.uniform(1.9, 2.0, n), rng.uniform(1.65, 1.9, n))
            Hc = np.where(van, rng.uniform(1.9, 2.3, n), rng.uniform(1.35, 1.65, n))
            cx = s_ + rng.uniform(-0.5, 0.5, n)
            cy = side * (5.45 - Wc / 2 - rng.uniform(0.05, 0.3, n))
            P = _params(n, c0=cx, c1=cy, c2=1.0, c3=0.0, c4=Lc, c5=Wc, c6=Hc, c7=zt(cx),
                        c8=np.where(van, 0.15 * Lc, rng.uniform(-0.08, 0.05, n) * Lc),
                        c12=rng.uniform(0.2, 0.85, n), c13=rng.integers(0, 6, n))
            objs.add(_CAR, P, np.stack([cx - Lc / 2, cx + Lc / 2, np.zeros(n), np.zeros(n)], 1))
        # sidewalk: poles / street lights and trees in 12 m slots
        s_ = np.arange(6.0, L, 12.0) + rng.uniform(-2.0, 2.0, len(np.arange(6.0, L, 12.0)))
        t = rng.choice(3, size=len(s_), p=[0.35, 0.35, 0.3])
        pm = s_[t == 1]
        n = len(pm)
        if n:
            la = np.where(rng.random(n) < 0.75, rng.uniform(0.8, 2.0, n), 0.0)
            P = _params(n, c0=pm, c1=side * 6.2, c2=rng.uniform(0.08, 0.14, n), c3=rng.uniform(6.0, 9.0, n),
                        c4=zt(pm) + 0.12, c5=0.0, c6=-side, c7=la, c12=rng.uniform(0.35, 0.55, n))
            objs.add(_POLE, P, np.stack([pm - 0.2, pm + 0.2, np.zeros(n), np.zeros(n)], 1))
        tm = s_[t == 2]
        n = len(tm)
        if n:
            r = rng.uniform(1.2, 1.9, n)
            c = r * rng.uniform(0.8, 1.2, n)
            trunk_h = rng.uniform(3.0, 4.0, n)
            base = zt(tm) + 0.12
            P = _params(n, c0=tm, c1=side * 7.6, c2=r, c3=c, c4=base + trunk_h + 0.7 * c, c5=base,
                        c6=rng.uniform(0.12, 0.2, n), c11=trunk_h, c12=rng.uniform(0.25, 0.45, n),
                        c13=rng.integers(0, 4, n))
            objs.add(_TREE, P, np.stack([tm - r, tm + r, np.zeros(n), np.zeros(n)], 1))
    return objs.finish()


def _ray_rect(oy, oz, ic, is_, y0, y1, z0, z1):
    """Entry distance of 2-D rays (origin (oy, oz), inverse direction (ic, is_)) into rectangles."""
    t1 = (y0 - oy) * ic
    t2 = (y1 - oy) * ic
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    t3 = (z0 - oz) * is_
    t4 = (z1 - oz) * is_
    np.maximum(tmin, np.minimum(t3, t4), out=tmin)
    np.minimum(tmax, np.maximum(t3, t4), out=tmax)
    return np.where((tmin <= tmax) & (tmin > 0), tmin, _INF32)


def _ray_ellipse(oy, oz, c, s, cy, cz, a, b):
    """Entry and exit distances of 2-D rays into axis-aligned ellipses (inf when missed)."""
    ia2 = 1.0 / (a * a)
    ib2 = 1.0 / (b * b)
    dy = oy - cy
    dz = oz - cz
    A = c * c * ia2 + s * s * ib2
    B = 2.0 * (dy * c * ia2 + dz * s * ib2)
    C = dy * dy * ia2 + dz * dz * ib2 - 1.0
    disc = B * B - 4.0 * A * C
    sq = np.sqrt(np.maximum(disc, 0))
    t1 = (-B - sq) / (2 * A)
    t2 = (-B + sq) / (2 * A)
    hit = (disc > 0) & (t1 > 0)
    return np.where(hit, t1, _INF32), np.where(hit, t2, _INF32)


class _Hits:
    """Nearest hit per ray: distance, object, primitive code."""

    def __init__(self, shape):
        self.t = np.full(shape, _INF32, np.float32)
        self.obj = np.full(shape, -1, np.int64)

    def merge(self, rows, t, obj_rows):
        cur = self.t[rows]
        better = t < cur
        self.t[rows] = np.where(better, t, cur)
        self.obj[rows] = np.where(better, obj_rows[:, None], self.obj[rows])


def _cast_profiles(xs, ang_c, ang_s, kind, P, index, zt, rng, sensor_y, sensor_h):
    """Cast every ray of the profiles at positions xs; returns (t, obj) of shape (R, A)."""
    R = len(xs)
    xs32 = xs.astype(np.float32)
    ground = zt(xs).astype(np.float32)[:, None]
    oy = np.full((R, 1), sensor_y, np.float32)
    oz = ground + np.float32(sensor_h)
    c = ang_c[None, :]
    s = ang_s[None, :]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ic = 1.0 / c
        is_ = 1.0 / s
        hits = _Hits((R, len(ang_c)))
        # ground: road plane, sidewalk plane (+0.12 m beyond |y| = 5.5), curb face
        t_r = (ground - oz) * is_
        y_r = oy + t_r * c
        t_g = np.where((t_r > 0) & (np.abs(y_r) < 5.5), t_r, _INF32)
        t_s = (ground + np.float32(0.12) - oz) * is_
        y_s = oy + t_s * c
        t_g = np.minimum(t_g, np.where((t_s > 0) & (np.abs(y_s) >= 5.5), t_s, _INF32))
        t_c = (np.where(c > 0, np.float32(5.5), np.float32(-5.5)) - oy) * ic
        z_c = oz + t_c * s
        t_g = np.minimum(t_g, np.where((t_c > 0) & (z_c >= ground) & (z_c <= ground + 0.12), t_c, _INF32))
        hits.t[:] = t_g
        cells = index.cells_of(xs32, np.zeros(R, np.float32))
        start = index.start[cells]
        count = index.start[cells + 1] - start
        Pt = P.T
        for k in range(index.max_count):
            rows = np.flatnonzero(count > k)
            if len(rows) == 0:
                break
            obj = index.objs[start[rows] + k]
            kd = kind[obj]
            for kk in np.unique(kd):
                m = kd == kk
                r_ = rows[m]
                o = obj[m]
                g = lambda i, o=o: Pt[i][o].astype(np.float32)[:, None]  # noqa: E731
                x = xs32[r_][:, None]
                oyr, ozr, icr, isr, cr, sr = oy[r_], oz[r_], ic, is_, c, s
                if kk == _BUILDING:
                    inside = (x >= g(0)) & (x <= g(1))
                    t = _ray_rect(oyr, ozr, icr, isr, g(2), g(3), g(4), g(5))
                    hits.merge(r_, np.where(inside, t, _INF32), o)
                elif kk == _CAR:
                    u = x - g(0)
                    Lc, Wc, Hc, base = g(4), g(5), g(6), g(7)
                    eu = np.abs(2 * u / Lc)
                    body_top = base + 0.25 + 0.6 * np.sqrt(np.clip(1 - eu**8, 0, 1))
                    uc = np.abs((u - g(8)) / (0.3 * Lc))
                    cab_top = base + Hc * np.sqrt(np.clip(1 - uc**4, 0, 1))
                    ok = eu < 1
                    t = _ray_rect(oyr, ozr, icr, isr, g(1) - Wc / 2, g(1) + Wc / 2, base + 0.2, body_top)
                    t2 = _ray_rect(oyr, ozr, icr, isr, g(1) - 0.42 * Wc, g(1) + 0.42 * Wc, body_top, cab_top)
                    t = np.minimum(t, np.where(uc < 1, t2, _INF32))
                    hits.merge(r_, np.where(ok, t, _INF32), o)
                elif kk == _POLE:
                    dx = x - g(0)
                    r, top, base, dirn, la = g(2), g(4) + g(3), g(4), g(6), g(7)
                    hw = np.sqrt(np.maximum(r * r - dx * dx, 0))
                    t = np.where(np.abs(dx) < r, _ray_rect(oyr, ozr, icr, isr, g(1) - hw, g(1) + hw, base, top), _INF32)
                    end = g(1) + dirn * la
                    ta = _ray_rect(oyr, ozr, icr, isr, np.minimum(g(1), end), np.maximum(g(1), end), top - 0.08, top)
                    t = np.minimum(t, np.where((np.abs(dx) < 0.06) & (la > 0), ta, _INF32))
                    h0 = g(1) + dirn * (la - 0.35)
                    h1 = g(1) + dirn * (la + 0.2)
                    th = _ray_rect(oyr, ozr, icr, isr, np.minimum(h0, h1), np.maximum(h0, h1), top - 0.2, top)
                    t = np.minimum(t, np.where((np.abs(dx) < 0.18) & (la > 0), th, _INF32))
                    hits.merge(r_, t, o)
                else:  # tree crown (+ trunk) or bush: porous ellipsoids
                    dx = x - g(0)
                    r = g(2)
                    f = np.sqrt(np.clip(1 - (dx / r) ** 2, 0, 1))
                    ok = (np.abs(dx) < r) & (f > 0.05)
                    t1, t2 = _ray_ellipse(oyr, ozr, cr, sr, g(1), g(4), np.maximum(r * f, 1e-3),
                                          np.maximum(g(3) * f, 1e-3))
                    t1 = np.where(ok, t1, _INF32)
                    hit = np.flatnonzero(np.isfinite(t1))
                    if len(hit):
                        p_stop = 0.6 if kk == _TREE else 0.85
                        u = rng.random(len(hit), dtype=np.float32)
                        depth = rng.exponential(0.35, len(hit)).astype(np.float32)
                        tf1 = t1.ravel()
                        tf2 = t2.ravel()
                        tf1[hit] = np.where(u < p_stop, tf1[hit] + np.minimum(depth, tf2[hit] - tf1[hit]), _INF32)
                    if kk == _TREE:
                        tr = g(6)
                        hw = np.sqrt(np.maximum(tr * tr - dx * dx, 0))
                        tt = _ray_rect(oyr, ozr, icr, isr, g(1) - hw, g(1) + hw, g(5), g(4))
                        t1 = np.minimum(t1, np.where(np.abs(dx) < tr, tt, _INF32))
                    hits.merge(r_, t1, o)
    return hits.t, hits.obj, oy, oz, ground


def _street(n: int, rng: np.random.Generator, extent, ppm: float, rgb: bool, noise: float):
    L = extent[0] if extent is not None else max(n / ppm, 20.0)
    terr = _Terrain(rng, amplitude=1.0)
    zt = lambda x: terr(np.asarray(x, np.float64), np.zeros(np.shape(x)))  # noqa: E731
    kind, P, box = _street_layout(rng, L, zt)
    index = _CellIndex(box, -20.0, 0.0, L + 40.0, 1.0, 1.0)
    sensor_y, sensor_h, max_range = -1.75, 2.3, 60.0
    A = 1440
    ang = (np.arange(A) + 0.5) * (2 * np.pi / A)
    ang = ang[np.sin(ang) > -np.cos(np.radians(25.0))]  # the vehicle hides the nadir
    ang_c = np.cos(ang).astype(np.float32)
    ang_s = np.sin(ang).astype(np.float32)

    def cast(xs):
        t, obj, oy, oz, ground = _cast_profiles(xs, ang_c, ang_s, kind, P, index, zt, rng, sensor_y, sensor_h)
        t = t + rng.standard_normal(t.shape, dtype=np.float32) * np.float32(noise)
        keep = np.isfinite(t) & (t < max_range)
        # facade windows: no return through glass half of the time, else a recessed return
        yy = oy + t * ang_c[None, :]
        zz = oz + t * ang_s[None, :]
        ob = np.maximum(obj, 0)
        isb = (obj >= 0) & (kind[ob] == _BUILDING)
        bi = np.flatnonzero(isb & keep)
        win = np.zeros(t.shape, bool)
        if len(bi):
            o = obj.ravel()[bi]
            row = bi // t.shape[1]
            facade = np.abs(np.abs(yy.ravel()[bi]) - (10.0 + P[o, 7])) < 0.1
            dz = zz.ravel()[bi] - ground[row, 0]
            u = np.mod(xs[row] - P[o, 0], 3.4)
            w = facade & (u > 1.0) & (u < 2.4) & (np.mod(dz, 3.1) > 1.0) & (np.mod(dz, 3.1) < 2.4)
            wi = bi[w]
            drop = rng.random(len(wi)) < 0.5
            keep.ravel()[wi[drop]] = False
            rec = wi[~drop]
            win.ravel()[rec] = True
            yy.ravel()[rec] += np.sign(yy.ravel()[rec]) * np.float32(0.18)
        idx = np.flatnonzero(keep.ravel())
        row = idx // t.shape[1]
        return xs[row], yy.ravel()[idx], zz.ravel()[idx], obj.ravel()[idx], t.ravel()[idx], win.ravel()[idx]

    # hit rate from a pilot of random profiles, then evenly spaced profiles along the street
    pilot = cast(np.sort(rng.uniform(0, L, 48)))
    rate = max(len(pilot[0]) / (48 * len(ang)), 1e-3)
    n_prof = int(math.ceil(n / (rate * len(ang)) * 1.04)) + 1
    out = _Output(n, rgb)
    pos = 0
    per_chunk = max(1, _CHUNK // len(ang))
    frac = 0.5
    while pos < n:
        xs_all = (np.arange(n_prof) + frac) * (L / n_prof)
        for c0 in range(0, n_prof, per_chunk):
            if pos >= n:
                break
            x, y, z, obj, t, win = cast(xs_all[c0:c0 + per_chunk])
            m = min(len(x), n - pos)
            x, y, z, obj, t, win = x[:m], y[:m], z[:m], obj[:m], t[:m], win[:m]
            has = obj >= 0
            o = np.maximum(obj, 0)
            kd = np.where(has, kind[o], -1)
            lab = np.where(has, _KIND_CLASS[np.maximum(kd, 0)], 0)
            road = np.abs(y) < 5.5
            base_i = np.where(has, P[o, 12], np.where(road, 0.1, 0.3)).astype(np.float32)
            base_i = np.where(win, np.float32(0.05), base_i)
            inten = base_i * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.12)) / (1 + t / 40)
            col = None
            if rgb:
                ci = P[o, 13].astype(np.int64)
                col = np.where(road[:, None], _GROUND_RGB[0], _GROUND_RGB[1]).astype(np.float32)
                for kk, pal in ((_BUILDING, _FACADE_RGB), (_TREE, _TREE_RGB), (_BUSH, _TREE_RGB), (_CAR, _CAR_RGB)):
                    msk = kd == kk
                    if msk.any():
                        col[msk] = pal[ci[msk] % len(pal)]
                col[kd == _POLE] = (120, 120, 125)
                col[win] = (40, 50, 60)
                col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(8)
            xyz = np.stack([x, y.astype(np.float64), z.astype(np.float64)], 1)
            out.put_direct(pos, xyz, lab, obj, inten, col)
            pos += m
        frac = (frac + 0.381966) % 1.0  # more passes between the profiles if the pilot was optimistic
    traj = (0.0, L, sensor_y, sensor_h)
    return out, dict(extent=(0.0, -30.0, L, 30.0), n_objects=int(len(kind)), trajectory=traj)


# --------------------------------------------------------------------------- indoor (TLS)

_FURN_RGB = np.array([[120, 80, 50], [200, 200, 195], [60, 60, 70], [170, 130, 90], [90, 110, 140]], np.float32)
_FLOOR_RGB = np.array([[150, 110, 70], [130, 130, 135]], np.float32)


def _indoor_layout(rng: np.random.Generator, n_rooms: int, extent):
    """Rooms on a grid (0.2 m walls) and up to 8 furniture items per room as boxes.

    Returns room bounds (R, 6), boxes (R, K, 6) padded with empty boxes, box item ids (R, K).
    """
    if extent is not None:
        nx = max(1, int(round(extent[0] / 6.0)))
        ny = max(1, int(round(extent[1] / 6.0)))
        n_rooms = nx * ny
        widths = np.full(nx, extent[0] / nx)
        depths = np.full(ny, extent[1] / ny)
    else:
        nx = int(math.ceil(math.sqrt(n_rooms)))
        ny = int(math.ceil(n_rooms / nx))
        widths = rng.uniform(4.0, 8.0, nx)
        depths = rng.uniform(4.0, 8.0, ny)
    X = np.concatenate([[0], np.cumsum(widths)])
    Y = np.concatenate([[0], np.cumsum(depths)])
    rid = np.arange(n_rooms)
    cx, cy = rid % nx, rid // nx
    h = rng.uniform(2.6, 3.2, n_rooms)
    rooms = np.stack([X[cx] + 0.1, X[cx + 1] - 0.1, Y[cy] + 0.1, Y[cy + 1] - 0.1, np.zeros(n_rooms), h], 1)
    K = 8 * 3
    boxes = np.zeros((n_rooms, K, 6))
    boxes[:, :, 0], boxes[:, :, 1] = 1.0, -1.0  # empty
    item = np.full((n_rooms, K), -1, np.int64)
    nbox = np.zeros(n_rooms, np.int64)
    slots = [(i, j) for j in range(3) for i in range(3) if (i, j) != (1, 1)]
    for si, (i, j) in enumerate(slots):
        w = (rooms[:, 1] - rooms[:, 0]) / 3
        d = (rooms[:, 3] - rooms[:, 2]) / 3
        sx0 = rooms[:, 0] + i * w
        sy0 = rooms[:, 2] + j * d
        t = rng.choice(5, size=n_rooms, p=[0.3, 0.3, 0.15, 0.12, 0.13])
        bw = np.minimum(rng.uniform(0.6, 1.6, n_rooms), w - 0.3)
        bd = np.minimum(rng.uniform(0.6, 1.0, n_rooms), d - 0.3)
        fx = sx0 + 0.15 + rng.random(n_rooms) * (w - 0.3 - bw)
        fy = sy0 + 0.15 + rng.random(n_rooms) * (d - 0.3 - bd)
        hgt = np.select([t == 1, t == 2, t == 3, t == 4],
                        [np.full(n_rooms, 0.74), rng.uniform(0.8, 2.0, n_rooms), rng.uniform(0.3, 0.7, n_rooms),
                         rng.uniform(1.6, 2.2, n_rooms)], 0.0)
        # cabinets and crates are smaller than tables; shelves stand against the wall
        small = (t == 2) | (t == 3)
        bw = np.where(small, np.minimum(bw, rng.uniform(0.4, 0.9, n_rooms)), bw)
        bd = np.where(small, np.minimum(bd, rng.uniform(0.4, 0.6, n_rooms)), bd)
        shelf = t == 4
        bd = np.where(shelf, 0.35, bd)
        fy = np.where(shelf & (j == 0), rooms[:, 2], np.where(shelf & (j == 2), rooms[:, 3] - 0.35, fy))
        if j == 1:
            bw = np.where(shelf, 0.35, bw)
            bd = np.where(shelf, np.minimum(d - 0.3, 1.2), bd)
            fx = np.where(shelf & (i == 0), rooms[:, 0], np.where(shelf & (i == 2), rooms[:, 1] - 0.35, fx))
        parts = [(t > 0) & (t != 1), t == 1, t == 1, t == 1]
        geo = [
            (fx, fx + bw, fy, fy + bd, 0.0 * h, hgt),
            (fx, fx + bw, fy, fy + bd, hgt - 0.04, hgt),  # table top
            (fx, fx + 0.04, fy, fy + bd, 0.0 * h, hgt - 0.04),  # table side panels
            (fx + bw - 0.04, fx + bw, fy, fy + bd, 0.0 * h, hgt - 0.04),
        ]
        for valid, g in zip(parts, geo):
            r = np.flatnonzero(valid)
            k = nbox[r]
            boxes[r, k] = np.stack([np.broadcast_to(v, (n_rooms,))[r] for v in g], 1)
            item[r, k] = si
            nbox[r] += 1
    return rooms, boxes, item, nbox


def _indoor(n: int, rng: np.random.Generator, extent, ppr: float, rgb: bool, noise: float):
    n_rooms = max(1, int(round(n / ppr)))
    rooms, boxes, item, nbox = _indoor_layout(rng, n_rooms, extent)
    n_rooms = len(rooms)
    per_room = np.full(n_rooms, n // n_rooms, np.int64)
    per_room[: n % n_rooms] += 1
    item_int = rng.uniform(0.2, 0.7, (n_rooms, 8)).astype(np.float32)
    item_col = rng.integers(0, len(_FURN_RGB), (n_rooms, 8))
    floor_col = rng.integers(0, len(_FLOOR_RGB), n_rooms)
    # scanner station near the room centre, at 1.5 m
    st = np.stack([(rooms[:, 0] + rooms[:, 1]) / 2 + rng.uniform(-0.3, 0.3, n_rooms),
                   (rooms[:, 2] + rooms[:, 3]) / 2 + rng.uniform(-0.3, 0.3, n_rooms),
                   np.full(n_rooms, 1.5)], 1)
    out = _Output(n, rgb)
    pos = 0
    lo = np.float32(np.sin(np.radians(-55.0)))
    wall_i = np.array([0.35, 0.7, 0.6, 0.6, 0.6, 0.6], np.float32)
    for room in range(n_rooms):  # rays of one room only meet that room and its furniture
        m = int(per_room[room])
        az = rng.random(m, dtype=np.float32) * np.float32(2 * np.pi)
        # directions uniform on the sphere above 55 degrees below the horizon (tripod shadow)
        se = lo + rng.random(m, dtype=np.float32) * (1 - lo)
        ce = np.sqrt(np.maximum(1 - se * se, 0))
        d = np.stack([ce * np.cos(az), ce * np.sin(az), se], 0)
        o = st[room].astype(np.float32)
        rb = rooms[room].astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            # distance to the wall each axis heads for (inf along an axis the ray does not move)
            tx = np.where(d[0] != 0, (np.where(d[0] > 0, rb[1], rb[0]) - o[0]) * inv[0], _INF32)
            ty = np.where(d[1] != 0, (np.where(d[1] > 0, rb[3], rb[2]) - o[1]) * inv[1], _INF32)
            tz = np.where(d[2] != 0, (np.where(d[2] > 0, rb[5], rb[4]) - o[2]) * inv[2], _INF32)
            t = np.minimum(np.minimum(tx, ty), tz)
            # 0 floor, 1 ceiling, 2..5 walls x0, x1, y0, y1
            face = np.where(t == tz, np.where(d[2] < 0, 0, 1),
                            np.where(t == tx, np.where(d[0] > 0, 3, 2), np.where(d[1] > 0, 5, 4)))
            hit_item = np.full(m, -1, np.int64)
            for k in range(int(nbox[room])):
                b = boxes[room, k].astype(np.float32)
                t0 = (b[0] - o[0]) * inv[0]
                t1 = (b[1] - o[0]) * inv[0]
                tn = np.minimum(t0, t1)
                tf = np.maximum(t0, t1)
                for ax in (1, 2):
                    t0 = (b[2 * ax] - o[ax]) * inv[ax]
                    t1 = (b[2 * ax + 1] - o[ax]) * inv[ax]
                    np.maximum(tn, np.minimum(t0, t1), out=tn)
                    np.minimum(tf, np.maximum(t0, t1), out=tf)
                hit = (tn <= tf) & (tn > 0) & (tn < t)
                t = np.where(hit, tn, t)
                hit_item = np.where(hit, item[room, k], hit_item)
        t = t + rng.standard_normal(m, dtype=np.float32) * np.float32(noise)
        xyz = (o[:, None].astype(np.float64) + d * t).T
        furn = hit_item >= 0
        lab = np.where(furn, 9, np.where(face == 0, 6, np.where(face == 1, 8, 7)))
        inst = np.where(furn, n_rooms * 6 + room * 8 + hit_item, room * 6 + face).astype(np.int32)
        fi = np.maximum(hit_item, 0)
        base_i = np.where(furn, item_int[room, fi], wall_i[face])
        inten = base_i * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.1)) / (1 + t / 30)
        col = None
        if rgb:
            col = np.where((face == 0)[:, None], _FLOOR_RGB[floor_col[room]],
                           np.where((face == 1)[:, None], np.float32(240), np.array([225, 220, 210], np.float32)))
            col = np.where(furn[:, None], _FURN_RGB[item_col[room, fi]], col).astype(np.float32)
            col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(6)
        out.put_direct(pos, xyz, lab, inst, inten, col)
        pos += m
    ext = (float(rooms[:, 0].min() - 0.1), float(rooms[:, 2].min() - 0.1), float(rooms[:, 1].max() + 0.1),
           float(rooms[:, 3].max() + 0.1))
    return out, dict(extent=ext, n_rooms=int(n_rooms), stations=st)


# --------------------------------------------------------------------------- public API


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

    Returns
    -------
    PointCloud with ``labels`` (int64 classes of :data:`CLASS_NAMES`), attributes
    ``intensity`` (uint16), ``instance`` (int32, -1 for terrain), ``classification``
    (uint8 ASPRS-like code, :data:`ASPRS_CODES`) and optionally ``red``/``green``/``blue``;
    ``meta`` holds the scene parameters and class names.
    """
    kind = _check_kind(kind)
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 0:
        raise InputError(f"n_points: expected an integer >= 0, got {n_points!r}")
    n = int(n_points)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed: expected an integer, got {seed!r}")
    ext = _extent_xy(extent)
    if density is not None and not (isinstance(density, (int, float)) and np.isfinite(density) and density > 0):
        raise InputError(f"density: expected a positive number, got {density!r}")
    if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise >= 0):
        raise InputError(f"noise: expected a number >= 0 (metres), got {noise!r}")
    if utm_offset is True:
        offset = np.array(UTM_OFFSET)
    elif utm_offset is False or utm_offset is None:
        offset = np.zeros(3)
    else:
        try:
            offset = np.asarray(utm_offset, dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise InputError(f"utm_offset: expected a bool or 3 numbers, got {utm_offset!r}") from None
        if not np.all(np.isfinite(offset)):
            raise InputError(f"utm_offset: expected finite numbers, got {utm_offset!r}")
    rng = np.random.default_rng(int(seed))
    if n == 0:
        out, info = _Output(0, rgb), {"extent": (0.0, 0.0, 0.0, 0.0)}
    elif kind == "urban":
        out, info = _urban(n, rng, ext, float(density or 25.0), rgb, float(noise))
    elif kind == "street":
        out, info = _street(n, rng, ext, float(density or 5000.0), rgb, float(noise))
    else:
        out, info = _indoor(n, rng, ext, float(density or 150_000.0), rgb, float(noise))
    xyz = out.xyz
    if extent is not None and not isinstance(extent, (int, float)) and len(tuple(extent)) == 4:
        offset = offset + np.array([float(extent[0]), float(extent[1]), 0.0])  # (xmin, ymin, ...) origin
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
    return PointCloud(xyz=xyz, attributes=attrs, labels=out.labels, meta=meta)
