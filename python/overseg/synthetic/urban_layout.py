"""Layout of the urban scene: a street grid with lots (buildings, parks, gardens, parking,
plazas), the objects on them as an object table, their top-down height functions and the
ground material under any point."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .common import BUILDING, BUSH, CAR, NEG, POLE, TREE, ObjectTable, Terrain, params

__all__ = ["h_building", "gather", "HEIGHT_FNS", "urban_layout", "ground_material"]

# top-down height functions


def _roof(x, y, x0, x1, y0, y1, base, h, slope, roof):
    """Roof height over one rectangle: 0 flat, 1 gable (ridge along the longer side), 2 hip."""
    wide_x = (x1 - x0) >= (y1 - y0)
    d_gable = np.where(
        wide_x, (y1 - y0) / 2 - np.abs(y - (y0 + y1) / 2), (x1 - x0) / 2 - np.abs(x - (x0 + x1) / 2)
    )
    d_hip = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))
    d = np.where(roof == 1, d_gable, np.where(roof == 2, d_hip, 0.0))
    return base + h + slope * np.maximum(d, 0.0)


def h_building(g, x, y):
    inA = (x >= g(0)) & (x <= g(1)) & (y >= g(2)) & (y <= g(3))
    inB = (x >= g(4)) & (x <= g(5)) & (y >= g(6)) & (y <= g(7))
    zA = _roof(x, y, g(0), g(1), g(2), g(3), g(8), g(9), g(10), g(11))
    zB = _roof(x, y, g(4), g(5), g(6), g(7), g(8), g(9), g(10), g(11))
    z = np.maximum(np.where(inA, zA, NEG), np.where(inB, zB, NEG))
    return z, np.full_like(z, NEG)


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
    return np.where(inside, top, NEG), np.where(inside, bot, NEG)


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
    cab = np.where((np.abs(uc) < 1) & (np.abs(vc) < 1), cab, NEG)
    z = np.where(inside, np.maximum(body, cab), NEG)
    return z, np.full_like(z, NEG)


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
    z = np.where(disk | arm, top, NEG)
    z = np.where(head & (la > 0), top - 0.05, z)
    return z, np.full_like(z, NEG)


def gather(Pt: np.ndarray, o: np.ndarray):
    """Column accessor over a transposed (NP, n_obj) parameter table for objects ``o``."""
    return lambda k: Pt[k][o]


HEIGHT_FNS = {BUILDING: h_building, TREE: _h_crown, BUSH: _h_crown, CAR: _h_car, POLE: _h_pole}


# layout

_PERIOD = 60.0  # street grid period (m)
_ROAD_HALF = 6.0  # road centre line to block edge: 4 m carriageway + 2 m sidewalk
_LOT = 24.0
_LOT_BUILDING, _LOT_PARK, _LOT_GARDEN, _LOT_PARKING, _LOT_PLAZA = 0, 1, 2, 3, 4


def _lot_origin(i: np.ndarray) -> np.ndarray:
    """x (or y) of the lower edge of lot i along one axis (two lots per block)."""
    return (i // 2) * _PERIOD + _ROAD_HALF + (i % 2) * _LOT


def urban_layout(rng: np.random.Generator, W: float, H: float, terrain: Terrain) -> dict[str, Any]:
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
    objs = ObjectTable()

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
        P = params(
            nb,
            c0=AX0,
            c1=AX1,
            c2=AY0,
            c3=AY1,
            c4=BX0,
            c5=BX1,
            c6=BY0,
            c7=BY1,
            c8=base,
            c9=h,
            c10=slope,
            c11=roof,
            c12=inten,
            c13=color,
        )
        box = np.stack(
            [
                np.minimum(AX0, np.where(wing, BX0, AX0)),
                np.maximum(AX1, np.where(wing, BX1, AX1)),
                np.minimum(AY0, np.where(wing, BY0, AY0)),
                np.maximum(AY1, np.where(wing, BY1, AY1)),
            ],
            1,
        )
        objs.add(BUILDING, P, box)

    def trees(cx, cy, r, c, trunk_h, cone, kind, base_off=0.0):
        n = len(cx)
        base = terrain(cx, cy) + base_off
        zc = np.where(cone, base + trunk_h + c, base + trunk_h + 0.7 * c)
        if kind == BUSH:
            zc = base + 0.45 * c
        amp = np.where(cone, 0.04, rng.uniform(0.06, 0.15, n))
        P = params(
            n,
            c0=cx,
            c1=cy,
            c2=r,
            c3=c,
            c4=zc,
            c5=base,
            c6=np.clip(0.08 * r, 0.08, 0.3),
            c7=rng.uniform(0, 2 * np.pi, n),
            c8=rng.uniform(0, 2 * np.pi, n),
            c9=cone.astype(float),
            c10=amp,
            c11=trunk_h,
            c12=rng.uniform(0.25, 0.45, n),
            c13=rng.integers(0, 4, n),
        )
        rr = 1.25 * r
        objs.add(kind, P, np.stack([cx - rr, cx + rr, cy - rr, cy + rr], 1))

    def sub_cells(lot: int, side: int, share: float) -> tuple[np.ndarray, np.ndarray]:
        """The ``side`` x ``side`` sub-cells of the lots of type ``lot``, each kept with
        probability ``share`` (the first of a lot always): their lot and sub-cell index."""
        sel = np.flatnonzero(lot_type == lot)
        if len(sel) == 0:
            return sel, sel
        cells = side * side
        li = np.repeat(sel, cells)
        sub = np.tile(np.arange(cells), len(sel))
        keep = rng.random(len(sel) * cells) < share
        keep[::cells] |= True  # at least one per lot
        return li[keep], sub[keep]

    # -- parks: 3x3 sub-cells of 8 m, one tree each (75 %)
    li, sub = sub_cells(_LOT_PARK, 3, 0.75)
    if len(li):
        n = len(li)
        cone = rng.random(n) < 0.3
        r = np.where(cone, rng.uniform(1.4, 2.4, n), rng.uniform(1.8, 3.2, n))
        jit = np.maximum(4.0 - 1.3 * r, 0.0)
        cx = ox[li] + (sub % 3) * 8 + 4 + rng.uniform(-1, 1, n) * jit
        cy = oy[li] + (sub // 3) * 8 + 4 + rng.uniform(-1, 1, n) * jit
        c = np.where(cone, r * rng.uniform(1.6, 2.6, n), r * rng.uniform(0.8, 1.3, n))
        trees(cx, cy, r, c, rng.uniform(1.5, 3.5, n), cone, TREE)

    # -- gardens: 4x4 sub-cells of 6 m, one bush each (45 %)
    li, sub = sub_cells(_LOT_GARDEN, 4, 0.45)
    if len(li):
        n = len(li)
        r = rng.uniform(0.5, 1.6, n)
        jit = np.maximum(3.0 - 1.3 * r, 0.0)
        cx = ox[li] + (sub % 4) * 6 + 3 + rng.uniform(-1, 1, n) * jit
        cy = oy[li] + (sub // 4) * 6 + 3 + rng.uniform(-1, 1, n) * jit
        trees(cx, cy, r, rng.uniform(0.4, 1.2, n), np.zeros(n), np.zeros(n, bool), BUSH)

    def cars(cx, cy, ang):
        n = len(cx)
        van = rng.random(n) < 0.12
        L = np.where(van, rng.uniform(4.8, 5.6, n), rng.uniform(3.8, 4.9, n))
        Wc = np.where(van, rng.uniform(1.9, 2.05, n), rng.uniform(1.65, 1.9, n))
        Hc = np.where(van, rng.uniform(1.9, 2.3, n), rng.uniform(1.35, 1.65, n))
        off = np.where(van, 0.15 * L, rng.uniform(-0.08, 0.05, n) * L)
        base = terrain(cx, cy)
        P = params(
            n,
            c0=cx,
            c1=cy,
            c2=np.cos(ang),
            c3=np.sin(ang),
            c4=L,
            c5=Wc,
            c6=Hc,
            c7=base,
            c8=off,
            c12=rng.uniform(0.2, 0.85, n),
            c13=rng.integers(0, 6, n),
        )
        rr = 0.5 * np.hypot(L, Wc) + 0.05
        objs.add(CAR, P, np.stack([cx - rr, cx + rr, cy - rr, cy + rr], 1))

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
        x, y = road_xy(
            axis, s + rng.uniform(-0.6, 0.6, n), c, sd * (2.95 + rng.uniform(-0.1, 0.1, n))
        )
        ang = (
            (0.0 if axis == 0 else np.pi / 2)
            + rng.uniform(-0.04, 0.04, n)
            + np.where(sd > 0, np.pi, 0.0)
        )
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
            P = params(
                n,
                c0=x,
                c1=y,
                c2=r,
                c3=rng.uniform(6.0, 9.0, n),
                c4=base,
                c5=adx,
                c6=ady,
                c7=la,
                c12=rng.uniform(0.35, 0.55, n),
                c13=0,
            )
            rr = la + 0.3
            objs.add(POLE, P, np.stack([x - rr, x + rr, y - rr, y + rr], 1))
        tm = t == 2
        n = int(tm.sum())
        if n:
            x, y = road_xy(axis, s[tm], c[tm], sd[tm] * 5.0)
            r = rng.uniform(1.4, 2.3, n)
            trees(
                x,
                y,
                r,
                r * rng.uniform(0.8, 1.2, n),
                rng.uniform(2.8, 4.0, n),
                np.zeros(n, bool),
                TREE,
            )

    kind, P, box = objs.finish()
    # objects must touch the extent
    keep = (box[:, 1] > 0) & (box[:, 0] < W) & (box[:, 3] > 0) & (box[:, 2] < H)
    return dict(kind=kind[keep], P=P[keep], box=box[keep], lot_type=lot_type, nlx=nlx, nly=nly)


def ground_material(x, y, lot_type, nlx, nly):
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
