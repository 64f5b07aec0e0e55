"""The street scene: mobile mapping (MLS) along a straight street, every ray of a profile
scanner cast against facades with windows, parked cars, poles, street trees, front-yard
bushes, road, curbs and sidewalks."""

from __future__ import annotations

import math

import numpy as np

from .common import (
    BUILDING,
    BUSH,
    CAR,
    CAR_RGB,
    CHUNK,
    FACADE_RGB,
    GROUND_RGB,
    INF32,
    KIND_CLASS,
    POLE,
    TREE,
    TREE_RGB,
    CellIndex,
    ObjectTable,
    Output,
    Terrain,
    params,
)
from .mls import MlsSensor, depth_steps

__all__ = ["scan"]


def _street_layout(
    rng: np.random.Generator, L: float, zt
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Objects along a straight street on the x axis (road |y| < 5.5, sidewalks to |y| = 10)."""
    objs = ObjectTable()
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
        P = params(
            nb,
            c0=xb[:, 0],
            c1=xb[:, 1],
            c2=np.minimum(near, far),
            c3=np.maximum(near, far),
            c4=g - 0.5,
            c5=g + h,
            c6=side,
            c7=sb,
            c12=rng.uniform(0.3, 0.6, nb),
            c13=rng.integers(0, 4, nb),
        )
        objs.add(BUILDING, P, np.stack([xb[:, 0], xb[:, 1], np.zeros(nb), np.zeros(nb)], 1))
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
                P = params(
                    n,
                    c0=cx,
                    c1=cy,
                    c2=r,
                    c3=c,
                    c4=base + 0.45 * c,
                    c5=base,
                    c12=rng.uniform(0.3, 0.45, n),
                    c13=rng.integers(0, 4, n),
                )
                objs.add(BUSH, P, np.stack([cx - r, cx + r, np.zeros(n), np.zeros(n)], 1))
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
            P = params(
                n,
                c0=cx,
                c1=cy,
                c2=1.0,
                c3=0.0,
                c4=Lc,
                c5=Wc,
                c6=Hc,
                c7=zt(cx),
                c8=np.where(van, 0.15 * Lc, rng.uniform(-0.08, 0.05, n) * Lc),
                c12=rng.uniform(0.2, 0.85, n),
                c13=rng.integers(0, 6, n),
            )
            objs.add(CAR, P, np.stack([cx - Lc / 2, cx + Lc / 2, np.zeros(n), np.zeros(n)], 1))
        # sidewalk: poles / street lights and trees in 12 m slots
        s_ = np.arange(6.0, L, 12.0) + rng.uniform(-2.0, 2.0, len(np.arange(6.0, L, 12.0)))
        t = rng.choice(3, size=len(s_), p=[0.35, 0.35, 0.3])
        pm = s_[t == 1]
        n = len(pm)
        if n:
            la = np.where(rng.random(n) < 0.75, rng.uniform(0.8, 2.0, n), 0.0)
            P = params(
                n,
                c0=pm,
                c1=side * 6.2,
                c2=rng.uniform(0.08, 0.14, n),
                c3=rng.uniform(6.0, 9.0, n),
                c4=zt(pm) + 0.12,
                c5=0.0,
                c6=-side,
                c7=la,
                c12=rng.uniform(0.35, 0.55, n),
            )
            objs.add(POLE, P, np.stack([pm - 0.2, pm + 0.2, np.zeros(n), np.zeros(n)], 1))
        tm = s_[t == 2]
        n = len(tm)
        if n:
            r = rng.uniform(1.2, 1.9, n)
            c = r * rng.uniform(0.8, 1.2, n)
            trunk_h = rng.uniform(3.0, 4.0, n)
            base = zt(tm) + 0.12
            P = params(
                n,
                c0=tm,
                c1=side * 7.6,
                c2=r,
                c3=c,
                c4=base + trunk_h + 0.7 * c,
                c5=base,
                c6=rng.uniform(0.12, 0.2, n),
                c11=trunk_h,
                c12=rng.uniform(0.25, 0.45, n),
                c13=rng.integers(0, 4, n),
            )
            objs.add(TREE, P, np.stack([tm - r, tm + r, np.zeros(n), np.zeros(n)], 1))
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
    return np.where((tmin <= tmax) & (tmin > 0), tmin, INF32)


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
    return np.where(hit, t1, INF32), np.where(hit, t2, INF32)


class _Hits:
    """Nearest hit per ray: distance, object, primitive code."""

    def __init__(self, shape):
        self.t = np.full(shape, INF32, np.float32)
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
        t_g = np.where((t_r > 0) & (np.abs(y_r) < 5.5), t_r, INF32)
        t_s = (ground + np.float32(0.12) - oz) * is_
        y_s = oy + t_s * c
        t_g = np.minimum(t_g, np.where((t_s > 0) & (np.abs(y_s) >= 5.5), t_s, INF32))
        t_c = (np.where(c > 0, np.float32(5.5), np.float32(-5.5)) - oy) * ic
        z_c = oz + t_c * s
        t_g = np.minimum(
            t_g, np.where((t_c > 0) & (z_c >= ground) & (z_c <= ground + 0.12), t_c, INF32)
        )
        hits.t[:] = t_g
        cells = index.cells_of(xs32, np.zeros(R, np.float32))
        Pt = P.T
        for r_, o, kk in index.candidates(cells, kind):
            g = lambda i, o=o: Pt[i][o].astype(np.float32)[:, None]  # noqa: E731
            x = xs32[r_][:, None]
            oyr, ozr, icr, isr, cr, sr = oy[r_], oz[r_], ic, is_, c, s
            if kk == BUILDING:
                inside = (x >= g(0)) & (x <= g(1))
                t = _ray_rect(oyr, ozr, icr, isr, g(2), g(3), g(4), g(5))
                hits.merge(r_, np.where(inside, t, INF32), o)
            elif kk == CAR:
                u = x - g(0)
                Lc, Wc, Hc, base = g(4), g(5), g(6), g(7)
                eu = np.abs(2 * u / Lc)
                body_top = base + 0.25 + 0.6 * np.sqrt(np.clip(1 - eu**8, 0, 1))
                uc = np.abs((u - g(8)) / (0.3 * Lc))
                cab_top = base + Hc * np.sqrt(np.clip(1 - uc**4, 0, 1))
                ok = eu < 1
                t = _ray_rect(
                    oyr, ozr, icr, isr, g(1) - Wc / 2, g(1) + Wc / 2, base + 0.2, body_top
                )
                t2 = _ray_rect(
                    oyr, ozr, icr, isr, g(1) - 0.42 * Wc, g(1) + 0.42 * Wc, body_top, cab_top
                )
                t = np.minimum(t, np.where(uc < 1, t2, INF32))
                hits.merge(r_, np.where(ok, t, INF32), o)
            elif kk == POLE:
                dx = x - g(0)
                r, top, base, dirn, la = g(2), g(4) + g(3), g(4), g(6), g(7)
                hw = np.sqrt(np.maximum(r * r - dx * dx, 0))
                t = np.where(
                    np.abs(dx) < r,
                    _ray_rect(oyr, ozr, icr, isr, g(1) - hw, g(1) + hw, base, top),
                    INF32,
                )
                end = g(1) + dirn * la
                ta = _ray_rect(
                    oyr,
                    ozr,
                    icr,
                    isr,
                    np.minimum(g(1), end),
                    np.maximum(g(1), end),
                    top - 0.08,
                    top,
                )
                t = np.minimum(t, np.where((np.abs(dx) < 0.06) & (la > 0), ta, INF32))
                h0 = g(1) + dirn * (la - 0.35)
                h1 = g(1) + dirn * (la + 0.2)
                th = _ray_rect(
                    oyr, ozr, icr, isr, np.minimum(h0, h1), np.maximum(h0, h1), top - 0.2, top
                )
                t = np.minimum(t, np.where((np.abs(dx) < 0.18) & (la > 0), th, INF32))
                hits.merge(r_, t, o)
            else:  # tree crown (+ trunk) or bush: porous ellipsoids
                dx = x - g(0)
                r = g(2)
                f = np.sqrt(np.clip(1 - (dx / r) ** 2, 0, 1))
                ok = (np.abs(dx) < r) & (f > 0.05)
                t1, t2 = _ray_ellipse(
                    oyr,
                    ozr,
                    cr,
                    sr,
                    g(1),
                    g(4),
                    np.maximum(r * f, 1e-3),
                    np.maximum(g(3) * f, 1e-3),
                )
                t1 = np.where(ok, t1, INF32)
                hit = np.flatnonzero(np.isfinite(t1))
                if len(hit):
                    p_stop = 0.6 if kk == TREE else 0.85
                    u = rng.random(len(hit), dtype=np.float32)
                    depth = rng.exponential(0.35, len(hit)).astype(np.float32)
                    tf1 = t1.ravel()
                    tf2 = t2.ravel()
                    tf1[hit] = np.where(
                        u < p_stop, tf1[hit] + np.minimum(depth, tf2[hit] - tf1[hit]), INF32
                    )
                if kk == TREE:
                    tr = g(6)
                    hw = np.sqrt(np.maximum(tr * tr - dx * dx, 0))
                    tt = _ray_rect(oyr, ozr, icr, isr, g(1) - hw, g(1) + hw, g(5), g(4))
                    t1 = np.minimum(t1, np.where(np.abs(dx) < tr, tt, INF32))
                hits.merge(r_, t1, o)
    return hits.t, hits.obj, oy, oz, ground


def scan(
    n: int, rng: np.random.Generator, extent, ppm: float, rgb: bool, noise: float,
    arng: np.random.Generator | None = None, nir: bool = False,
):  # fmt: skip
    """Street points; with ``arng`` (the attribute stream) also the MLS attributes
    (:class:`.mls.MlsSensor`), the geometry unchanged."""
    L = extent[0] if extent is not None else max(n / ppm, 20.0)
    terr = Terrain(rng, amplitude=1.0)
    zt = lambda x: terr(np.asarray(x, np.float64), np.zeros(np.shape(x)))  # noqa: E731
    kind, P, box = _street_layout(rng, L, zt)
    index = CellIndex(box, -20.0, 0.0, L + 40.0, 1.0, 1.0)
    sensor_y, sensor_h, max_range = -1.75, 2.3, 60.0
    A = 1440
    ang = (np.arange(A) + 0.5) * (2 * np.pi / A)
    ang = ang[np.sin(ang) > -np.cos(np.radians(25.0))]  # the vehicle hides the nadir
    ang_c = np.cos(ang).astype(np.float32)
    ang_s = np.sin(ang).astype(np.float32)
    sensor = MlsSensor(arng, kind, P, ang_c, ang_s, rgb, nir) if arng is not None else None

    def cast(xs):
        t, obj, oy, oz, ground = _cast_profiles(
            xs, ang_c, ang_s, kind, P, index, zt, rng, sensor_y, sensor_h
        )
        t = t + rng.standard_normal(t.shape, dtype=np.float32) * np.float32(noise)
        keep = np.isfinite(t) & (t < max_range)
        # facade windows: no return through glass half of the time, else a recessed return
        yy = oy + t * ang_c[None, :]
        zz = oz + t * ang_s[None, :]
        ob = np.maximum(obj, 0)
        isb = (obj >= 0) & (kind[ob] == BUILDING)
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
        extra = None
        if sensor is not None:  # ray (angle) index and depth steps, for the attributes
            behind, front = depth_steps(t, keep)
            extra = (idx % t.shape[1], behind.ravel()[idx], front.ravel()[idx])
        return (
            xs[row],
            yy.ravel()[idx],
            zz.ravel()[idx],
            obj.ravel()[idx],
            t.ravel()[idx],
            win.ravel()[idx],
            extra,
        )

    # hit rate from a pilot of random profiles, then evenly spaced profiles along the street
    pilot = cast(np.sort(rng.uniform(0, L, 48)))
    rate = max(len(pilot[0]) / (48 * len(ang)), 1e-3)
    n_prof = int(math.ceil(n / (rate * len(ang)) * 1.04)) + 1
    out = Output(n, rgb)
    if sensor is not None:
        out.enable_attributes(nir)
    pos = 0
    per_chunk = max(1, CHUNK // len(ang))
    frac = 0.5
    while pos < n:
        xs_all = (np.arange(n_prof) + frac) * (L / n_prof)
        for c0 in range(0, n_prof, per_chunk):
            if pos >= n:
                break
            x, y, z, obj, t, win, extra = cast(xs_all[c0 : c0 + per_chunk])
            m = min(len(x), n - pos)
            x, y, z, obj, t, win = x[:m], y[:m], z[:m], obj[:m], t[:m], win[:m]
            has = obj >= 0
            o = np.maximum(obj, 0)
            kd = np.where(has, kind[o], -1)
            lab = np.where(has, KIND_CLASS[np.maximum(kd, 0)], 0)
            road = np.abs(y) < 5.5
            base_i = np.where(has, P[o, 12], np.where(road, 0.1, 0.3)).astype(np.float32)
            base_i = np.where(win, np.float32(0.05), base_i)
            inten = (
                base_i
                * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.12))
                / (1 + t / 40)
            )
            col = None
            if rgb:
                ci = P[o, 13].astype(np.int64)
                col = np.where(road[:, None], GROUND_RGB[0], GROUND_RGB[1]).astype(np.float32)
                for kk, pal in (
                    (BUILDING, FACADE_RGB),
                    (TREE, TREE_RGB),
                    (BUSH, TREE_RGB),
                    (CAR, CAR_RGB),
                ):
                    msk = kd == kk
                    if msk.any():
                        col[msk] = pal[ci[msk] % len(pal)]
                col[kd == POLE] = (120, 120, 125)
                col[win] = (40, 50, 60)
                col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(8)
            xyz = np.stack([x, y.astype(np.float64), z.astype(np.float64)], 1)
            out.put_direct(pos, xyz, lab, obj, inten, col)
            if sensor is not None:
                aidx, behind, front = (e[:m] for e in extra)
                sensor.points(out, pos, x, y, z, obj, t, win, aidx, behind, front)
            pos += m
        frac = (
            frac + 0.381966
        ) % 1.0  # more passes between the profiles if the pilot was optimistic
    traj = (0.0, L, sensor_y, sensor_h)
    info = dict(extent=(0.0, -30.0, L, 30.0), n_objects=int(len(kind)), trajectory=traj)
    if sensor is not None:
        info["sensor"] = sensor.meta()
    return out, info
