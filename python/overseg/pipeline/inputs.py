"""Validation of :func:`overseg.segment`'s point and feature inputs (done once per run), and
:func:`attribute_columns`, the one rule that turns a scan's attributes into the columns
``segment()`` and the CLI (``overseg segment --features``) segment with."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..attributes import AttributeColumns, parse_spec, point_attributes
from ..errors import InputError
from ..validation import as_array, as_float_matrix, describe

__all__ = ["split_points", "as_features", "is_level_list", "is_cloud", "attribute_columns"]


def is_cloud(points: Any) -> bool:
    """A :class:`~overseg.io.PointCloud` (or anything with ``xyz`` and ``attributes``)."""
    return hasattr(points, "xyz") and hasattr(points, "attributes")


def attribute_columns(points: Any, spec: Any) -> AttributeColumns | None:
    """The attribute columns that ``segment(points, attributes=spec)`` segments with.

    The one rule of the API and the CLI (``overseg segment --features``, which calls this
    on the file's PointCloud): for a PointCloud,
    :func:`overseg.attributes.point_attributes` of its fields (``"auto"``: intensity, red,
    green, blue, nir, then the return columns, each that the scan has and that varies;
    a list: those fields, in that order; each robustly normalised per scan, intensity per
    flight line when ``point_source_id`` has several values; an absent field is absent,
    never zero-filled; a named field the scan lacks, NaN or inf values or a field of the
    wrong length raise :class:`~overseg.errors.InputError`). An array or tensor has no
    named fields: geometry only with ``"auto"`` / ``"none"`` (None returned), InputError
    for a list of names. Returns the columns (``.features`` is None when the scan has none
    of the fields), or None for ``"none"`` and for arrays.
    """
    mode, names = parse_spec(spec)
    if not is_cloud(points):
        if mode == "list" and names:
            raise InputError(
                f"attributes: {', '.join(map(repr, names))} named, but the points are an array "
                "without named fields; pass a PointCloud (overseg.load(path)) or the values as "
                "features="
            )
        return None
    if mode == "none":
        return None
    return point_attributes(points, spec)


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
