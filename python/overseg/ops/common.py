"""What every kernel family of :mod:`overseg.ops` shares: the call wrapper that turns a
kernel's ``std::invalid_argument`` into :class:`~overseg.errors.InputError`, the thread count
``threads=0`` resolves to, and the argument checks used by more than one family.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import as_array, as_index_array, describe

__all__ = [
    "call",
    "hardware_threads",
    "index_table",
    "as_grid_coords",
    "as_batch",
    "check_index_dtype",
    "float32_rows",
]


def hardware_threads() -> int:
    """Number of threads ``threads=0`` resolves to."""
    return int(_core.hardware_threads())


def call(fn, *args):
    """Run a kernel, turning its std::invalid_argument (ValueError) into InputError."""
    try:
        return fn(*args)
    except InputError:
        raise
    except (ValueError, IndexError) as exc:
        raise InputError(str(exc)) from None


def index_table(x: Any, name: str, n_rows: int | None, high: int) -> np.ndarray:
    """(N, k) C-contiguous int32 (kept when given as int32) or int64 table in [-1, high)."""
    arr = as_array(x, name)
    if arr.ndim != 2:
        raise InputError(f"{name}: expected shape (N, k), got {describe(arr)}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise InputError(f"{name}: expected one row per point ({n_rows}), got {arr.shape[0]} rows")
    dtype = np.int32 if arr.dtype == np.int32 else np.int64
    return as_index_array(arr, name, ndim=2, low=-1, high=max(high, 0), dtype=dtype)


def as_grid_coords(x: Any, name: str = "grid_coords") -> np.ndarray:
    """(N, 3) C-contiguous int64 grid coordinates (any integer dtype, numpy or torch)."""
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected an integer array of shape (N, 3), got {describe(arr)}")
    return as_index_array(arr, name, ndim=2)


def as_batch(batch: Any, n: int) -> Optional[np.ndarray]:
    if batch is None:
        return None
    return as_index_array(batch, "batch", length=n, low=0)


def check_index_dtype(index_dtype: Any, name: str = "index_dtype") -> bool:
    """True for int32 output, False for int64."""
    try:
        dt = np.dtype(index_dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.int64), np.dtype(np.int32)):
        raise InputError(f"{name}: expected numpy.int64 or numpy.int32, got {index_dtype!r}")
    return dt == np.dtype(np.int32)


def float32_rows(arr: Any) -> bool:
    """Whether ``arr`` is a 2-D float32 array the kernels read (and write) in place as rows:
    contiguous columns and a row stride of whole values of at least one row (columns of a
    wider array qualify; a single row needs contiguous columns only). The bindings' rule
    (``rows_of`` in ``cpp/bindings/arrays.hpp``); anything else is copied or refused."""
    if not (isinstance(arr, np.ndarray) and arr.dtype == np.float32 and arr.ndim == 2):
        return False
    n, c = arr.shape
    columns = n == 0 or c <= 1 or arr.strides[1] == 4
    rows = n <= 1 or (arr.strides[0] % 4 == 0 and arr.strides[0] >= 4 * c)
    return columns and rows
