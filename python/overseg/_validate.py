"""Input checks shared by ops.py and the pipelines (no native code here).

Every helper takes the argument's ``name`` so that errors say which argument is wrong,
what was expected and what was given.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "as_array",
    "as_points",
    "as_index_array",
    "as_edges",
    "as_float_matrix",
    "check_threads",
    "check_positive",
    "check_length",
    "describe",
]


def describe(x: Any) -> str:
    """A short description of an argument for error messages."""
    if isinstance(x, np.ndarray):
        return f"array of shape {x.shape} and dtype {x.dtype}"
    shape = getattr(x, "shape", None)
    dtype = getattr(x, "dtype", None)
    if shape is not None and dtype is not None:
        return f"{type(x).__name__} of shape {tuple(shape)} and dtype {dtype}"
    return f"{type(x).__name__}"


def as_array(x: Any, name: str) -> np.ndarray:
    """numpy array view of a numpy array, torch tensor or array-like (no copy when possible)."""
    if isinstance(x, np.ndarray):
        return x
    mod = type(x).__module__
    if mod.startswith("torch"):
        return x.detach().cpu().numpy()
    if x is None:
        raise InputError(f"{name}: expected an array, got None")
    try:
        arr = np.asarray(x)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{name}: expected an array, got {describe(x)} ({exc})") from None
    if arr.dtype == object:
        raise InputError(f"{name}: expected a numeric array, got {describe(x)} with dtype object")
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if arr.size and not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)) if arr.ndim else []
        first = int(bad[0]) if len(bad) else 0
        raise InputError(
            f"{name}: expected finite values, found NaN or inf in {len(bad)} row(s) (first at row {first})"
        )


def as_float_matrix(
    x: Any,
    name: str,
    *,
    cols: int | None = None,
    dtypes: tuple[type, ...] = (np.float32, np.float64),
    finite: bool = True,
    default_dtype: type = np.float64,
) -> np.ndarray:
    """C-contiguous 2-D float array with ``cols`` columns (any when None).

    float32/float64 keep their dtype; integer input is converted to ``default_dtype``.
    """
    arr = as_array(x, name)
    if arr.ndim != 2 or (cols is not None and arr.shape[1] != cols):
        want = f"(N, {cols})" if cols is not None else "(N, C)"
        raise InputError(f"{name}: expected shape {want}, got {describe(arr)}")
    if arr.dtype.type not in dtypes:
        if np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating) or arr.dtype == bool:
            arr = arr.astype(default_dtype)
        else:
            allowed = "/".join(np.dtype(d).name for d in dtypes)
            raise InputError(f"{name}: expected a {allowed} array, got {describe(arr)}")
    arr = np.ascontiguousarray(arr)
    if finite:
        _check_finite(arr, name)
    return arr


def as_points(x: Any, name: str = "xyz", *, finite: bool = True) -> np.ndarray:
    """(N, 3) C-contiguous float32 or float64 array of coordinates, finite."""
    return as_float_matrix(x, name, cols=3, finite=finite)


def as_index_array(
    x: Any,
    name: str,
    *,
    length: int | None = None,
    ndim: int = 1,
    low: int | None = None,
    high: int | None = None,
    dtype: type = np.int64,
) -> np.ndarray:
    """C-contiguous integer array (converted to ``dtype``), with optional length and range checks.

    ``low``/``high`` bound the values: low <= v < high.
    """
    arr = as_array(x, name)
    if arr.ndim != ndim:
        raise InputError(f"{name}: expected a {ndim}-D integer array, got {describe(arr)}")
    if not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool):
        if np.issubdtype(arr.dtype, np.floating) and arr.size and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            pass
        elif arr.size == 0 and np.issubdtype(arr.dtype, np.floating):
            pass
        else:
            raise InputError(f"{name}: expected an integer array, got {describe(arr)}")
    if length is not None and arr.shape[0] != length:
        raise InputError(f"{name}: expected length {length} (one per point/node), got {arr.shape[0]}")
    if arr.size:
        if low is not None:
            mn = arr.min()
            if mn < low:
                raise InputError(f"{name}: values must be >= {low}, found {int(mn)}")
        if high is not None:
            mx = arr.max()
            if mx >= high:
                raise InputError(f"{name}: values must be < {high}, found {int(mx)}")
    return np.ascontiguousarray(arr, dtype=dtype)


def as_edges(x: Any, name: str = "edges", *, n_nodes: int) -> np.ndarray:
    """(E, 2) C-contiguous int64 array of node ids in [0, n_nodes)."""
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 2:
        if arr.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        raise InputError(f"{name}: expected shape (E, 2), got {describe(arr)}")
    return as_index_array(arr, name, ndim=2, low=0, high=n_nodes)


def check_threads(threads: Any) -> int:
    """Validate the ``threads`` argument (0 = all cores)."""
    if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 0:
        raise InputError(f"threads: expected an integer >= 0 (0 = all cores), got {threads!r}")
    return int(threads)


def check_positive(value: Any, name: str, *, integer: bool = False, allow_inf: bool = False) -> float:
    """A positive finite number (or +inf when allowed)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    v = float(value)
    if not (v > 0) or (not allow_inf and not np.isfinite(v)):
        raise InputError(f"{name}: expected a positive{' finite' if not allow_inf else ''} number, got {value!r}")
    if integer:
        if not isinstance(value, numbers.Integral):
            raise InputError(f"{name}: expected a positive integer, got {value!r}")
        return int(value)
    return v


def check_length(arr: np.ndarray, n: int, name: str, what: str = "points") -> None:
    if len(arr) != n:
        raise InputError(f"{name}: expected one value per {what[:-1] if what.endswith('s') else what} ({n}), got {len(arr)}")
