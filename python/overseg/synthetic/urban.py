"""The urban scene: a UAV/airborne (ALS) top-down scan of a city quarter (see the package
docstring). :func:`scan` samples pulses tile by tile, finds the highest surface under each,
lets tree crowns pass a share of pulses and adds the sparse points of walls, poles and trunks."""

from __future__ import annotations

import math

import numpy as np

from .als import CANOPY_INNER, CANOPY_THROUGH, CANOPY_TOP, VERTICAL, AlsSensor
from .common import (
    BUILDING,
    BUSH,
    CAR,
    CAR_RGB,
    CHUNK,
    GROUND_RGB,
    KIND_CLASS,
    NEG,
    POLE,
    ROOF_RGB,
    TREE,
    TREE_RGB,
    CellIndex,
    Output,
    Terrain,
)
from .urban_layout import HEIGHT_FNS, gather, ground_material, h_building, urban_layout

__all__ = ["scan"]

_GROUND_INTENSITY = np.array([0.10, 0.30, 0.28, 0.42], np.float32)
_WALL_RGB = np.array([210, 200, 185], np.float32)


def _eval_top(x, y, kind, Pt, index: CellIndex):
    """Highest surface over (x, y) among candidate objects.

    Returns (z_top, obj_top, z_under, obj_under, crown_bottom): *under* is the best
    surface that is not a tree crown (what a pulse passing through the canopy reaches).
    """
    n = len(x)
    z_top = np.full(n, NEG, np.float32)
    o_top = np.full(n, -1, np.int64)
    z_und = np.full(n, NEG, np.float32)
    o_und = np.full(n, -1, np.int64)
    bot = np.full(n, NEG, np.float32)
    if index.max_count == 0 or n == 0:
        return z_top, o_top, z_und, o_und, bot
    for pts, o, kk in index.candidates(index.cells_of(x, y), kind):
        z, zb = HEIGHT_FNS[int(kk)](gather(Pt, o), x[pts], y[pts])
        better = z > z_top[pts]
        z_top[pts] = np.where(better, z, z_top[pts])
        o_top[pts] = np.where(better, o, o_top[pts])
        if kk == TREE:
            bot[pts] = np.where(better, zb, bot[pts])
        else:
            bu = z > z_und[pts]
            z_und[pts] = np.where(bu, z, z_und[pts])
            o_und[pts] = np.where(bu, o, o_und[pts])
    return z_top, o_top, z_und, o_und, bot


def _vertical_samples(
    rng, kind, P, terrain, n_target: int, density: float, wall_factor: float, W: float, H: float
):
    """Sparse points on walls, pole shafts and trunks (what an off-nadir ALS sees).

    Returns x, y, z, obj arrays of at most ``n_target`` points.
    """
    pieces = []  # (area weights, sampler)
    # walls: 8 edges per building (4 of rectangle A, 4 of the wing B; interior parts rejected)
    bi = np.flatnonzero(kind == BUILDING)
    areas = []
    if len(bi):
        Pb = P[bi]
        e = []
        for r0 in (0, 4):
            X0, X1, Y0, Y1 = Pb[:, r0], Pb[:, r0 + 1], Pb[:, r0 + 2], Pb[:, r0 + 3]
            valid = X1 > X0
            for ax, ay, bx, by, nx, ny in (
                (X0, Y0, X1, Y0, 0, -1),
                (X1, Y0, X1, Y1, 1, 0),
                (X1, Y1, X0, Y1, 0, 1),
                (X0, Y1, X0, Y0, -1, 0),
            ):
                ln = np.where(valid, np.hypot(bx - ax, by - ay), 0.0)
                e.append(
                    np.stack(
                        [
                            np.arange(len(bi)),
                            ax,
                            ay,
                            bx,
                            by,
                            np.full(len(bi), nx),
                            np.full(len(bi), ny),
                            ln,
                        ],
                        1,
                    )
                )
        E = np.concatenate(e)
        E = E[E[:, 7] > 0]
        wall_area = E[:, 7] * (Pb[E[:, 0].astype(int), 9] + 1.0)
        pieces.append(("wall", E, wall_area * wall_factor))
        areas.append(wall_area.sum() * wall_factor)
    pi = np.flatnonzero(kind == POLE)
    if len(pi):
        a = 2 * np.pi * P[pi, 2] * P[pi, 3] * 2.0 * wall_factor
        pieces.append(("pole", pi, a))
    ti = np.flatnonzero(kind == TREE)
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
            m = min(int((cnt - got) * 1.3) + 8, CHUNK)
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
                z_in, _ = h_building(gather(P.T, b), xi, yi)
                z_out, _ = h_building(gather(P.T, b), xo, yo)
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


def scan(
    n: int, rng: np.random.Generator, extent, density: float, rgb: bool, noise: float,
    arng: np.random.Generator | None = None, nir: bool = False,
):  # fmt: skip
    """Urban points; with ``arng`` (the attribute stream) also the ALS attributes
    (:class:`.als.AlsSensor`), the geometry unchanged."""
    if extent is None:
        side = math.sqrt(n / density)
        W = H = side
    else:
        W, H = extent
        density = n / (W * H)
    terrain = Terrain(rng)
    lay = urban_layout(rng, W, H, terrain)
    kind, P, box = lay["kind"], lay["P"], lay["box"]
    Pt = np.ascontiguousarray(P.T, dtype=np.float32)
    index = CellIndex(box, 0.0, 0.0, W, H, 4.0)

    wall_factor = 0.25
    vx, vy, vz, vo = _vertical_samples(
        rng, kind, P, terrain, int(0.2 * n), density, wall_factor, W, H
    )
    n_top = n - len(vx)

    out = Output(n, rgb)
    sensor = None
    if arng is not None:
        out.enable_attributes(nir)
        sensor = AlsSensor(arng, W, H, kind, P, terrain, lay, rgb, nir)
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
        t_end = int(np.searchsorted(tcum, tcum[t_start] + CHUNK, side="right")) - 1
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
            is_tree[is_tree] = kind[obj[is_tree]] == TREE
            tr = np.flatnonzero(is_tree)
            cat = np.zeros(m, np.int8) if sensor is not None else None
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
                if cat is not None:
                    cat[tr[through]] = CANOPY_THROUGH
                    cat[tr[inner]] = CANOPY_INNER
                    cat[tr[rough]] = CANOPY_TOP
            _put(out, pos, x, y, z, obj, rng, kind, P, lay, noise)
            if sensor is not None:
                sensor.points(out, pos, x, y, obj, cat)
        pos += m
        t_start = t_end
    for s0 in range(0, len(vx), CHUNK):
        sl = slice(s0, s0 + CHUNK)
        _put(out, pos + s0, vx[sl], vy[sl], vz[sl], vo[sl], rng, kind, P, lay, noise, vertical=True)
        if sensor is not None:
            cat = np.full(len(vx[sl]), VERTICAL, np.int8)
            sensor.points(out, pos + s0, vx[sl], vy[sl], vo[sl], cat)
    info = dict(extent=(0.0, 0.0, W, H), density=density, n_objects=int(len(kind)))
    if sensor is not None:
        info["sensor"] = sensor.meta()
    return out, info


def _put(out, pos, x, y, z, obj, rng, kind, P, lay, noise, vertical=False):
    """Urban points: labels, instance, noise, intensity and colour from their object."""
    m = len(x)
    sl = slice(pos, pos + m)
    has = obj >= 0
    # a sentinel object row for terrain points keeps the gathers valid without objects
    kind = np.concatenate([kind, [-1]])
    P = np.concatenate([P, np.zeros((1, P.shape[1]))])
    o = np.where(has, obj, len(kind) - 1)
    kd = kind[o]
    out.labels[sl] = np.where(has, KIND_CLASS[np.maximum(kd, 0)], 0)
    out.instance[sl] = obj
    sn = np.float32(noise * 0.4)
    out.xyz[sl, 0] = x + rng.standard_normal(m, dtype=np.float32) * sn
    out.xyz[sl, 1] = y + rng.standard_normal(m, dtype=np.float32) * sn
    out.xyz[sl, 2] = z + rng.standard_normal(m, dtype=np.float32) * np.float32(noise)
    xf, yf = x.astype(np.float32), y.astype(np.float32)
    mat = ground_material(xf, yf, lay["lot_type"], lay["nlx"], lay["nly"])
    base_i = np.where(has, P[o, 12].astype(np.float32), _GROUND_INTENSITY[mat])
    if vertical:
        base_i = np.where(kd == BUILDING, np.float32(0.45), base_i)
    inten = base_i * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.12))
    inten += rng.standard_normal(m, dtype=np.float32) * np.float32(0.02)
    out.intensity[sl] = (np.clip(inten, 0, 1) * 65535).astype(np.uint16)
    if out.rgb is not None:
        ci = P[o, 13].astype(np.int64)
        col = GROUND_RGB[mat]
        for kk, pal in ((BUILDING, ROOF_RGB), (TREE, TREE_RGB), (BUSH, TREE_RGB), (CAR, CAR_RGB)):
            msk = kd == kk
            if msk.any():
                col[msk] = pal[ci[msk] % len(pal)]
        col[kd == POLE] = (120, 120, 125)
        if vertical:
            col[kd == BUILDING] = _WALL_RGB
        col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(8)
        out.rgb[sl] = (np.clip(col, 0, 255) * 256).astype(np.uint16)
