"""Input checks shared by overseg.ops and the pipelines (no native code here).

Every helper takes the argument's ``name`` so that errors say which argument is wrong,
what was expected and what was given.

dtype rules of coordinate, feature and value arrays (:func:`as_float_matrix`):

* float32 and float64 are used as given (no copy when C-contiguous);
* float16 becomes float32 (exact); longer floats (float128) become float64;
* integers (any width, signed or unsigned) become float64, exactly: values beyond
  +-2**53, which float64 cannot hold exactly, raise :class:`InputError`;
* bool, complex, object, string and datetime arrays raise :class:`InputError` (convert a
  mask explicitly, e.g. ``mask.astype(np.float32)``, if a 0/1 column is really meant).
* arrays in the other byte order (big-endian ``>f4``, ``>f8``, ``>i8`` ... on a
  little-endian machine, as read from some files) are converted to native order first
  (:func:`as_array`, a copy with the same values), then follow these rules.

``threads`` (:func:`check_threads`): 0 means all cores; a request above the usable core
count (:func:`usable_cores`) is capped at it with a ``UserWarning`` (oversubscribed
kernels only slow down; the results are the same for any thread count).

Scalar arguments (one rule each, used by config, ops, the pipeline, tiles and the CLI):

* counts (:func:`check_count`): Python or numpy integers only; ``bool`` and floats are
  refused, also integral ones (``3.0``): a count that arrives as a float was computed
  somewhere and silently truncating it hides that. ``None`` only where the caller allows it;
* positive numbers (:func:`check_positive`), numbers >= 0 (:func:`check_nonnegative`) and
  finite numbers (:func:`check_number`): any real (Python or numpy, integers included),
  never ``bool``, finite unless the caller allows +inf;
* scheduler addresses (:func:`check_scheduler_address`): ``[scheme://]HOST:PORT[/path]``
  with scheme tcp, tls, ucx, ws or wss, HOST a name, an IPv4 address or a bracketed IPv6
  address, PORT 1..65535; or ``inproc://ID``.
"""

from __future__ import annotations

import numbers
import os
import re
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import InputError, ResultCountWarning

__all__ = [
    "as_array",
    "native_byte_order",
    "as_points",
    "as_index_array",
    "as_edges",
    "as_float_matrix",
    "check_threads",
    "usable_cores",
    "check_count",
    "check_positive",
    "check_nonnegative",
    "check_number",
    "check_scheduler_address",
    "SCHEDULER_WORDS",
    "check_length",
    "as_weights",
    "count_tolerance",
    "result_count_note",
    "warn_result_count",
    "describe",
    "as_path",
    "check_mapping",
    "as_list",
    "check_records",
    "as_float_array",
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


def native_byte_order(arr: np.ndarray) -> np.ndarray:
    """``arr`` itself when its dtype is in the machine's byte order, else a copy in native
    order with the same values (``>f4`` -> ``float32``, ``>i8`` -> ``int64`` on a
    little-endian machine); the native kernels read native order only."""
    if not isinstance(arr, np.ndarray):
        raise InputError(f"arr: expected a numpy array, got {describe(arr)}")
    if arr.dtype.isnative:
        return arr
    return arr.astype(arr.dtype.newbyteorder("="))


def as_array(x: Any, name: str) -> np.ndarray:
    """numpy array view of a numpy array, torch tensor or array-like (no copy when possible),
    in native byte order (:func:`native_byte_order`)."""
    if isinstance(x, np.ndarray):
        return native_byte_order(x)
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
    return native_byte_order(arr)


def _check_finite(arr: np.ndarray, name: str) -> None:
    if arr.size and not np.isfinite(arr).all():
        rows_ok = np.isfinite(arr.reshape(len(arr), -1)).all(axis=1) if arr.ndim else None
        bad = np.flatnonzero(~rows_ok) if arr.ndim else []
        first = int(bad[0]) if len(bad) else 0
        raise InputError(
            f"{name}: expected finite values, found NaN or inf in {len(bad)} row(s) "
            f"(first at row {first})"
        )


_EXACT_INT = 2**53  # float64 holds every integer of magnitude <= 2**53 exactly


def _to_float(
    arr: np.ndarray, name: str, dtypes: tuple[type, ...], default_dtype: type
) -> np.ndarray:
    """``arr`` converted by the dtype rules of the module docstring."""
    kind = arr.dtype.kind
    if kind == "f":
        if arr.dtype.itemsize < 4:
            return arr.astype(np.float32 if np.float32 in dtypes else default_dtype)
        return arr.astype(np.float64 if np.float64 in dtypes else default_dtype)
    if kind in "iu":
        if arr.dtype.itemsize == 8 and arr.size:
            lo, hi = int(arr.min()), int(arr.max())
            if lo < -_EXACT_INT or hi > _EXACT_INT:
                raise InputError(
                    f"{name}: integer values beyond +-2**53 cannot be converted to float64 exactly "
                    f"(range [{lo}, {hi}]); convert them to float yourself if the rounding "
                    "is acceptable"
                )
        return arr.astype(default_dtype)
    allowed = "/".join(np.dtype(d).name for d in dtypes)
    if kind == "b":
        raise InputError(
            f"{name}: expected a {allowed} (or integer) array, got {describe(arr)}; "
            "booleans are not accepted as numbers (convert explicitly, e.g. .astype(np.float32))"
        )
    raise InputError(f"{name}: expected a {allowed} (or integer) array, got {describe(arr)}")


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

    ``dtypes`` are kept; other dtypes follow the rules of the module docstring (integers
    -> ``default_dtype``, float16 -> float32, bool/complex/object -> InputError).
    """
    arr = as_array(x, name)
    if arr.ndim != 2 or (cols is not None and arr.shape[1] != cols):
        want = f"(N, {cols})" if cols is not None else "(N, C)"
        raise InputError(f"{name}: expected shape {want}, got {describe(arr)}")
    if arr.dtype.type not in dtypes:
        arr = _to_float(arr, name, dtypes, default_dtype)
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
    cols: int | None = None,
) -> np.ndarray:
    """C-contiguous integer array (converted to ``dtype``), with optional length, column
    count (``cols``, 2-D arrays) and range checks.

    ``low``/``high`` bound the values: low <= v < high.
    """
    arr = as_array(x, name)
    if arr.ndim != ndim or (cols is not None and arr.shape[1] != cols):
        want = f"shape (N, {cols})" if cols is not None else f"a {ndim}-D integer array"
        raise InputError(f"{name}: expected {want}, got {describe(arr)}")
    if not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool):
        floating = np.issubdtype(arr.dtype, np.floating)
        if floating and arr.size and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            pass
        elif arr.size == 0 and np.issubdtype(arr.dtype, np.floating):
            pass
        else:
            raise InputError(f"{name}: expected an integer array, got {describe(arr)}")
    if length is not None and arr.shape[0] != length:
        raise InputError(
            f"{name}: expected length {length} (one per point/node), got {arr.shape[0]}"
        )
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
    n_nodes = check_count(n_nodes, "n_nodes", minimum=0)
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 2:
        if arr.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        raise InputError(f"{name}: expected shape (E, 2), got {describe(arr)}")
    return as_index_array(arr, name, ndim=2, low=0, high=n_nodes)


def usable_cores() -> int:
    """The thread cap of :func:`check_threads`: the cores this process may run on (its CPU
    affinity where the OS reports it), or ``OVERSEG_MAX_THREADS`` when that is set to a
    positive integer (for hosts whose affinity under-reports, and for tests that exercise
    more threads than the machine has)."""
    env = os.environ.get("OVERSEG_MAX_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_threads(threads: Any, name: str = "threads") -> int:
    """Validate a thread count (0 = all cores); above the usable core count it is capped at
    that count with a ``UserWarning``."""
    if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 0:
        raise InputError(f"{name}: expected an integer >= 0 (0 = all cores), got {threads!r}")
    threads = int(threads)
    cores = usable_cores()
    if threads > cores:
        warnings.warn(
            f"{name}={threads} exceeds the {cores} usable cores; using {cores} "
            "(more threads than cores only slow the kernels down)",
            UserWarning,
            stacklevel=3,
        )
        threads = cores
    return threads


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_count(
    value: Any,
    name: str,
    *,
    minimum: int = 1,
    maximum: int | None = None,
    allow_none: bool = False,
) -> int | None:
    """A count: a Python or numpy integer >= ``minimum`` (and <= ``maximum`` when given),
    returned as ``int``; ``None`` passes through when ``allow_none``.

    ``bool`` and floats are refused, integral ones (``3.0``) too (module docstring).
    """
    if value is None and allow_none:
        return None
    ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if ok:
        ok = value >= minimum and (maximum is None or value <= maximum)
    if not ok:
        if maximum is not None:
            want = f"an integer in [{minimum}, {maximum}]"
        elif minimum == 1:
            want = "a positive integer"
        else:
            want = f"an integer >= {minimum}"
        none = " or None" if allow_none else ""
        raise InputError(f"{name}: expected {want}{none}, got {value!r}")
    return int(value)


def check_positive(
    value: Any, name: str, *, integer: bool = False, allow_inf: bool = False
) -> float:
    """A positive finite number (or +inf when allowed), as ``float``; with ``integer`` a
    positive count (:func:`check_count`), as ``int``."""
    if integer:
        return check_count(value, name)
    if not _is_real(value):
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    v = float(value)
    if not (v > 0) or (not allow_inf and not np.isfinite(v)):
        finite = "" if allow_inf else " finite"
        raise InputError(f"{name}: expected a positive{finite} number, got {value!r}")
    return v


def check_nonnegative(value: Any, name: str, *, allow_inf: bool = False) -> float:
    """A finite number >= 0 (or +inf when allowed), as ``float``."""
    if not _is_real(value) or not (float(value) >= 0) or (
        not allow_inf and not np.isfinite(float(value))
    ):
        what = "a number >= 0 (inf allowed)" if allow_inf else "a finite number >= 0"
        raise InputError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def check_number(value: Any, name: str) -> float:
    """A finite number, as ``float``."""
    if not _is_real(value) or not np.isfinite(float(value)):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


#: the scheduler words every ``scheduler=`` / ``--scheduler`` accepts besides an address
SCHEDULER_WORDS = ("serial", "processes", "dask")

_SCHEDULER_ADDRESS = re.compile(
    r"(?:(?:tcp|tls|ucx|ws|wss)://)?"
    r"(?:[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\])"
    r":(?P<port>[0-9]{1,5})(?:/\S*)?"
    r"|inproc://\S+"
)


def check_scheduler_address(value: Any, name: str = "scheduler", *, words: tuple = ()) -> str:
    """A Dask scheduler address (module docstring), or one of ``words`` (e.g.
    :data:`SCHEDULER_WORDS`), stripped of surrounding blanks. Checks the form only: nothing
    is contacted."""
    s = value.strip() if isinstance(value, str) else None
    if s is not None and s in words:
        return s
    m = _SCHEDULER_ADDRESS.fullmatch(s) if s is not None else None
    if m is None or (m.group("port") is not None and not 1 <= int(m.group("port")) <= 65535):
        choices = "".join(f"{w!r}, " for w in words[:-1]) + (f"{words[-1]!r} or " if words else "")
        raise InputError(
            f"{name}: expected {choices}a Dask scheduler address like 'tcp://HOST:8786', "
            f"got {value!r}"
        )
    return s


def check_length(arr: np.ndarray, n: int, name: str, what: str = "points") -> None:
    """Raise InputError unless ``arr`` holds one value per point (``n`` of them)."""
    n = check_count(n, "n", minimum=0)
    if not hasattr(arr, "__len__") or isinstance(arr, (str, bytes, Mapping)):
        raise InputError(f"{name}: expected an array of one value per {what}, got {describe(arr)}")
    if len(arr) != n:
        one = what[:-1] if what.endswith("s") else what
        raise InputError(f"{name}: expected one value per {one} ({n}), got {len(arr)}")


def as_weights(x: Any, name: str, n: int, what: str, *, positive: bool) -> np.ndarray:
    """``x`` as (n,) float64 weights, one per ``what`` (``"node"``, ``"edge"``), finite and
    each > 0 (``positive``) or >= 0; :class:`InputError` otherwise."""
    n = check_count(n, "n", minimum=0)
    arr = as_array(x, name)
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{name}: expected numeric weights (one per {what}), got {describe(arr)}")
    w = np.ascontiguousarray(arr, dtype=np.float64)
    if w.shape != (n,):
        raise InputError(f"{name}: expected shape ({n},) (one per {what}), got {describe(arr)}")
    if n and not (np.isfinite(w).all() and ((w > 0) if positive else (w >= 0)).all()):
        raise InputError(f"{name}: expected finite values {'>' if positive else '>='} 0")
    return w


def count_tolerance(asked: int) -> int:
    """Largest accepted ``|returned - asked|`` superpoint count: 10 % of ``asked``, at least 1."""
    check_count(asked, "asked", minimum=0)
    return max(1, int(0.1 * asked))


def result_count_note(
    asked: int | None,
    got: int,
    *,
    n_points: int,
    n_voxels: int | None = None,
    voxel_size: float | None = None,
    regularization: float | None = None,
    who: str = "overseg.segment",
) -> str | None:
    """Why ``got`` superpoints are not the ``asked`` ones (None when within the tolerance or
    when nothing was asked)."""
    asked = check_count(asked, "asked", minimum=0, allow_none=True)
    check_count(got, "got", minimum=0)
    check_count(n_points, "n_points", minimum=0)
    check_count(n_voxels, "n_voxels", minimum=0, allow_none=True)
    if asked is None:
        return None
    if regularization is not None:
        return (
            f"{who}: n_superpoints={asked} is ignored because regularization={regularization:g} "
            "fixes the clustering (the count follows from it; pass one of the two)"
        )
    if abs(got - asked) <= count_tolerance(asked):
        return None
    head = f"{who}: asked for {asked} superpoints, returned {got}"
    if n_points == 0:
        return f"{head}: the cloud is empty"
    vs = f"voxel_size={voxel_size:g}" if voxel_size is not None else "this voxel size"
    if n_voxels is not None and n_voxels <= 1:
        return (
            f"{head}: the cloud lies inside one voxel at {vs} (its extent is tiny); "
            "use a smaller voxel_size"
        )
    if n_voxels is not None and asked > n_voxels:
        return (
            f"{head}: {asked} exceeds the {n_voxels} voxels at {vs} "
            "(a superpoint holds at least one voxel); "
            "use a smaller voxel_size for more"
        )
    return (
        f"{head}: outside the +-10 % tolerance of the clustering "
        "(disconnected parts or very uneven density)"
    )


def warn_result_count(note: str | None, stacklevel: int = 3) -> None:
    """Issue ``note`` (from :func:`result_count_note`) as a :class:`ResultCountWarning`."""
    if note is not None and not isinstance(note, str):
        raise InputError(f"note: expected a str or None (result_count_note), got {describe(note)}")
    stacklevel = check_count(stacklevel, "stacklevel")
    if note:
        warnings.warn(note, ResultCountWarning, stacklevel=stacklevel)


def as_path(x: Any, name: str, what: str = "a file or folder name (str or os.PathLike)") -> Any:
    """``x`` itself when it is a non-empty file name (``str`` or ``os.PathLike``);
    :class:`InputError` naming the argument and ``what`` it should be otherwise (checks the
    type only: nothing is opened)."""
    if isinstance(x, os.PathLike) or (isinstance(x, str) and x):
        return x
    got = repr(x) if isinstance(x, (str, bytes)) else describe(x)
    raise InputError(f"{name}: expected {what}, got {got}")


def check_mapping(x: Any, name: str, keys: tuple[str, ...] = (), what: str = "a dict") -> Mapping:
    """``x`` when it is a mapping holding every key of ``keys``; :class:`InputError` naming
    the argument and ``what`` it should be (``"a result of evaluate()"``) otherwise."""
    if not isinstance(x, Mapping):
        raise InputError(f"{name}: expected {what}, got {describe(x)}")
    missing = [k for k in keys if k not in x]
    if missing:
        raise InputError(f"{name}: expected {what}, missing the key(s) {missing}")
    return x


def as_list(x: Any, name: str, what: str = "a list") -> list:
    """``x`` as a list: a list, tuple or other sequence (not a string or a mapping), an
    array's rows, or an iterator's items; :class:`InputError` naming the argument otherwise."""
    if isinstance(x, (str, bytes, Mapping)) or x is None:
        raise InputError(f"{name}: expected {what}, got {describe(x)}")
    if isinstance(x, np.ndarray) and x.ndim == 0:
        raise InputError(f"{name}: expected {what}, got {describe(x)}")
    try:
        return list(x)
    except TypeError:
        raise InputError(f"{name}: expected {what}, got {describe(x)}") from None


def check_records(
    x: Any, name: str, keys: tuple[str, ...] = (), what: str = "a list of dicts"
) -> list:
    """``x`` as a list of mappings (:func:`as_list`), each holding every key of ``keys``
    (:func:`check_mapping`, the row named ``name[i]``)."""
    rows = as_list(x, name, what)
    for i, r in enumerate(rows):
        check_mapping(r, f"{name}[{i}]", keys, f"a dict with the keys {list(keys)}")
    return rows


def as_float_array(x: Any, name: str, *, ndims: tuple[int, ...] = (1, 2)) -> np.ndarray:
    """``x`` as a float64 array of one of ``ndims`` dimensions (values per point, or columns
    of them): any numeric dtype (bool included, as 0/1) converted as ``np.asarray(x,
    np.float64)`` does; strings, objects and complex numbers raise :class:`InputError`. No
    copy of a float64 array; no finiteness pass (the caller decides)."""
    arr = as_array(x, name)
    if arr.ndim not in ndims or arr.dtype.kind not in "biuf":
        shapes = " or ".join(["(N,)", "(N, C)", "(N, C, D)"][d - 1] for d in ndims)
        raise InputError(f"{name}: expected a numeric array of shape {shapes}, got {describe(arr)}")
    return np.asarray(arr, np.float64)
