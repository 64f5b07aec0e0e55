"""NPY and NPZ reading and writing (no pickles; headers checked against the bytes)."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .cloud import PointCloud, find_name, flat_columns
from .crs import crs_of

_NPZ_CRS_WKT, _NPZ_CRS_EPSG = "crs_wkt", "crs_epsg"  # 0-d arrays holding the CRS
_XYZ_KEYS = ("xyz", "points", "coord", "coords", "pos", "positions", "point", "coordinates")


def _check_npy_header(f, p: Path, available: int, member: str = "") -> None:
    """The shape and dtype of an ``.npy`` header against the ``available`` bytes (numpy
    allocates the declared array before reading it, so a corrupt shape must not reach it).
    Leaves ``f`` anywhere."""
    what = f"{p}{':' + member if member else ''}"
    start = f.read(12)
    if len(start) < 10 or start[:6] != b"\x93NUMPY" or start[6] not in (1, 2, 3) or start[7] != 0:
        raise InputError(f"{what}: not an NPY array (bad magic or version {tuple(start[6:8])})")
    header_len = (
        struct.unpack_from("<H", start, 8)[0]
        if start[6] == 1
        else struct.unpack_from("<I", start.ljust(12, b"\0"), 8)[0]
    )
    if header_len > available:
        raise InputError(
            f"{what}: corrupt NPY header (length {header_len}, beyond the {available} bytes)"
        )
    f.seek(0)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(f)
    except Exception as exc:  # noqa: BLE001 - any header problem is a corrupt file
        raise InputError(f"{what}: corrupt NPY header ({type(exc).__name__}: {exc})") from None
    if any(int(d) < 0 for d in shape):
        raise InputError(f"{what}: corrupt NPY header (negative dimension in shape {shape})")
    declared = math.prod(int(d) for d in shape) * dtype.itemsize
    if dtype.hasobject:
        raise InputError(
            f"{what}: holds Python objects (dtype {dtype}), which are not read (no pickles)"
        )
    if declared > available:
        raise InputError(
            f"{what}: corrupt or truncated NPY data: the header announces shape {shape} of {dtype} "
            f"({declared} bytes) but only {available} bytes follow"
        )


def read_npy(p: Path) -> PointCloud:
    with open(p, "rb") as f:
        _check_npy_header(f, p, p.stat().st_size)
    arr = np.load(str(p), allow_pickle=False)
    if arr.dtype.names:
        return _from_named({n: arr[n] for n in arr.dtype.names}, p, "npy", {"npy_structured": True})
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"{p}: expected an (N, 3+) array of points, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.number)):
        raise InputError(f"{p}: expected a numeric array, got dtype {arr.dtype}")
    names = [f"col{i}" for i in range(3, arr.shape[1])]
    attrs = {nm: np.ascontiguousarray(arr[:, i + 3]) for i, nm in enumerate(names)}
    meta = {"format": "npy", "npy_dtype": arr.dtype.str, "npy_columns": ["x", "y", "z"] + names}
    return PointCloud(xyz=arr[:, :3].astype(np.float64), attributes=attrs, meta=meta)


def _from_named(
    arrays: dict[str, np.ndarray], p: Path, fmt: str, meta: dict[str, Any]
) -> PointCloud:
    what = f"{p}: {fmt.upper()} arrays"
    xyz = None
    keys: Any = None
    for k in _XYZ_KEYS:
        key = find_name(arrays, k, what)
        if key is not None:
            a = np.asarray(arrays[key])
            if a.ndim == 2 and a.shape[1] == 3:
                xyz, keys = a, key
                break
    if xyz is None:
        names = [find_name(arrays, c, what) for c in ("x", "y", "z")]
        cols = [np.asarray(arrays[k]) for k in names if k is not None]
        if len(cols) == 3 and all(c.ndim == 1 and len(c) == len(cols[0]) for c in cols):
            xyz = np.stack(cols, 1)
            keys = names
    if xyz is None:
        raise InputError(
            f"{p}: no coordinates found: expected an (N, 3) array named one of "
            f"{', '.join(_XYZ_KEYS)}, "
            f"or arrays x, y, z (found: {', '.join(arrays) or 'nothing'})"
        )
    if not np.issubdtype(xyz.dtype, np.number):
        raise InputError(f"{p}: coordinates must be numeric, got dtype {xyz.dtype}")
    n = len(xyz)
    used = set([keys] if isinstance(keys, str) else keys)
    attrs, extra = {}, {}
    for k, v in arrays.items():
        if k in used:
            continue
        a = np.asarray(v)
        if a.ndim >= 1 and a.shape[0] == n:
            attrs[k] = a
        else:
            extra[k] = a
    meta = dict(meta)
    meta.update(
        {"format": fmt, "npz_xyz_keys": keys, "npz_xyz_dtype": xyz.dtype.str, "npz_extra": extra}
    )
    return PointCloud(xyz=xyz.astype(np.float64), attributes=attrs, meta=meta)


def _check_npz_members(p: Path) -> None:
    import zipfile

    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                if info.filename.endswith(".npy"):
                    with zf.open(info) as f:
                        _check_npy_header(f, p, info.file_size, info.filename)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - a broken archive is a corrupt file
        raise InputError(f"{p}: corrupt NPZ archive ({type(exc).__name__}: {exc})") from None


def read_npz(p: Path) -> PointCloud:
    _check_npz_members(p)
    with np.load(str(p), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta: dict[str, Any] = {}
    wkt, epsg = arrays.get(_NPZ_CRS_WKT), arrays.get(_NPZ_CRS_EPSG)
    if wkt is not None and wkt.ndim == 0 and wkt.dtype.kind == "U":
        meta["crs_wkt"] = str(arrays.pop(_NPZ_CRS_WKT))
    if epsg is not None and epsg.ndim == 0 and epsg.dtype.kind in "iu":
        meta["epsg"] = int(arrays.pop(_NPZ_CRS_EPSG))
    return _from_named(arrays, p, "npz", meta)


def write_npz(
    tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii
) -> None:
    out = _npz_arrays(cloud, attrs)
    with open(tmp, "wb") as f:
        np.savez(f, **out)


def check_npz(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> None:
    """Raise the InputError that :func:`write_npz` would raise, without writing."""
    _npz_arrays(cloud, attrs)


def _npz_arrays(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    meta = cloud.meta if cloud.meta.get("format") in ("npz",) else {}
    keys = meta.get("npz_xyz_keys", "xyz")
    out: dict[str, np.ndarray] = {}
    if isinstance(keys, (list, tuple)):
        for i, k in enumerate(keys):
            out[k] = cloud.xyz[:, i]
    else:
        out[keys] = cloud.xyz
    for k, v in attrs.items():
        if k in out:
            raise InputError(f"cloud.attributes[{k!r}]: clashes with the coordinate array name")
        out[k] = np.asarray(v)
    for k, v in meta.get("npz_extra", {}).items():
        out.setdefault(k, v)
    wkt, epsg = crs_of(cloud.meta)
    if wkt is not None and _NPZ_CRS_WKT not in out:
        out[_NPZ_CRS_WKT] = np.array(wkt)
    if epsg is not None and _NPZ_CRS_EPSG not in out:
        out[_NPZ_CRS_EPSG] = np.array(epsg, np.int64)
    return out


def write_npy(
    tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii
) -> None:
    names, cols = flat_columns(cloud, attrs)
    # a structured array when the source was one, or when a column (64-bit integers beyond
    # 2**53) has no exact float64 value: a plain array would change it
    if cloud.meta.get("npy_structured") or not all(_exact_in(c, np.dtype("f8")) for c in cols):
        arr = np.empty(len(cloud), dtype=[(nm, c.dtype) for nm, c in zip(names, cols)])
        for nm, c in zip(names, cols):
            arr[nm] = c
    else:
        dt = (
            np.dtype(cloud.meta.get("npy_dtype", "f8"))
            if cloud.meta.get("format") == "npy"
            else np.dtype("f8")
        )
        if not np.issubdtype(dt, np.floating) or any(not _exact_in(c, dt) for c in cols):
            dt = np.dtype("f8")
        arr = np.empty((len(cloud), len(cols)), dt)
        for j, c in enumerate(cols):
            arr[:, j] = c
    with open(tmp, "wb") as f:
        np.save(f, arr, allow_pickle=False)


def _exact_in(c: np.ndarray, dt: np.dtype) -> bool:
    if c.dtype == dt or c.size == 0:
        return True
    if np.issubdtype(c.dtype, np.integer) and np.issubdtype(dt, np.floating):
        limit = 2 ** (np.finfo(dt).nmant + 1)  # every integer up to here is exact
        if int(c.min()) < -limit or int(c.max()) > limit:
            return False
    return bool(np.array_equal(c.astype(dt).astype(c.dtype), c))


def check_npy(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> None:
    """Raise the InputError that :func:`write_npy` would raise, without writing."""
    flat_columns(cloud, attrs)
