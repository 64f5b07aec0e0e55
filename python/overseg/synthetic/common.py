"""What the synthetic scenes share: object kinds, the object table, terrain, the cell index,
shared palettes and the preallocated output arrays.

Internal to :mod:`overseg.synthetic`; the names are public so that the scene modules
(:mod:`.urban`, :mod:`.street`, :mod:`.indoor`) can share them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

__all__ = [
    "BUILDING",
    "TREE",
    "BUSH",
    "CAR",
    "POLE",
    "KIND_CLASS",
    "NP",
    "NEG",
    "INF32",
    "CHUNK",
    "GROUND_RGB",
    "TREE_RGB",
    "CAR_RGB",
    "ROOF_RGB",
    "FACADE_RGB",
    "ObjectTable",
    "params",
    "hit_objects",
    "Terrain",
    "CellIndex",
    "Output",
]

#: object kinds of the object tables (urban and street scenes)
BUILDING, TREE, BUSH, CAR, POLE = 0, 1, 2, 3, 4
KIND_CLASS = np.array([1, 2, 3, 4, 5], dtype=np.int64)
NP = 16  # parameter columns per object
NEG = -np.inf

CHUNK = 1 << 21  # points per processing chunk
INF32 = np.float32(np.inf)

# palettes shared by the urban and street scenes (RGB 0-255)
GROUND_RGB = np.array([[70, 70, 75], [165, 160, 150], [150, 140, 125], [85, 125, 55]], np.float32)
ROOF_RGB = np.array([[160, 65, 50], [95, 95, 100], [60, 60, 66], [175, 165, 150]], np.float32)
FACADE_RGB = np.array(
    [[215, 205, 185], [180, 120, 90], [150, 150, 155], [230, 225, 215]], np.float32
)
TREE_RGB = np.array([[45, 95, 40], [70, 120, 45], [35, 80, 45], [90, 130, 60]], np.float32)
CAR_RGB = np.array(
    [[200, 200, 205], [30, 30, 35], [150, 20, 25], [30, 60, 140], [120, 120, 125], [230, 230, 230]],
    np.float32,
)


class ObjectTable:
    """Struct-of-arrays object table: kind (n,), params (n, NP), bbox (n, 4) x0 x1 y0 y1."""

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
            return np.zeros(0, np.int64), np.zeros((0, NP)), np.zeros((0, 4))
        return np.concatenate(self._kind), np.concatenate(self._par), np.concatenate(self._box)


def params(n: int, **cols: Any) -> np.ndarray:
    """(n, NP) parameter matrix from named columns c0..c15."""
    p = np.zeros((n, NP))
    for k, v in cols.items():
        p[:, int(k[1:])] = v
    return p


def hit_objects(
    obj: np.ndarray, kind: np.ndarray, P: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per point of the object ids ``obj`` (-1: ground) of an object table (``kind``, params
    ``P``): whether it hit an object, the object id (0 for ground), the object's kind (-1 for
    ground) and colour index (parameter column 13; 0 for ground)."""
    has = obj >= 0
    o = np.maximum(obj, 0)
    kd = np.where(has, kind[o] if len(kind) else -1, -1)
    ci = np.where(has, P[o, 13], 0).astype(np.int64) if len(P) else np.zeros(len(obj), np.int64)
    return has, o, kd, ci


class Terrain:
    """Smooth terrain: a sum of a few random plane waves (cheap, smooth, deterministic)."""

    def __init__(self, rng: np.random.Generator, amplitude: float = 1.5) -> None:
        long_wl = rng.uniform(150.0, 600.0, 4)
        short_wl = rng.uniform(18.0, 40.0, 2)
        wl = np.concatenate([long_wl, short_wl])
        ang = rng.uniform(0, 2 * np.pi, len(wl))
        self.kx = 2 * np.pi / wl * np.cos(ang)
        self.ky = 2 * np.pi / wl * np.sin(ang)
        self.amp = np.concatenate(
            [rng.uniform(0.3, 1.0, 4) * amplitude / 2, rng.uniform(0.03, 0.1, 2)]
        )
        self.phase = rng.uniform(0, 2 * np.pi, len(wl))

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        dt = np.float32 if x.dtype == np.float32 else np.float64
        z = np.zeros(np.shape(x), dt)
        for a, kx, ky, ph in zip(self.amp, self.kx, self.ky, self.phase):
            z += float(a) * np.sin(float(kx) * x + float(ky) * y + float(ph))
        return z


class CellIndex:
    """Uniform 2-D grid over object bounding boxes, CSR lists of candidate objects per cell."""

    def __init__(
        self, box: np.ndarray, x0: float, y0: float, w: float, h: float, cell: float
    ) -> None:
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

    def candidates(
        self, cells: np.ndarray, kind: np.ndarray
    ) -> Iterator[tuple[np.ndarray, np.ndarray, int]]:
        """The candidate objects of queries in ``cells`` (one cell per query), as
        ``(rows, obj, kk)``: the queries ``rows`` and, one per row, an object ``obj`` of kind
        ``kk`` listed in its cell; the k-th listed object of every cell in round k, each round
        kind by kind."""
        start = self.start[cells]
        count = self.start[cells + 1] - start
        for k in range(self.max_count):
            rows = np.flatnonzero(count > k)
            if len(rows) == 0:
                break
            obj = self.objs[start[rows] + k]
            kd = kind[obj]
            for kk in np.unique(kd):
                m = kd == kk
                yield rows[m], obj[m], kk


class Output:
    """Preallocated output arrays filled chunk by chunk."""

    def __init__(self, n: int, rgb: bool) -> None:
        self.xyz = np.empty((n, 3), np.float64)
        self.labels = np.empty(n, np.int64)
        self.instance = np.empty(n, np.int32)
        self.intensity = np.empty(n, np.uint16)
        self.rgb = np.empty((n, 3), np.uint16) if rgb else None
        self.n = n
        self.attributes = False

    def enable_attributes(self, nir: bool) -> None:
        """Also hold the material-dependent attributes (``generate_scene(attributes=True)``)."""
        n = self.n
        self.attributes = True
        self.material = np.zeros(n, np.uint8)
        self.return_number = np.ones(n, np.uint8)
        self.number_of_returns = np.ones(n, np.uint8)
        self.point_source_id = np.ones(n, np.uint16)
        self.nir = np.empty(n, np.uint16) if nir else None

    def put_attributes(self, pos, mat, inten, col, nir, rn, nr, src):
        """Material, returns, sensor id, and intensity / colour / NIR replacing the plain ones."""
        m = len(mat)
        sl = slice(pos, pos + m)
        self.material[sl] = mat
        self.return_number[sl] = rn
        self.number_of_returns[sl] = nr
        self.point_source_id[sl] = src
        self.intensity[sl] = (np.clip(inten, 0, 1) * 65535).astype(np.uint16)
        if self.rgb is not None and col is not None:
            self.rgb[sl] = (np.clip(col, 0, 255) * 256).astype(np.uint16)
        if self.nir is not None and nir is not None:
            self.nir[sl] = (np.clip(nir, 0, 1) * 65535).astype(np.uint16)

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
