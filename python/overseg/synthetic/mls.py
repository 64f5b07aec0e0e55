"""The mobile-mapping sensor of the street scene (``attributes=True``): two scanner heads,
materials, normals and return numbers of every point.

The profile scanner is modelled as two heads, one per side of the vehicle (rays towards -y:
``point_source_id`` 1, towards +y: 2), each with its own intensity calibration. Materials:
asphalt road, concrete sidewalk and curb, facade plaster (the facade palette), window glass,
car paint (reflectance follows the paint's brightness), metal poles, leaves and bark of
street trees, hedge for front-yard bushes. The range falloff is 1 at 10 m.

Returns: vegetation gives 1-3 returns (any of them); a recessed return behind window glass
is the second of two; a ray next to a depth step of more than 0.5 m in its profile is the
first of two (the step's near side) or the second (its far side); everything else is single.
"""

from __future__ import annotations

import numpy as np

from .common import (
    BUILDING,
    BUSH,
    CAR,
    CAR_RGB,
    FACADE_RGB,
    GROUND_RGB,
    POLE,
    TREE,
    TREE_RGB,
    hit_objects,
)  # fmt: skip
from .materials import Renderer, Surfaces, material_id, material_rgb

__all__ = ["MlsSensor", "depth_steps"]

_M = {
    n: material_id(n)
    for n in ("asphalt", "concrete", "facade", "glass", "car_paint", "metal", "leaves", "bark",
              "hedge")
}  # fmt: skip
_STEP = 0.5  # a depth step (m) between neighbouring rays that splits a beam


def depth_steps(t: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per ray of (R, A) profiles: whether a neighbouring ray (same profile) returned from
    more than 0.5 m nearer (``behind``: this ray is the far side of a step) or farther
    (``front``)."""
    tk = np.where(keep, t, np.inf)
    behind = np.zeros(t.shape, bool)
    front = np.zeros(t.shape, bool)
    for a, b in ((slice(1, None), slice(None, -1)), (slice(None, -1), slice(1, None))):
        here, nb = tk[:, a], tk[:, b]
        fin = np.isfinite(here) & np.isfinite(nb)
        behind[:, a] |= fin & (nb < here - _STEP)
        front[:, a] |= fin & (nb > here + _STEP)
    return behind, front


class MlsSensor:
    """The two heads' calibration and the renderer of one street scene (draws from ``rng``)."""

    def __init__(self, rng, kind, P, ang_c, ang_s, rgb, nir):
        self.rng = rng
        self.kind, self.P = kind, P
        self.ang_c, self.ang_s = ang_c.astype(np.float64), ang_s.astype(np.float64)
        self.renderer = Renderer(rng, 2, r_ref=10.0, r0=8.0, sun=True, rgb=rgb, nir=nir)

    def meta(self) -> dict:
        return {"kind": "mls", "heads": 2, "calibration": self.renderer.calibration()}

    def points(self, out, pos, x, y, z, obj, t, win, aidx, behind, front) -> None:
        """Attributes of the points ``pos..pos+m`` of ``out`` (one cast's kept rays)."""
        rng = self.rng
        P = self.P
        m = len(x)
        y = np.asarray(y, np.float64)
        z = np.asarray(z, np.float64)
        has, o, kd, ci = hit_objects(obj, self.kind, P)
        d = np.stack([np.zeros(m), self.ang_c[aidx], self.ang_s[aidx]], 1)
        ray = d * np.asarray(t, np.float64)[:, None]
        surf = Surfaces(m)
        mat, normal = surf.mat, surf.normal
        sy = np.where(y >= 0, 1.0, -1.0)

        g = ~has
        road = np.abs(y) < 5.5
        mat[g] = np.where(road[g], _M["asphalt"], _M["concrete"])
        surf.base[g] = np.where(road[g][:, None], GROUND_RGB[0], GROUND_RGB[1])
        surf.custom[g] = True
        curb = g & (np.abs(np.abs(y) - 5.5) < 0.03)
        normal[curb] = np.stack([np.zeros(curb.sum()), -sy[curb], np.zeros(curb.sum())], 1)

        b = np.flatnonzero(kd == BUILDING)
        if len(b):
            roof = z[b] >= P[o[b], 5] - 0.05
            normal[b[~roof]] = np.stack(
                [np.zeros((~roof).sum()), -sy[b[~roof]], np.zeros((~roof).sum())], 1
            )
            mat[b] = np.where(win[b], _M["glass"], _M["facade"])
            surf.base[b] = np.where(win[b][:, None], material_rgb(mat[b]), FACADE_RGB[ci[b] % 4])
            surf.custom[b] = True
        c = np.flatnonzero(kd == CAR)
        surf.paint_body(c, _M["car_paint"], CAR_RGB, ci)
        normal[c] = -d[c]
        p = np.flatnonzero(kd == POLE)
        if len(p):
            mat[p] = _M["metal"]
            radial = np.stack([x[p] - P[o[p], 0], y[p] - P[o[p], 1], np.zeros(len(p))], 1)
            norm = np.linalg.norm(radial, axis=1, keepdims=True)
            normal[p] = np.where(norm > 1e-6, radial / np.maximum(norm, 1e-9), -d[p])
        tr = np.flatnonzero(kd == TREE)
        bark = np.zeros(m, bool)
        if len(tr):
            bark[tr] = z[tr] < P[o[tr], 5] + P[o[tr], 11]
            mat[tr] = np.where(bark[tr], _M["bark"], _M["leaves"])
            surf.colour(tr[~bark[tr]], TREE_RGB, ci)
            bk = tr[bark[tr]]
            normal[bk] = -d[bk]
        surf.paint(np.flatnonzero(kd == BUSH), _M["hedge"], TREE_RGB, ci)
        veg = np.flatnonzero(((kd == TREE) & ~bark) | (kd == BUSH))
        surf.leaves(rng, veg)

        rn = np.ones(m, np.int64)
        nr = np.ones(m, np.int64)
        nr[front] = 2
        rn[behind], nr[behind] = 2, 2
        w = np.asarray(win, bool)
        rn[w], nr[w] = 2, 2
        if len(veg):
            nr[veg] = np.asarray((1, 2, 3))[rng.choice(3, size=len(veg), p=(0.35, 0.4, 0.25))]
            rn[veg] = 1 + (rng.random(len(veg)) * nr[veg]).astype(np.int64)
        gain = np.where(nr > 1, 0.6 * surf.gain, surf.gain)
        src = np.where(d[:, 1] < 0, 1, 2)
        inten, col, nir = surf.render(self.renderer, ray, src, gain)
        out.put_attributes(pos, mat, inten, col, nir, rn, nr, src)
