"""The indoor scene: a terrestrial scan of a floor of rooms (floor, walls, ceiling) with
tables, cabinets, crates and shelves; one scanner station per room."""

from __future__ import annotations

import math

import numpy as np

from .common import INF32, Output
from .materials import Renderer, material_id

__all__ = ["scan"]

_FURN_RGB = np.array(
    [[120, 80, 50], [200, 200, 195], [60, 60, 70], [170, 130, 90], [90, 110, 140]], np.float32
)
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
    rooms = np.stack(
        [X[cx] + 0.1, X[cx + 1] - 0.1, Y[cy] + 0.1, Y[cy + 1] - 0.1, np.zeros(n_rooms), h], 1
    )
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
        hgt = np.select(
            [t == 1, t == 2, t == 3, t == 4],
            [
                np.full(n_rooms, 0.74),
                rng.uniform(0.8, 2.0, n_rooms),
                rng.uniform(0.3, 0.7, n_rooms),
                rng.uniform(1.6, 2.2, n_rooms),
            ],
            0.0,
        )
        # cabinets and crates are smaller than tables; shelves stand against the wall
        small = (t == 2) | (t == 3)
        bw = np.where(small, np.minimum(bw, rng.uniform(0.4, 0.9, n_rooms)), bw)
        bd = np.where(small, np.minimum(bd, rng.uniform(0.4, 0.6, n_rooms)), bd)
        shelf = t == 4
        bd = np.where(shelf, 0.35, bd)
        fy = np.where(
            shelf & (j == 0), rooms[:, 2], np.where(shelf & (j == 2), rooms[:, 3] - 0.35, fy)
        )
        if j == 1:
            bw = np.where(shelf, 0.35, bw)
            bd = np.where(shelf, np.minimum(d - 0.3, 1.2), bd)
            fx = np.where(
                shelf & (i == 0), rooms[:, 0], np.where(shelf & (i == 2), rooms[:, 1] - 0.35, fx)
            )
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


def scan(
    n: int, rng: np.random.Generator, extent, ppr: float, rgb: bool, noise: float,
    arng: np.random.Generator | None = None, nir: bool = False,
):  # fmt: skip
    """Indoor points; with ``arng`` (the attribute stream) also the TLS attributes (one
    ``point_source_id`` and calibration per station, single returns), the geometry
    unchanged."""
    n_rooms = max(1, int(round(n / ppr)))
    rooms, boxes, item, nbox = _indoor_layout(rng, n_rooms, extent)
    n_rooms = len(rooms)
    per_room = np.full(n_rooms, n // n_rooms, np.int64)
    per_room[: n % n_rooms] += 1
    item_int = rng.uniform(0.2, 0.7, (n_rooms, 8)).astype(np.float32)
    item_col = rng.integers(0, len(_FURN_RGB), (n_rooms, 8))
    floor_col = rng.integers(0, len(_FLOOR_RGB), n_rooms)
    # scanner station near the room centre, at 1.5 m
    st = np.stack(
        [
            (rooms[:, 0] + rooms[:, 1]) / 2 + rng.uniform(-0.3, 0.3, n_rooms),
            (rooms[:, 2] + rooms[:, 3]) / 2 + rng.uniform(-0.3, 0.3, n_rooms),
            np.full(n_rooms, 1.5),
        ],
        1,
    )
    out = Output(n, rgb)
    renderer = None
    if arng is not None:
        out.enable_attributes(nir)
        renderer = Renderer(arng, n_rooms, r_ref=3.0, r0=4.0, sun=False, rgb=rgb, nir=nir)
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
            tx = np.where(d[0] != 0, (np.where(d[0] > 0, rb[1], rb[0]) - o[0]) * inv[0], INF32)
            ty = np.where(d[1] != 0, (np.where(d[1] > 0, rb[3], rb[2]) - o[1]) * inv[1], INF32)
            tz = np.where(d[2] != 0, (np.where(d[2] > 0, rb[5], rb[4]) - o[2]) * inv[2], INF32)
            t = np.minimum(np.minimum(tx, ty), tz)
            # 0 floor, 1 ceiling, 2..5 walls x0, x1, y0, y1
            face = np.where(
                t == tz,
                np.where(d[2] < 0, 0, 1),
                np.where(t == tx, np.where(d[0] > 0, 3, 2), np.where(d[1] > 0, 5, 4)),
            )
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
        inten = (
            base_i * (1 + rng.standard_normal(m, dtype=np.float32) * np.float32(0.1)) / (1 + t / 30)
        )
        col = None
        if rgb:
            col = np.where(
                (face == 0)[:, None],
                _FLOOR_RGB[floor_col[room]],
                np.where(
                    (face == 1)[:, None], np.float32(240), np.array([225, 220, 210], np.float32)
                ),
            )
            col = np.where(furn[:, None], _FURN_RGB[item_col[room, fi]], col).astype(np.float32)
            col += rng.standard_normal((m, 1), dtype=np.float32) * np.float32(6)
        out.put_direct(pos, xyz, lab, inst, inten, col)
        if renderer is not None:
            furn_col = item_col[room, fi]
            _attributes(out, pos, renderer, room, d, t, face, furn, furn_col, floor_col[room])
        pos += m
    ext = (
        float(rooms[:, 0].min() - 0.1),
        float(rooms[:, 2].min() - 0.1),
        float(rooms[:, 1].max() + 0.1),
        float(rooms[:, 3].max() + 0.1),
    )
    info = dict(extent=ext, n_rooms=int(n_rooms), stations=st)
    if renderer is not None:
        info["sensor"] = {"kind": "tls", "calibration": renderer.calibration()}
    return out, info


_FACE_NORMAL = np.array(
    [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], np.float64
)
_FACE_MAT = np.array(
    [material_id(n) for n in ("floor_wood", "ceiling") + ("wall_paint",) * 4], np.int64
)
_FLOOR_MAT = np.array([material_id("floor_wood"), material_id("floor_tile")], np.int64)
# furniture material of each _FURN_RGB colour: dark wood, white laminate, dark plastic,
# light wood, blue fabric
_FURN_MAT = np.array(
    [material_id(n) for n in ("wood", "laminate", "plastic", "wood", "fabric")], np.int64
)


def _attributes(out, pos, renderer, room, d, t, face, furn, furn_col, floor_col) -> None:
    """Materials, normals and the station's attributes of one room's points."""
    m = len(t)
    ray = (d * t).T.astype(np.float64)
    normal = _FACE_NORMAL[face]
    normal[furn] = -d.T[furn]  # furniture faces turned to the scanner
    mat = np.where(face == 0, _FLOOR_MAT[floor_col], _FACE_MAT[face])
    mat = np.where(furn, _FURN_MAT[furn_col], mat)
    base = np.where(
        (face == 0)[:, None], _FLOOR_RGB[floor_col].astype(np.float64),
        np.where((face == 1)[:, None], 240.0, np.array([225.0, 220.0, 210.0])),
    )  # fmt: skip
    base = np.where(furn[:, None], _FURN_RGB[furn_col], base)
    src = np.full(m, room + 1, np.int64)
    inten, col, nir = renderer.render(mat, normal, ray, src, base_rgb=base)
    ones = np.ones(m, np.int64)
    out.put_attributes(pos, mat, inten, col, nir, ones, ones, src)
