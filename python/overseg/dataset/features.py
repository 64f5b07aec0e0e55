"""Per-point input features stored with each sample (and reproducible at inference).

Features are computed on the whole scene, never per block, so that a model trained on the
blocks sees the same values when it runs on a full scan (:func:`point_features` is the one
function both sides call):

- ``intensity``: the scene's intensity divided by its 99th percentile, clipped to [0, 1]
  (0 when the scene has no intensity). Scans from different sensors span 0..2^16 or 0..2^12,
  so a per-scene robust scale is the only comparable one.
- ``height``: height above the local ground (:func:`overseg.spatial.height_above_ground`:
  the lowest point within a ``ground_cell`` metre grid cell and its 8 neighbours), divided
  by 10 m.
- ``r``, ``g``, ``b``: colour in [0, 1] (16-bit or 8-bit LAS colour detected from its maximum);
  0.5 when the scene has no colour.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .. import spatial
from ..errors import InputError
from ..validation import as_points, check_positive

__all__ = ["FEATURE_NAMES", "DEFAULT_FEATURES", "point_features", "height_above_ground"]

FEATURE_NAMES = ("intensity", "height", "r", "g", "b")
DEFAULT_FEATURES = ("intensity", "height")
HEIGHT_SCALE = 10.0


def height_above_ground(xyz, ground_cell: float = 10.0) -> np.ndarray:
    """z minus the lowest z of the ``ground_cell`` grid cells within one cell around a point.

    :func:`overseg.spatial.height_above_ground` with a 3-cell window (float32).
    """
    pts = as_points(xyz, "xyz")
    ground_cell = check_positive(ground_cell, "ground_cell")
    return spatial.height_above_ground(
        pts, cell=float(ground_cell), window=3.0 * float(ground_cell)
    )


def _colour(attributes: Mapping[str, np.ndarray], n: int) -> np.ndarray | None:
    names = [("red", "green", "blue"), ("r", "g", "b")]
    for trio in names:
        if all(k in attributes for k in trio):
            rgb = np.stack(
                [np.asarray(attributes[k], dtype=np.float64).reshape(-1) for k in trio], axis=1
            )
            if len(rgb) != n:
                return None
            top = float(rgb.max()) if len(rgb) else 0.0
            scale = 65535.0 if top > 255 else (255.0 if top > 1.0 else 1.0)
            return np.clip(rgb / scale, 0.0, 1.0)
    if "rgb" in attributes:
        rgb = np.asarray(attributes["rgb"], dtype=np.float64)
        if rgb.ndim == 2 and rgb.shape == (n, 3):
            top = float(rgb.max()) if len(rgb) else 0.0
            scale = 65535.0 if top > 255 else (255.0 if top > 1.0 else 1.0)
            return np.clip(rgb / scale, 0.0, 1.0)
    return None


def point_features(
    xyz,
    attributes: Mapping[str, np.ndarray] | None = None,
    names: Sequence[str] = DEFAULT_FEATURES,
    *,
    ground_cell: float = 10.0,
) -> np.ndarray:
    """(N, len(names)) float32 feature matrix for a scene (see the module docstring).

    Parameters
    ----------
    xyz : (N, 3) coordinates of the whole scene.
    attributes : dict of per-point arrays (``intensity``, ``red``/``green``/``blue``...).
    names : feature names, a subset of :data:`FEATURE_NAMES`, in output column order.
    ground_cell : grid cell (m) of the local ground estimate used by ``height``.
    """
    pts = as_points(xyz, "xyz")
    n = len(pts)
    attributes = dict(attributes or {})
    names = tuple(names)
    bad = [k for k in names if k not in FEATURE_NAMES]
    if bad:
        raise InputError(f"features: expected names from {FEATURE_NAMES}, got unknown {bad}")
    out = np.zeros((n, len(names)), dtype=np.float32)
    rgb = _colour(attributes, n) if any(k in names for k in ("r", "g", "b")) else None
    for c, name in enumerate(names):
        if name == "intensity":
            inten = attributes.get("intensity")
            if inten is not None and len(inten) == n and n:
                v = np.asarray(inten, dtype=np.float64).reshape(-1)
                scale = float(np.percentile(v, 99))
                if scale > 0:
                    out[:, c] = np.clip(v / scale, 0.0, 1.0)
        elif name == "height":
            out[:, c] = height_above_ground(pts, ground_cell) / HEIGHT_SCALE
        else:
            j = "rgb".index(name)
            out[:, c] = rgb[:, j] if rgb is not None else 0.5
    return out
