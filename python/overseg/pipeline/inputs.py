"""Validation of :func:`overseg.segment`'s point and feature inputs (done once per run)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import as_array, as_float_matrix, describe

__all__ = ["split_points", "as_features", "is_level_list"]


def split_points(points: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """(N,3) coordinates and (N,C) extra columns (or None) from an array, tensor or PointCloud."""
    if hasattr(points, "xyz") and hasattr(points, "attributes"):
        return split_points(points.xyz)[0], None
    arr = as_array(points, "points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3) or (N, 3 + C), got {describe(arr)}")
    arr = as_float_matrix(arr, "points")
    if arr.shape[1] == 3:
        return arr, None
    return np.ascontiguousarray(arr[:, :3]), np.ascontiguousarray(arr[:, 3:])


def as_features(features: Any, n: int) -> np.ndarray | None:
    """(N, C) float features (a 1-D array is one column), or None."""
    if features is None:
        return None
    arr = as_array(features, "features")
    if arr.ndim == 1:
        arr = arr[:, None]
    arr = as_float_matrix(arr, "features")
    if len(arr) != n:
        raise InputError(f"features: expected one row per point ({n}), got {describe(arr)}")
    return arr


def is_level_list(value: Any) -> bool:
    """A list/tuple/array of per-level values (several nested levels)."""
    return isinstance(value, (list, tuple, np.ndarray))
