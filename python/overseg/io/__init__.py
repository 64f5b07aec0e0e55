"""Point cloud files: read, write and the :class:`PointCloud` container.

Formats (chosen by extension, or sniffed from the first bytes when the extension is
unknown; ``format=`` overrides):

=============  ==========================================================================
``.las/.laz``  laspy (+ lazrs for LAZ). Every dimension (standard, sub-byte fields, extra
               bytes, RGB/NIR, waveform packets) is kept with its dtype; the header's scale,
               offset, version, point format, VLRs/EVLRs (CRS) are kept in ``meta`` and
               reused on write, so X/Y/Z integers round-trip exactly. Scaled extra bytes are
               kept as their stored integers (``meta["las_scaled_extra"]`` has scale/offset).
``.ply``       plyfile, ASCII or binary. Vertex x/y/z plus every vertex property; other
               elements (faces, ...) and comments are written back unchanged. Properties
               are also written as CloudCompare's ``scalar_NAME`` (``ply_names``) and read
               back under their plain names; the CRS is a ``comment crs WKT`` line.
``.npy``       (N, 3+C) numeric array (columns after x, y, z are ``col3``, ``col4``...), or a
               structured array with fields x, y, z.
``.npz``       named arrays: ``xyz``/``points``/``coord``/``pos`` (N, 3) or ``x``, ``y``,
               ``z``; every other array of length N is an attribute, other arrays are kept.
``.xyz/.txt``  delimited text (space, tab, comma or semicolon; detected), an optional header
``.csv/.pts``  line of names (x/y/z found by name, else the first three columns), comment
               lines starting with ``#``, ``//`` or ``%``. Parsed in blocks with
               ``np.fromstring`` (no Python loop per line).
``.bin``       KITTI Velodyne float32 x, y, z, intensity (read; write without superpoints).
=============  ==========================================================================

:func:`write` adds the superpoint ids as a LAS extra dimension ``superpoint`` (uint32;
files older than LAS 1.4 are upgraded to 1.4 with the same point format), a PLY vertex
property ``superpoint`` (uint32), an NPZ array, a text/NPY column. A cloud's ``labels``
that did not come from one of its attributes are written as a field ``label``.
The CRS (``meta["crs_wkt"]``, ``meta["epsg"]``) goes to LAS VLRs, PLY comments, NPZ arrays
``crs_wkt``/``crs_epsg`` and a ``.prj`` sidecar for text/NPY/KITTI files, and is read back.
Bad, truncated, empty or unknown files raise :class:`overseg.errors.InputError` naming the
file.
"""

from __future__ import annotations

import copy
import math
import os
import re
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from ..errors import InputError
from .atomic import commit, discard, partial_path

__all__ = ["PointCloud", "read", "write", "iter_chunks", "LasWriter", "FORMATS", "detect_format", "PLY_NAMES"]

PathLike = Union[str, "os.PathLike[str]"]

#: extension -> format name
FORMATS: dict[str, str] = {
    ".las": "las",
    ".laz": "laz",
    ".ply": "ply",
    ".npy": "npy",
    ".npz": "npz",
    ".xyz": "text",
    ".txt": "text",
    ".csv": "text",
    ".pts": "text",
    ".asc": "text",
    ".bin": "kitti",
}


@dataclass
class PointCloud:
    """Points with per-point attributes.

    Attributes
    ----------
    xyz:
        (N, 3) float64 C-contiguous coordinates (scaled real-world values for LAS).
    attributes:
        Per-point arrays of length N, keyed by field name, with the dtypes of the source
        file (e.g. LAS ``intensity`` uint16, ``classification`` uint8, extra bytes).
    labels:
        Optional (N,) int64 semantic labels, -1 for unlabeled points.
    meta:
        Format information: ``format`` ("las", "laz", "ply", "npy", "npz", "text",
        "synthetic", ...) and whatever is needed to write the file back (LAS header with
        scale/offset/point format/version/VLRs, PLY comments, text delimiter, ...).
    """

    xyz: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    labels: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        xyz = np.asarray(self.xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise InputError(f"PointCloud.xyz: expected shape (N, 3), got shape {xyz.shape}")
        if not (np.issubdtype(xyz.dtype, np.floating) or np.issubdtype(xyz.dtype, np.integer)):
            raise InputError(f"PointCloud.xyz: expected a numeric array, got dtype {xyz.dtype}")
        self.xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        n = len(self.xyz)
        attrs = {}
        for name, values in dict(self.attributes).items():
            arr = np.asarray(values)
            if arr.ndim == 0 or arr.shape[0] != n:
                raise InputError(
                    f"PointCloud.attributes[{name!r}]: expected one value per point ({n}), "
                    f"got shape {arr.shape}"
                )
            attrs[str(name)] = arr
        self.attributes = attrs
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != (n,):
                raise InputError(f"PointCloud.labels: expected shape ({n},), got shape {lab.shape}")
            if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
                if not (np.issubdtype(lab.dtype, np.floating) and np.all(lab == np.round(lab))):
                    raise InputError(f"PointCloud.labels: expected integer labels, got dtype {lab.dtype}")
            self.labels = np.ascontiguousarray(lab, dtype=np.int64)
        self.meta = dict(self.meta)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def n_points(self) -> int:
        return len(self)

    def subset(self, index: Any) -> PointCloud:
        """A new cloud with the points selected by ``index`` (boolean mask, indices or slice)."""
        if isinstance(index, slice):
            sel = index
        else:
            sel = np.asarray(index)
            if sel.dtype == bool:
                if sel.shape != (len(self),):
                    raise InputError(
                        f"index: expected a boolean mask of shape ({len(self)},), got shape {sel.shape}"
                    )
            elif not np.issubdtype(sel.dtype, np.integer):
                raise InputError(f"index: expected a boolean mask or integer indices, got dtype {sel.dtype}")
        return PointCloud(
            xyz=self.xyz[sel],
            attributes={k: v[sel] for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels[sel],
            meta=dict(self.meta),
        )

    def copy(self) -> PointCloud:
        """A deep copy of the arrays (meta is copied shallowly)."""
        return PointCloud(
            xyz=self.xyz.copy(),
            attributes={k: v.copy() for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels.copy(),
            meta=dict(self.meta),
        )

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}:{v.dtype}" for k, v in self.attributes.items())
        lab = "" if self.labels is None else ", labels"
        return f"PointCloud({len(self)} points, format={self.meta.get('format')!r}, attributes=[{fields}]{lab})"


# --------------------------------------------------------------------------- helpers


def _path(path: Any, name: str = "path") -> Path:
    if isinstance(path, (str, os.PathLike)):
        return Path(path)
    raise InputError(f"{name}: expected a file path (str or os.PathLike), got {type(path).__name__}")


def detect_format(path: PathLike, head: bytes | None = None) -> str:
    """Format name of ``path`` from its extension, else from its first bytes."""
    p = _path(path)
    ext = p.suffix.lower()
    if ext in FORMATS:
        return FORMATS[ext]
    if head is None:
        try:
            with open(p, "rb") as f:
                head = f.read(512)
        except OSError as exc:
            raise InputError(f"{p}: cannot open ({exc.strerror or exc})") from None
    if head.startswith(b"LASF"):
        return "las"
    if head.startswith(b"ply"):
        return "ply"
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"PK\x03\x04"):
        return "npz"
    sample = head[:512]
    if sample and all(32 <= c < 127 or c in (9, 10, 13) for c in sample):
        if re.search(rb"[-+]?\d", sample):
            return "text"
    raise InputError(
        f"{p}: unknown point cloud format (extension {ext or 'none'!r}); expected one of "
        f"{', '.join(sorted(FORMATS))}"
    )


def _check_superpoints(superpoints: Any, n: int) -> np.ndarray | None:
    if superpoints is None:
        return None
    mod = type(superpoints).__module__
    sp = superpoints.detach().cpu().numpy() if mod.startswith("torch") else np.asarray(superpoints)
    if sp.ndim != 1 or sp.shape[0] != n:
        raise InputError(f"superpoints: expected one id per point, shape ({n},), got shape {sp.shape}")
    if not (np.issubdtype(sp.dtype, np.integer) or sp.dtype == bool):
        if np.issubdtype(sp.dtype, np.floating) and np.all(np.isfinite(sp)) and np.all(sp == np.round(sp)):
            pass
        else:
            raise InputError(f"superpoints: expected integer ids, got dtype {sp.dtype}")
    if n and (sp.min() < 0 or sp.max() > np.iinfo(np.uint32).max):
        raise InputError(
            f"superpoints: expected ids in [0, 2**32), got range [{int(sp.min())}, {int(sp.max())}]"
        )
    return sp.astype(np.uint32)


def _check_field(fieldname: Any) -> str:
    if not isinstance(fieldname, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,31}", fieldname):
        raise InputError(f"field: expected an identifier of at most 32 characters, got {fieldname!r}")
    if fieldname.lower() in ("x", "y", "z"):
        raise InputError(f"field: {fieldname!r} is a coordinate name")
    return fieldname


def _with_labels(cloud: PointCloud) -> dict[str, np.ndarray]:
    """The attributes to write: the cloud's attributes, plus ``label`` when the labels are
    not already one of them."""
    attrs = dict(cloud.attributes)
    if cloud.labels is not None:
        src = cloud.meta.get("labels_field")
        if not (src in attrs and np.array_equal(np.asarray(attrs[src]).astype(np.int64), cloud.labels)):
            name = "label" if "label" not in attrs else "semantic_label"
            lab = cloud.labels
            if lab.size == 0 or (lab.min() >= np.iinfo(np.int32).min and lab.max() <= np.iinfo(np.int32).max):
                lab = lab.astype(np.int32)
            attrs[name] = lab
    return attrs




def _apply_labels(cloud: PointCloud, labels: Any, p: Path) -> PointCloud:
    if labels is None:
        return cloud
    if not isinstance(labels, str):
        raise InputError(f"labels: expected None or a field name, got {labels!r}")
    key = labels
    if key not in cloud.attributes:
        low = {k.lower(): k for k in cloud.attributes}
        if key.lower() in low:
            key = low[key.lower()]
        else:
            raise InputError(
                f"labels: {p} has no field {labels!r}; fields: {', '.join(cloud.attributes) or 'none'}"
            )
    arr = np.asarray(cloud.attributes[key])
    if arr.ndim != 1:
        raise InputError(f"labels: field {key!r} of {p} is not one value per point (shape {arr.shape})")
    if not np.issubdtype(arr.dtype, np.integer):
        if not (np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))):
            raise InputError(f"labels: field {key!r} of {p} is not integer-valued (dtype {arr.dtype})")
    cloud.labels = arr.astype(np.int64)
    cloud.meta["labels_field"] = key
    return cloud


# --------------------------------------------------------------------------- public API


def read(path: PathLike, *, labels: str | None = None, format: str | None = None) -> PointCloud:
    """Read a point cloud file into a :class:`PointCloud`.

    Parameters
    ----------
    path:
        File to read (LAS/LAZ, PLY, NPY, NPZ, XYZ/TXT/CSV/PTS, KITTI .bin).
    labels:
        Name of a per-point field to return as ``cloud.labels`` (int64), e.g.
        ``"classification"`` for LAS (raw codes; map them with :mod:`overseg.labelmaps`),
        ``"label"`` for files written by :func:`write` from a labeled cloud. None: no labels.
    format:
        Force a format ("las", "laz", "ply", "npy", "npz", "text", "kitti").
    """
    p = _path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a point cloud file")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise InputError(f"{p}: cannot access ({exc.strerror or exc})") from None
    if size == 0:
        raise InputError(f"{p}: file is empty")
    fmt = _check_format(format) if format is not None else detect_format(p)
    reader = _READERS[fmt]
    try:
        cloud = reader(p)
    except InputError:
        raise
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - every backend error becomes a clear InputError
        raise InputError(f"{p}: cannot read as {fmt.upper()} ({type(exc).__name__}: {exc})") from None
    _check_finite_xyz(cloud, p)
    cloud.meta.setdefault("format", fmt)
    cloud.meta["path"] = str(p)
    if fmt not in ("las", "laz"):
        _read_prj(p, cloud.meta)
    return _apply_labels(cloud, labels, p)


def _check_finite_xyz(cloud: PointCloud, p: Path) -> None:
    bad = ~np.isfinite(cloud.xyz).all(axis=1)
    if bad.any():
        raise InputError(
            f"{p}: {int(bad.sum())} point(s) have NaN or infinite coordinates (first at point {int(np.argmax(bad))})"
        )


def write(
    path: PathLike,
    cloud: PointCloud,
    superpoints: Any = None,
    *,
    field: str = "superpoint",
    format: str | None = None,
    ascii: bool | None = None,
    ply_names: str = "both",
) -> Path:
    """Write ``cloud`` (every point and attribute) and optional superpoint ids to ``path``.

    Parameters
    ----------
    superpoints:
        (N,) integer ids >= 0 (numpy or torch), stored as ``field`` (uint32).
    field:
        Name of the superpoint field (default ``"superpoint"``).
    format:
        Force a format instead of the extension's.
    ascii:
        PLY only: text (True) or binary little-endian (False); default keeps the source
        PLY's encoding, binary otherwise.
    ply_names:
        PLY only: how vertex properties other than x/y/z, normals, colours and intensity
        are named. ``"both"`` (default): the plain name (``superpoint``) plus a copy named
        ``scalar_<name>`` (``scalar_superpoint``), the naming CloudCompare loads as a scalar
        field; ``"plain"``: plain names only; ``"cloudcompare"``: ``scalar_<name>`` only.
        :func:`read` returns the plain names in every case (the copies are dropped).

    The cloud's CRS (``meta["crs_wkt"]`` / ``meta["epsg"]``) is written where the format
    can carry it: LAS VLRs, PLY ``comment crs ...`` lines, NPZ arrays ``crs_wkt`` /
    ``crs_epsg``, and a ``.prj`` sidecar (WKT) next to text and NPY files.

    Returns the written path. The file is written to a temporary name and renamed, so a
    failed write never leaves a half-written file.
    """
    p = _path(path)
    if not isinstance(cloud, PointCloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
    fieldname = _check_field(field)
    if ply_names not in PLY_NAMES:
        raise InputError(f"ply_names: expected one of {', '.join(PLY_NAMES)}, got {ply_names!r}")
    sp = _check_superpoints(superpoints, len(cloud))
    fmt = _check_format(format) if format is not None else detect_format(p, head=b"")
    if fmt == "las" and p.suffix.lower() == ".laz":
        fmt = "laz"
    if not p.parent.exists():
        raise InputError(f"{p}: directory {p.parent} does not exist")
    attrs = _with_labels(cloud)
    if sp is not None:
        for k in attrs:
            if k == fieldname:
                continue
            if k.lower() == fieldname.lower():
                raise InputError(f"field: {fieldname!r} clashes with the existing field {k!r}")
        attrs[fieldname] = sp
    tmp = partial_path(p)
    try:
        if fmt == "ply":
            _write_ply(tmp, p, cloud, attrs, fieldname if sp is not None else None, fmt, ascii, names=ply_names)
        else:
            _WRITERS[fmt](tmp, p, cloud, attrs, fieldname if sp is not None else None, fmt, ascii)
        commit(tmp, p)
        if fmt in _PRJ_FORMATS:
            _write_prj(p, cloud.meta)
    except InputError:
        discard(tmp)
        raise
    except OSError as exc:
        discard(tmp)
        raise InputError(f"{p}: cannot write ({exc.strerror or exc})") from None
    except MemoryError:
        discard(tmp)
        raise
    except Exception as exc:  # noqa: BLE001 - backend errors become a clear InputError
        os_error = _os_error_in(exc)
        reason = (os_error.strerror or str(os_error)) if os_error is not None else _disk_limit_reached(tmp)
        discard(tmp)
        if reason:  # e.g. a full disk seen through the LAZ compressor
            raise InputError(f"{p}: cannot write ({reason})") from None
        raise InputError(f"{p}: cannot write as {fmt.upper()} ({type(exc).__name__}: {exc})") from None
    except BaseException:
        discard(tmp)
        raise
    return p


def _disk_limit_reached(tmp: Path) -> str | None:
    """Why writing ``tmp`` failed when a backend swallowed the OS error: the file size
    limit (``ulimit -f``) reached, or the disk full; None when neither."""
    try:
        size = tmp.stat().st_size
    except OSError:
        size = 0
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if limit != resource.RLIM_INFINITY and size + (1 << 16) >= limit:
            return f"File too large: the file size limit (ulimit -f) of {limit} bytes was reached"
    except (ImportError, OSError, ValueError):
        pass
    try:
        st = os.statvfs(tmp.parent)
        if st.f_bavail * st.f_frsize < (1 << 20):
            return "No space left on device"
    except (AttributeError, OSError):
        pass
    return None


def _os_error_in(exc: BaseException) -> OSError | None:
    """The OSError among ``exc``'s causes and contexts (backends wrap the file's own error)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def iter_chunks(
    path: PathLike, chunk_size: int = 1_000_000, *, labels: str | None = None
) -> Iterator[PointCloud]:
    """Iterate over a file in clouds of at most ``chunk_size`` points.

    LAS/LAZ files are streamed (laspy chunk iterator: memory bounded by the chunk);
    other formats are read once and sliced.
    """
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size <= 0:
        raise InputError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
    p = _path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    fmt = detect_format(p)
    if fmt not in ("las", "laz"):
        cloud = read(p, labels=labels)
        for s in range(0, len(cloud), int(chunk_size)):
            yield cloud.subset(slice(s, s + int(chunk_size)))
        return
    import laspy

    _check_las_file(p)
    try:
        reader = laspy.open(str(p), laz_backend=_laz_backend())
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
    with reader:
        header = reader.header
        meta = _las_meta(header, fmt)
        try:
            for pts in reader.chunk_iterator(int(chunk_size)):
                las = laspy.LasData(header=header, points=pts)
                cloud = _las_cloud(las, meta, header)
                yield _apply_labels(cloud, labels, p)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None


def _check_format(fmt: Any) -> str:
    names = sorted(set(FORMATS.values()))
    if fmt == "xyz" or fmt == "csv" or fmt == "txt":
        return "text"
    if not isinstance(fmt, str) or fmt.lower() not in names:
        raise InputError(f"format: expected one of {names}, got {fmt!r}")
    return fmt.lower()


# --------------------------------------------------------------------------- LAS / LAZ

_LAS_MIN_RECORD = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}


def _laz_backend():
    import laspy

    avail = laspy.LazBackend.detect_available()
    return avail[0] if avail else None


def _check_las_file(p: Path) -> None:
    """Validate the public header against the file size before laspy sees the file
    (garbage headers can otherwise make it allocate or loop for a very long time)."""
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        raise InputError(f"{p}: not a LAS/LAZ file (no 'LASF' signature or header shorter than 227 bytes)")
    major, minor = head[24], head[25]
    header_size, offset_points, n_vlrs = struct.unpack_from("<HII", head, 94)
    pf_raw, rec_len, legacy_count = struct.unpack_from("<BHI", head, 104)
    if major != 1 or minor > 4:
        raise InputError(f"{p}: unsupported LAS version {major}.{minor}")
    if header_size < 227 or header_size > size:
        raise InputError(f"{p}: corrupt LAS header (header size {header_size}, file size {size})")
    if offset_points < header_size or offset_points > size:
        raise InputError(f"{p}: corrupt or truncated LAS file (point data offset {offset_points} beyond {size} bytes)")
    if n_vlrs * 54 > offset_points - header_size:
        raise InputError(f"{p}: corrupt LAS header ({n_vlrs} VLRs do not fit before the point data)")
    compressed = bool(pf_raw & 0x80) or bool(pf_raw & 0x40)
    pf = pf_raw & 0x3F
    if pf not in _LAS_MIN_RECORD or rec_len < _LAS_MIN_RECORD[pf]:
        raise InputError(f"{p}: corrupt LAS header (point format {pf}, record length {rec_len})")
    scales = struct.unpack_from("<3d", head, 131)
    offsets = struct.unpack_from("<3d", head, 155)
    if not all(math.isfinite(v) and v != 0 for v in scales) or not all(math.isfinite(v) for v in offsets):
        raise InputError(f"{p}: corrupt LAS header (scale {scales}, offset {offsets}: expected finite, non-zero scales)")
    count = legacy_count
    if minor >= 4:
        if len(head) < 375 or header_size < 375:
            raise InputError(f"{p}: corrupt LAS 1.4 header (header size {header_size}, expected 375)")
        start_evlr, n_evlr, count14 = struct.unpack_from("<QIQ", head, 235)
        count = count14 or legacy_count
        if n_evlr and (start_evlr < offset_points or start_evlr > size or start_evlr + 60 * n_evlr > size):
            raise InputError(f"{p}: corrupt or truncated LAS file (extended VLRs outside the file)")
    if not compressed and offset_points + count * rec_len > size:
        have = max(size - offset_points, 0) // rec_len
        raise InputError(
            f"{p}: truncated LAS file: the header announces {count} points but the file holds {have}"
        )
    if compressed and count > 0:
        if size - offset_points < 8:
            raise InputError(f"{p}: truncated LAZ file: no compressed point data")
        _check_laz_count(p, size, header_size, offset_points, n_vlrs, count)


def _laszip_vlr(f, p: Path, header_size: int, offset_points: int, n_vlrs: int) -> bytes:
    """The record of the LASzip VLR (how the points are compressed)."""
    pos = header_size
    for _ in range(n_vlrs):
        f.seek(pos)
        rec = f.read(54)
        if len(rec) < 54:
            break
        user_id = rec[2:18].rstrip(b"\0")
        record_id, length = struct.unpack_from("<HH", rec, 18)
        if pos + 54 + length > offset_points:
            raise InputError(f"{p}: corrupt LAS header (a VLR of {length} bytes runs into the point data)")
        if user_id == b"laszip encoded" and record_id == 22204:
            return f.read(length)
        pos += 54 + length
    raise InputError(f"{p}: corrupt LAZ file (compressed points but no LASzip VLR)")


def _check_laz_count(p: Path, size: int, header_size: int, offset_points: int, n_vlrs: int, count: int) -> None:
    """The header's point count against the LAZ chunk table (the decompressor allocates the
    announced count up front, so a corrupt count must not reach it)."""
    import lazrs

    with open(p, "rb") as f:
        vlr_data = _laszip_vlr(f, p, header_size, offset_points, n_vlrs)
        if len(vlr_data) < 34:
            raise InputError(f"{p}: corrupt LAZ file (LASzip VLR of {len(vlr_data)} bytes)")
        chunk_size = struct.unpack_from("<I", vlr_data, 12)[0]
        f.seek(offset_points)
        (table_at,) = struct.unpack("<q", f.read(8))
        if table_at == -1:  # written by a streaming compressor: the offset is at the end of the file
            f.seek(size - 8)
            (table_at,) = struct.unpack("<q", f.read(8))
        if not offset_points + 8 <= table_at <= size - 8:
            raise InputError(f"{p}: corrupt or truncated LAZ file (chunk table offset {table_at} outside the point data)")
        f.seek(table_at)
        version, n_chunks = struct.unpack("<II", f.read(8))
        if n_chunks == 0 or n_chunks > table_at - offset_points:  # every chunk holds a byte at least
            raise InputError(f"{p}: corrupt LAZ file (chunk table announces {n_chunks} chunks)")
        if chunk_size != 0xFFFFFFFF:
            if count > n_chunks * chunk_size:
                raise InputError(
                    f"{p}: corrupt LAZ header: it announces {count} points but the chunk table holds at most "
                    f"{n_chunks * chunk_size}"
                )
            return
        try:
            f.seek(offset_points)
            table = lazrs.read_chunk_table(f, lazrs.LazVlr(vlr_data))
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{p}: corrupt LAZ chunk table ({type(exc).__name__}: {exc})") from None
        held = sum(int(c[0]) for c in table) if table is not None else count
        if count > held:
            raise InputError(f"{p}: corrupt LAZ header: it announces {count} points but the chunks hold {held}")


def _las_meta(header, fmt: str) -> dict[str, Any]:
    pf = header.point_format
    meta: dict[str, Any] = {
        "format": fmt,
        "las_header": header,
        "version": str(header.version),
        "point_format": int(pf.id),
        "scale": tuple(float(v) for v in header.scales),
        "offset": tuple(float(v) for v in header.offsets),
        "extra_dims": list(pf.extra_dimension_names),
        "vlrs": [(v.user_id, int(v.record_id), getattr(v, "description", "")) for v in header.vlrs],
        "evlrs": [(v.user_id, int(v.record_id)) for v in (header.evlrs or [])],
        "system_identifier": getattr(header, "system_identifier", ""),
        "generating_software": getattr(header, "generating_software", ""),
    }
    scaled = {}
    for d in pf.extra_dimensions:
        if d.scales is not None or d.offsets is not None:
            scaled[d.name] = (
                None if d.scales is None else np.asarray(d.scales).tolist(),
                None if d.offsets is None else np.asarray(d.offsets).tolist(),
            )
    meta["las_scaled_extra"] = scaled
    for v in header.vlrs:
        name = type(v).__name__
        if name == "WktCoordinateSystemVlr":
            try:
                meta["crs_wkt"] = v.string
            except Exception:  # noqa: BLE001
                pass
        elif name == "GeoKeyDirectoryVlr":
            try:
                for k in v.geo_keys:
                    if k.id in (3072, 2048) and k.value_offset:
                        meta["epsg"] = int(k.value_offset)
            except Exception:  # noqa: BLE001
                pass
    return meta


def _las_cloud(las, meta: dict[str, Any], header) -> PointCloud:
    pf = las.point_format
    raw = las.points.array
    xyz = np.empty((len(raw), 3), np.float64)
    sc, of = header.scales, header.offsets
    with np.errstate(over="ignore", invalid="ignore"):  # a corrupt scale: refused by read()
        for i, c in enumerate("XYZ"):
            xyz[:, i] = raw[c] * float(sc[i]) + float(of[i])
    attrs: dict[str, np.ndarray] = {}
    meta.get("las_scaled_extra", {})
    for name in pf.dimension_names:
        if name in ("X", "Y", "Z"):
            continue
        if name in raw.dtype.names:  # whole fields, scaled extra bytes as stored integers
            attrs[name] = np.array(raw[name])
        else:  # sub-byte fields (return_number, classification of formats 0-5, flags)
            attrs[name] = np.array(las[name])
    return PointCloud(xyz=xyz, attributes=attrs, meta=dict(meta))


def _read_las(p: Path) -> PointCloud:
    import laspy

    _check_las_file(p)
    with laspy.open(str(p), laz_backend=_laz_backend()) as reader:
        header = reader.header
        fmt = "laz" if header.are_points_compressed else "las"
        meta = _las_meta(header, fmt)
        las = reader.read()
    n_expected = int(header.point_count)
    if len(las.points) != n_expected:
        raise InputError(f"{p}: truncated file: {len(las.points)} of {n_expected} points could be read")
    return _las_cloud(las, meta, las.header)


def _new_las_header(cloud: PointCloud, attrs: dict[str, np.ndarray]):
    import laspy

    names = set(attrs)
    if "nir" in names and {"red", "green", "blue"} <= names:
        pf = 8
    elif {"red", "green", "blue"} <= names:
        pf = 7
    else:
        pf = 6
    header = laspy.LasHeader(version="1.4", point_format=pf)
    xyz = cloud.xyz
    scale = np.array([0.001, 0.001, 0.001])
    if len(xyz):
        lo, hi = xyz.min(0), xyz.max(0)
        offset = np.floor(lo / 1000.0) * 1000.0
        # coarser scale when the extent would not fit 32-bit integers at 1 mm
        span = np.maximum(hi - offset, 0)
        while np.any(span / scale > 2**31 - 2):
            scale = np.where(span / scale > 2**31 - 2, scale * 10, scale)
    else:
        offset = np.zeros(3)
    header.scales = scale
    header.offsets = offset
    header.generating_software = "overseg"
    _add_las_crs(header, cloud.meta)
    return header


def _las_type(arr: np.ndarray) -> tuple[str, np.ndarray]:
    """LAS extra-bytes type string and the array converted to it."""
    a = np.asarray(arr)
    if a.dtype == bool:
        a = a.astype(np.uint8)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise InputError(f"attribute of dtype {a.dtype} cannot be stored in LAS extra bytes")
    if np.issubdtype(a.dtype, np.floating) and a.dtype.itemsize < 4:
        a = a.astype(np.float32)
    base = a.dtype.newbyteorder("=").str.lstrip("<>=|")
    if a.ndim == 1:
        return base, a
    if a.ndim == 2 and 1 < a.shape[1] <= 3:
        return f"{a.shape[1]}{base}", a
    raise InputError(f"attribute of shape {a.shape} cannot be stored in LAS extra bytes (at most 3 values per point)")


def _drop_copc_records(header) -> None:
    """Remove the COPC info/hierarchy records of a header read from a COPC file.

    They describe the octree layout of the source file; the output keeps the points in the
    input order (a plain LAS/LAZ file, which laspy writes and every COPC reader's fallback
    reads), so they would be wrong there.
    """
    header.vlrs = type(header.vlrs)([v for v in header.vlrs if getattr(v, "user_id", "") != "copc"])
    if getattr(header, "evlrs", None):
        header.evlrs = type(header.evlrs)([v for v in header.evlrs if getattr(v, "user_id", "") != "copc"])


def _las_plan(cloud: PointCloud, attrs: dict[str, np.ndarray]):
    """Header for writing ``attrs`` (the source header when the cloud came from LAS, else a
    new LAS 1.4 one), with extra dimensions added for fields the point format lacks
    (upgrading the file to LAS 1.4 first). Returns (header, {field: dimension name})."""
    import laspy

    meta = cloud.meta
    src = meta.get("las_header")
    from_las = src is not None and meta.get("format") in ("las", "laz")
    header = copy.deepcopy(src) if from_las else _new_las_header(cloud, attrs)
    if from_las:
        _drop_copc_records(header)
    pf = header.point_format
    std = set(pf.standard_dimension_names)
    existing = set(pf.extra_dimension_names)
    target: dict[str, str] = {}
    new_extra: list[tuple[str, str]] = []
    for name, arr in attrs.items():
        if name in ("X", "Y", "Z") or name.lower() in ("x", "y", "z"):
            continue
        a = np.asarray(arr)
        dim = name
        if name in std:
            dt = np.dtype(pf.dtype()[name]) if name in pf.dtype().names else None
            if dt is None:  # a sub-byte field (return_number, flags, ...): unsigned num_bits
                bits = pf.dimension_by_name(name).num_bits
                fits = _fits(a, np.dtype(np.int64)) and (a.size == 0 or (a.min() >= 0 and a.max() < 2**bits))
            else:
                fits = _fits(a, dt)
            if a.ndim == 1 and fits:
                target[name] = name
                continue
            dim = f"{name}_value"  # incompatible values (e.g. float intensity) kept as extra bytes
        if len(dim) > 32:
            raise InputError(f"cloud.attributes: LAS field names have at most 32 characters, got {dim!r}")
        target[name] = dim
        if dim in existing:
            continue
        t, _ = _las_type(a)
        new_extra.append((dim, t))
        existing.add(dim)
    if new_extra:
        if header.version.minor < 4:
            header = laspy.convert(laspy.LasData(header), file_version="1.4").header
        header.add_extra_dims([laspy.ExtraBytesParams(name=nm, type=t) for nm, t in new_extra])
    return header, target


def _las_data(header, cloud: PointCloud, attrs: dict[str, np.ndarray], target: dict[str, str], scaled, *,
              fixed_offset: bool = False):
    import laspy

    las = laspy.LasData(header)
    las.points = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header)
    std = set(header.point_format.standard_dimension_names)
    _set_las_xyz(las, cloud.xyz, fixed_offset=fixed_offset)
    for name, dim in target.items():
        a = np.asarray(attrs[name])
        if a.dtype == bool:
            a = a.astype(np.uint8)
        elif dim == name and dim in std and np.issubdtype(a.dtype, np.floating) and not _las_float_dim(header, dim):
            a = a.astype(np.int64)  # whole numbers read from a text file (checked by _las_plan)
        if dim in scaled and not np.issubdtype(a.dtype, np.floating):
            las.points.array[dim] = a  # stored integers of a scaled extra dimension
        else:
            las[dim] = a
    return las


def _las_float_dim(header, name: str) -> bool:
    import laspy

    return header.point_format.dimension_by_name(name).kind == laspy.DimensionKind.FloatingPoint


def _write_las(tmp: Path, target_path: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt: str,
               _ascii) -> None:
    header, target = _las_plan(cloud, attrs)
    scaled = cloud.meta.get("las_scaled_extra", {}) if cloud.meta.get("las_header") is not None else {}
    las = _las_data(header, cloud, attrs, target, scaled)
    compress = fmt == "laz"
    with open(tmp, "wb") as f:
        las.write(f, do_compress=compress, laz_backend=_laz_backend() if compress else None)


class LasWriter:
    """Stream a cloud to a LAS/LAZ file chunk by chunk (for scans larger than memory).

    The header is planned from ``template`` (a cloud or a first chunk, e.g. from
    :func:`iter_chunks`): its LAS header, VLRs and fields, plus ``field`` (uint32) when
    ``superpoints`` is True. Every chunk must have the template's attributes.
    The file appears under its name only when the writer is closed without error::

        with io.LasWriter("out.laz", first_chunk) as w:
            for chunk, ids in ...:
                w.write(chunk, ids)
    """

    def __init__(self, path: PathLike, template: PointCloud, *, superpoints: bool = True,
                 field: str = "superpoint") -> None:
        import laspy

        p = _path(path)
        fmt = detect_format(p, head=b"")
        if fmt not in ("las", "laz"):
            raise InputError(f"{p}: LasWriter writes .las or .laz files, got {p.suffix or 'no extension'!r}")
        if not isinstance(template, PointCloud):
            raise InputError(f"template: expected an overseg.io.PointCloud, got {type(template).__name__}")
        if not p.parent.exists():
            raise InputError(f"{p}: directory {p.parent} does not exist")
        self.path = p
        self.field = _check_field(field) if superpoints else None
        attrs = _with_labels(template)
        if self.field is not None:
            attrs[self.field] = np.zeros(len(template), np.uint32)
        self._names = list(attrs)
        self._header, self._target = _las_plan(template, attrs)
        self._scaled = template.meta.get("las_scaled_extra", {}) if template.meta.get("las_header") is not None else {}
        self._tmp = partial_path(p)
        compress = p.suffix.lower() == ".laz"
        self._labels_field = template.meta.get("labels_field")
        self.count = 0
        try:
            self._writer = laspy.open(str(self._tmp), mode="w", header=self._header, do_compress=compress,
                                      laz_backend=_laz_backend() if compress else None)
        except Exception as exc:  # noqa: BLE001
            discard(self._tmp)
            raise InputError(f"{p}: cannot open for writing ({type(exc).__name__}: {exc})") from None

    def write(self, cloud: PointCloud, superpoints: Any = None) -> None:
        if not isinstance(cloud, PointCloud):
            raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
        attrs = _with_labels(cloud)
        if self.field is not None:
            sp = _check_superpoints(superpoints, len(cloud))
            if sp is None:
                raise InputError("superpoints: this writer stores superpoint ids; pass one id per point")
            attrs[self.field] = sp
        elif superpoints is not None:
            raise InputError("superpoints: this writer was opened with superpoints=False")
        missing = [k for k in self._names if k not in attrs]
        if missing:
            raise InputError(f"cloud: chunk lacks the fields {', '.join(missing)} of the first chunk")
        attrs = {k: attrs[k] for k in self._names}
        try:
            las = _las_data(self._header, cloud, attrs, self._target, self._scaled, fixed_offset=True)
            self._writer.write_points(las.points)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{self.path}: cannot write chunk ({type(exc).__name__}: {exc})") from None
        self.count += len(cloud)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            commit(self._tmp, self.path)

    def abort(self) -> None:
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001
                pass
            self._writer = None
        discard(self._tmp)

    def __enter__(self) -> LasWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _fits(a: np.ndarray, dt: np.dtype) -> bool:
    if np.can_cast(a.dtype, dt, "safe"):
        return True
    if a.size == 0:
        return True
    if np.issubdtype(dt, np.integer):
        if np.issubdtype(a.dtype, np.floating):
            if not (np.all(np.isfinite(a)) and np.all(a == np.round(a))):
                return False
        elif not np.issubdtype(a.dtype, np.integer) and a.dtype != bool:
            return False
        info = np.iinfo(dt)
        return bool(a.min() >= info.min and a.max() <= info.max)
    return np.issubdtype(dt, np.floating) and (np.issubdtype(a.dtype, np.number) or a.dtype == bool)


def _set_las_xyz(las, xyz: np.ndarray, *, fixed_offset: bool = False) -> None:
    """Integer X/Y/Z from float coordinates with the header's scale and offset (new offsets
    when the coordinates no longer fit 32-bit integers, unless ``fixed_offset``)."""
    h = las.header
    sc = np.asarray(h.scales, np.float64)
    of = np.asarray(h.offsets, np.float64)
    ints = [np.round((xyz[:, i] - of[i]) / sc[i]) for i in range(3)]
    if len(xyz) and any(v.min() < -(2**31) or v.max() > 2**31 - 1 for v in ints):
        if fixed_offset:
            raise InputError("cloud.xyz: coordinates out of the range of the file's scale and offset")
        of = np.floor(xyz.min(0))
        h.offsets = of
        ints = [np.round((xyz[:, i] - of[i]) / sc[i]) for i in range(3)]
        if any(v.min() < -(2**31) or v.max() > 2**31 - 1 for v in ints):
            raise InputError("cloud.xyz: coordinates span too far for the LAS scale factors")
    las.X = ints[0].astype(np.int32)
    las.Y = ints[1].astype(np.int32)
    las.Z = ints[2].astype(np.int32)


# --------------------------------------------------------------------------- CRS

_PRJ_FORMATS = ("text", "npy", "kitti")  # formats whose CRS goes to a .prj sidecar (WKT)


def _clean_wkt(wkt: Any) -> str | None:
    """One-line WKT (newlines and runs of blanks collapsed, trailing NULs dropped)."""
    if not isinstance(wkt, str):
        return None
    text = " ".join(wkt.replace("\x00", " ").split())
    return text or None


def _crs_of(meta: dict[str, Any]) -> tuple[str | None, int | None]:
    """(WKT, EPSG code) of a cloud's meta, either may be None."""
    wkt = _clean_wkt(meta.get("crs_wkt"))
    epsg = meta.get("epsg")
    try:
        epsg = int(epsg) if epsg is not None and int(epsg) > 0 else None
    except (TypeError, ValueError):
        epsg = None
    return wkt, epsg


def _prj_path(p: Path) -> Path:
    return p.with_suffix(".prj")


def _write_prj(p: Path, meta: dict[str, Any]) -> None:
    """``name.prj`` (ESRI convention: the CRS as one WKT line) next to ``p`` when the cloud
    has a WKT CRS; an existing sidecar is left alone when it has none."""
    wkt, _ = _crs_of(meta)
    if wkt is None:
        return
    prj = _prj_path(p)
    tmp = partial_path(prj)
    try:
        tmp.write_text(wkt + "\n", encoding="utf-8")
        commit(tmp, prj)
    except OSError as exc:
        discard(tmp)
        raise InputError(f"{prj}: cannot write the CRS sidecar ({exc.strerror or exc})") from None


def _read_prj(p: Path, meta: dict[str, Any]) -> None:
    """CRS from a ``.prj`` sidecar into ``meta["crs_wkt"]`` when the file carried none."""
    prj = _prj_path(p)
    if meta.get("crs_wkt") or prj == p or not prj.is_file():
        return
    try:
        text = prj.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return
    wkt = _clean_wkt(text)
    if wkt:
        meta["crs_wkt"] = wkt
        meta["crs_source"] = str(prj)


def _add_las_crs(header, meta: dict[str, Any]) -> None:
    """WKT CRS VLR on a new LAS 1.4 header (clouds read from PLY/NPZ/text with a CRS)."""
    wkt, _ = _crs_of(meta)
    if wkt is None:
        return
    from laspy.vlrs.known import WktCoordinateSystemVlr

    header.vlrs.append(WktCoordinateSystemVlr(wkt))
    header.global_encoding.wkt = True


# --------------------------------------------------------------------------- PLY

_PLY_TYPES = {np.dtype(t) for t in ("i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8")}

#: accepted values of ``write(..., ply_names=)``
PLY_NAMES = ("both", "plain", "cloudcompare")
#: CloudCompare's scalar-field prefix: a vertex property ``scalar_NAME`` loads as field NAME
PLY_SCALAR_PREFIX = "scalar_"
# vertex properties CloudCompare loads under their own name (case-insensitive): no copy needed
_CC_NATIVE = frozenset(
    ("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha", "diffuse_red",
     "diffuse_green", "diffuse_blue", "diffuse_alpha", "intensity", "scalar", "gray", "grey")
)
_CRS_COMMENT = "crs "
_EPSG_COMMENT = "crs_epsg "


def _ply_scalar_names(names: list[str], style: str) -> list[tuple[str, str]]:
    """(source name, written name) pairs of the non-coordinate vertex properties."""
    if style == "plain":
        return [(n, n) for n in names]
    taken = {n.lower() for n in names}
    out = []
    for n in names:
        low = n.lower()
        twin = PLY_SCALAR_PREFIX + n
        needs = low not in _CC_NATIVE and not low.startswith(PLY_SCALAR_PREFIX) and twin.lower() not in taken
        if style == "both" or not needs:
            out.append((n, n))
        if needs:
            out.append((n, twin))
    return out


def _ply_merge_scalar(attrs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], str]:
    """Plain names back from CloudCompare's ``scalar_NAME``: a copy of an existing property
    with equal values is dropped, one without a plain twin is renamed. Returns the
    attributes and the naming style found ("both", "cloudcompare" or "plain")."""
    out: dict[str, np.ndarray] = {}
    low = {k.lower() for k in attrs}
    dropped = renamed = 0
    for k, v in attrs.items():
        if k.lower().startswith(PLY_SCALAR_PREFIX) and len(k) > len(PLY_SCALAR_PREFIX):
            base = k[len(PLY_SCALAR_PREFIX):]
            if base in attrs:
                other = attrs[base]
                if other.shape == v.shape and other.dtype == v.dtype and np.array_equal(other, v):
                    dropped += 1
                    continue
            elif base.lower() not in low and base.lower() not in ("x", "y", "z"):
                out[base] = v
                renamed += 1
                continue
        out[k] = v
    style = "cloudcompare" if renamed and not dropped else ("both" if dropped else "plain")
    return out, style


def _ply_crs_comments(meta: dict[str, Any]) -> list[str]:
    wkt, epsg = _crs_of(meta)
    out = []
    if wkt is not None:
        out.append(_CRS_COMMENT + wkt)
    if epsg is not None:
        out.append(f"{_EPSG_COMMENT}{epsg}")
    return out


def _ply_split_comments(comments: list[str], meta: dict[str, Any]) -> list[str]:
    """Comments without the ``crs``/``crs_epsg`` lines, whose values go into ``meta``."""
    rest = []
    for c in comments:
        if c.startswith(_EPSG_COMMENT) and c[len(_EPSG_COMMENT):].strip().isdigit():
            meta["epsg"] = int(c[len(_EPSG_COMMENT):].strip())
        elif c.startswith(_CRS_COMMENT) and c[len(_CRS_COMMENT):].strip():
            meta["crs_wkt"] = c[len(_CRS_COMMENT):].strip()
        else:
            rest.append(c)
    return rest


_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}
_PLY_HEADER_MAX = 1 << 20


def _check_ply_header(p: Path) -> bool:
    """The element counts of a PLY header against the bytes after it: the reader allocates
    every declared row up front, so a corrupt count must not reach it. A binary row takes at
    least its fixed-size properties plus one count per list; a text row two bytes per
    property (a digit and a separator). Returns whether a binary file has list properties."""
    with open(p, "rb") as f:
        head = f.read(_PLY_HEADER_MAX)
    end = re.search(rb"(^|\n)end_header\r?\n", head)
    if end is None:
        raise InputError(f"{p}: corrupt PLY file (no 'end_header' line in the first {_PLY_HEADER_MAX} bytes)")
    body = p.stat().st_size - end.end()
    lines = head[: end.start()].decode("latin-1").splitlines()
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ") and len(ln.split()) > 1), None)
    text = fmt == "ascii"
    need = 0
    has_lists = False
    elements: list[list] = []
    for ln in lines:
        tok = ln.split()
        if not tok:
            continue
        if tok[0] == "element" and len(tok) == 3:
            try:
                count = int(tok[2])
            except ValueError:
                raise InputError(f"{p}: corrupt PLY header line {ln[:60]!r}") from None
            if count < 0:
                raise InputError(f"{p}: corrupt PLY header: element {tok[1]!r} has {count} rows")
            elements.append([tok[1], count, 0])
        elif tok[0] == "property" and elements:
            if len(tok) >= 5 and tok[1] == "list":
                has_lists = True
                size = 1 if text else _PLY_SIZES.get(tok[2], 1)
            else:
                size = 1 if text else _PLY_SIZES.get(tok[1] if len(tok) > 1 else "", 1)
            elements[-1][2] += 2 if text else size
    for name, count, row in elements:
        need += count * max(row, 1)
        if need > body:
            raise InputError(
                f"{p}: corrupt or truncated PLY file: element {name!r} announces {count} rows, "
                f"more than the {body} bytes after the header can hold"
            )
    return has_lists and not text


def _read_ply(p: Path) -> PointCloud:
    import plyfile

    with open(p, "rb") as f:
        head = f.read(3)
    if head != b"ply":
        raise InputError(f"{p}: not a PLY file (no 'ply' magic)")
    if _check_ply_header(p):
        # binary list lengths are read from the data: from memory, a corrupt length reads
        # what is there instead of allocating the length it announces
        import io as _bytes_io

        ply = plyfile.PlyData.read(_bytes_io.BytesIO(p.read_bytes()))
    else:
        ply = plyfile.PlyData.read(str(p))
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise InputError(f"{p}: PLY file has no 'vertex' element (elements: {', '.join(names) or 'none'})")
    v = ply["vertex"]
    data = v.data
    props = [pr.name for pr in v.properties]
    low = {n.lower(): n for n in props}
    if not all(c in low for c in ("x", "y", "z")):
        raise InputError(f"{p}: PLY vertex element has no x, y, z properties (has: {', '.join(props)})")
    xn = [low["x"], low["y"], low["z"]]
    xyz = np.empty((len(data), 3), np.float64)
    for i, n in enumerate(xn):
        xyz[:, i] = data[n]
    attrs = {}
    list_props = {}
    for pr in v.properties:
        if pr.name in xn:
            continue
        col = data[pr.name]
        if isinstance(pr, plyfile.PlyListProperty):
            list_props[pr.name] = (pr.len_dtype, pr.val_dtype)
            attrs[pr.name] = np.asarray(col)
        else:
            attrs[pr.name] = np.array(col).astype(np.dtype(col.dtype).newbyteorder("="))
    attrs, style = _ply_merge_scalar(attrs)
    meta: dict[str, Any] = {}
    comments = _ply_split_comments(list(ply.comments), meta)
    meta.update({
        "format": "ply",
        "ply_text": bool(ply.text),
        "ply_byte_order": ply.byte_order,
        "ply_names": style,
        "ply_comments": comments,
        "ply_obj_info": list(ply.obj_info),
        "ply_xyz_names": xn,
        "ply_xyz_dtype": [np.dtype(data[n].dtype).newbyteorder("=").str for n in xn],
        "ply_vertex_comments": list(getattr(v, "comments", [])),
        "ply_list_properties": list_props,
        "ply_other_elements": [e for e in ply.elements if e.name != "vertex"],
    })
    return PointCloud(xyz=xyz, attributes=attrs, meta=meta)


def _ply_dtype(a: np.ndarray, name: str) -> tuple[np.dtype, np.ndarray]:
    if a.dtype == bool:
        a = a.astype(np.uint8)
    dt = np.dtype(a.dtype).newbyteorder("=")
    if dt in _PLY_TYPES:
        return dt, a
    if np.issubdtype(dt, np.integer):
        for cand in ("i4", "u4"):
            if _fits(a, np.dtype(cand)):
                return np.dtype(cand), a.astype(cand)
        return np.dtype("f8"), a.astype("f8")
    if np.issubdtype(dt, np.floating):
        return np.dtype("f8"), a.astype("f8")
    raise InputError(f"cloud.attributes[{name!r}]: dtype {a.dtype} cannot be stored in PLY")


def _write_ply(tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, ascii_,
               names: str = "both") -> None:
    import plyfile

    meta = cloud.meta if cloud.meta.get("format") == "ply" else {}
    n = len(cloud)
    xn = meta.get("ply_xyz_names", ["x", "y", "z"])
    xdt = meta.get("ply_xyz_dtype", ["f8", "f8", "f8"])
    fields: list[tuple] = []
    cols: list[tuple[str, np.ndarray]] = []
    for i in range(3):
        dt = np.dtype(xdt[i])
        fields.append((xn[i], dt))
        cols.append((xn[i], cloud.xyz[:, i].astype(dt)))
    list_props = meta.get("ply_list_properties", {})
    scalars: dict[str, np.ndarray] = {}
    for name, arr in attrs.items():
        a = np.asarray(arr)
        if name in list_props or a.dtype == object:
            fields.append((name, object))
            cols.append((name, a))
            continue
        if a.ndim == 2:
            for j in range(a.shape[1]):
                scalars[f"{name}_{j}"] = np.ascontiguousarray(a[:, j])
            continue
        scalars[name] = a
    converted = {name: _ply_dtype(a, name) for name, a in scalars.items()}
    for src, written in _ply_scalar_names(list(scalars), names):
        dt, c = converted[src]
        fields.append((written, dt))
        cols.append((written, c))
    if len({f[0] for f in fields}) != len(fields):
        dup = sorted({f[0] for f in fields if [g[0] for g in fields].count(f[0]) > 1})
        raise InputError(f"cloud.attributes: PLY property names clash: {', '.join(dup)}")
    arr = np.empty(n, dtype=fields)
    for name, c in cols:
        arr[name] = c
    len_types = {k: v[0] for k, v in list_props.items()}
    val_types = {k: v[1] for k, v in list_props.items()}
    for name, dt in fields:
        if dt is object and name not in list_props:
            raise InputError(f"cloud.attributes[{name!r}]: object arrays cannot be stored in PLY")
    el = plyfile.PlyElement.describe(arr, "vertex", len_types=len_types, val_types=val_types,
                                     comments=meta.get("ply_vertex_comments", []))
    text = bool(meta.get("ply_text", False)) if ascii_ is None else bool(ascii_)
    elements = [el] + list(meta.get("ply_other_elements", []))
    comments = [c for c in meta.get("ply_comments", [])
                if not (c.startswith(_CRS_COMMENT) or c.startswith(_EPSG_COMMENT))]
    comments += _ply_crs_comments(cloud.meta)
    ply = plyfile.PlyData(elements, text=text, byte_order="<" if not text else "=",
                          comments=comments, obj_info=meta.get("ply_obj_info", []))
    with open(tmp, "wb") as f:
        ply.write(f)


# --------------------------------------------------------------------------- NPY / NPZ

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
    header_len = struct.unpack_from("<H", start, 8)[0] if start[6] == 1 else struct.unpack_from("<I", start.ljust(12, b"\0"), 8)[0]
    if header_len > available:
        raise InputError(f"{what}: corrupt NPY header (length {header_len}, beyond the {available} bytes)")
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
        raise InputError(f"{what}: holds Python objects (dtype {dtype}), which are not read (no pickles)")
    if declared > available:
        raise InputError(
            f"{what}: corrupt or truncated NPY data: the header announces shape {shape} of {dtype} "
            f"({declared} bytes) but only {available} bytes follow"
        )


def _read_npy(p: Path) -> PointCloud:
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


def _from_named(arrays: dict[str, np.ndarray], p: Path, fmt: str, meta: dict[str, Any]) -> PointCloud:
    low = {k.lower(): k for k in arrays}
    xyz = None
    keys: Any = None
    for k in _XYZ_KEYS:
        if k in low:
            a = np.asarray(arrays[low[k]])
            if a.ndim == 2 and a.shape[1] == 3:
                xyz, keys = a, low[k]
                break
    if xyz is None and all(c in low for c in ("x", "y", "z")):
        cols = [np.asarray(arrays[low[c]]) for c in ("x", "y", "z")]
        if all(c.ndim == 1 and len(c) == len(cols[0]) for c in cols):
            xyz = np.stack(cols, 1)
            keys = [low["x"], low["y"], low["z"]]
    if xyz is None:
        raise InputError(
            f"{p}: no coordinates found: expected an (N, 3) array named one of {', '.join(_XYZ_KEYS)}, "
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
    meta.update({"format": fmt, "npz_xyz_keys": keys, "npz_xyz_dtype": xyz.dtype.str, "npz_extra": extra})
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


def _read_npz(p: Path) -> PointCloud:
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


def _write_npz(tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii) -> None:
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
    wkt, epsg = _crs_of(cloud.meta)
    if wkt is not None and _NPZ_CRS_WKT not in out:
        out[_NPZ_CRS_WKT] = np.array(wkt)
    if epsg is not None and _NPZ_CRS_EPSG not in out:
        out[_NPZ_CRS_EPSG] = np.array(epsg, np.int64)
    with open(tmp, "wb") as f:
        np.savez(f, **out)


def _columns(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> tuple[list[str], list[np.ndarray]]:
    names, cols = ["x", "y", "z"], [cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]]
    for k, v in attrs.items():
        a = np.asarray(v)
        if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
            raise InputError(f"cloud.attributes[{k!r}]: dtype {a.dtype} cannot be written as a column")
        if a.ndim == 1:
            names.append(k)
            cols.append(a)
        else:
            a2 = a.reshape(len(a), -1)
            for j in range(a2.shape[1]):
                names.append(f"{k}_{j}")
                cols.append(a2[:, j])
    return names, cols


def _write_npy(tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii) -> None:
    if cloud.meta.get("npy_structured"):
        names, cols = _columns(cloud, attrs)
        arr = np.empty(len(cloud), dtype=[(nm, c.dtype) for nm, c in zip(names, cols)])
        for nm, c in zip(names, cols):
            arr[nm] = c
    else:
        names, cols = _columns(cloud, attrs)
        dt = np.dtype(cloud.meta.get("npy_dtype", "f8")) if cloud.meta.get("format") == "npy" else np.dtype("f8")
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
    return bool(np.array_equal(c.astype(dt).astype(c.dtype), c))


# --------------------------------------------------------------------------- KITTI .bin


def _read_kitti(p: Path) -> PointCloud:
    size = p.stat().st_size
    if size % 16:
        raise InputError(f"{p}: not a KITTI .bin file (size {size} is not a multiple of 16 bytes = 4 float32)")
    a = np.fromfile(str(p), dtype="<f4").reshape(-1, 4)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{p}: KITTI .bin holds non-finite values (not a float32 x, y, z, intensity file?)")
    return PointCloud(xyz=a[:, :3].astype(np.float64), attributes={"intensity": a[:, 3].copy()},
                      meta={"format": "kitti"})


def _write_kitti(tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii) -> None:
    extra = [k for k in attrs if k != "intensity"]
    if extra:
        raise InputError(
            f"KITTI .bin holds only x, y, z, intensity; cannot store {', '.join(extra)} "
            "(write .laz, .ply, .npz or .csv instead)"
        )
    inten = np.asarray(attrs.get("intensity", np.zeros(len(cloud))), np.float32)
    out = np.empty((len(cloud), 4), "<f4")
    out[:, :3] = cloud.xyz
    out[:, 3] = inten
    out.tofile(str(tmp))


# --------------------------------------------------------------------------- text

_BLOCK = 1 << 24  # bytes parsed per np.fromstring call
_TEXT_MAX_COLUMNS = 1024  # every column becomes an attribute: a wider "point file" is not one
_COMMENT = (b"#", b"//", b"%")


def _is_number(tok: bytes) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _split(line: bytes, delim: bytes | None) -> list[bytes]:
    if delim is None:
        return line.split()
    return [t.strip() for t in line.split(delim)]


def _detect_delim(line: bytes) -> bytes | None:
    for d in (b",", b";", b"\t"):
        if d in line:
            return d if d != b"\t" else None
    return None


def _read_text(p: Path) -> PointCloud:
    data = p.read_bytes()
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data[:4096]:
        raise InputError(f"{p}: not a text point file (binary content)")
    pos, lineno = 0, 0
    comment_names: list[str] | None = None
    names: list[str] | None = None
    n_total = len(data)
    first: bytes | None = None
    while pos < n_total:
        nl = data.find(b"\n", pos)
        end = n_total if nl < 0 else nl
        line = data[pos:end].strip()
        lineno += 1
        nxt = end + 1
        if not line:
            pos = nxt
            continue
        if line.startswith(_COMMENT):
            body = line.lstrip(b"#/%").strip()
            comment_names = [t.decode("utf-8", "replace") for t in _split(body, _detect_delim(body)) if t]
            pos = nxt
            continue
        toks = _split(line, _detect_delim(line))
        if names is None and not all(_is_number(t) for t in toks if t):
            names = [t.decode("utf-8", "replace").strip("\"'") for t in toks]
            pos = nxt
            continue
        if len(toks) == 1 and _is_number(toks[0]) and names is None and first is None:
            # .pts style: a point count line before the data
            nl2 = data.find(b"\n", nxt)
            nline = data[nxt: n_total if nl2 < 0 else nl2].strip()
            if len(_split(nline, _detect_delim(nline))) >= 3:
                pos = nxt
                continue
        first = line
        break
    if first is None:
        if names is not None and len(names) >= 3:  # a header and no rows: an empty cloud
            names = _dedupe(names)
            low = [nm.lower().lstrip("/") for nm in names]
            xi = [low.index(c) for c in ("x", "y", "z")] if all(c in low for c in ("x", "y", "z")) else [0, 1, 2]
            delim0 = b"," if b"," in data else (b";" if b";" in data else None)
            return PointCloud(
                xyz=np.zeros((0, 3)),
                attributes={nm: np.zeros(0) for j, nm in enumerate(names) if j not in xi},
                meta={"format": "text", "text_delimiter": delim0.decode() if delim0 else " ", "text_header": True,
                      "text_columns": names, "text_xyz_names": [names[j] for j in xi]},
            )
        raise InputError(f"{p}: no numeric data lines found")
    delim = _detect_delim(first)
    ncols = len(_split(first, delim))
    if ncols > _TEXT_MAX_COLUMNS:
        raise InputError(f"{p}: line {lineno}: {ncols} columns; a point file has at most {_TEXT_MAX_COLUMNS}")
    if ncols < 3:
        raise InputError(f"{p}: line {lineno}: expected at least 3 columns (x y z), got {ncols}")
    if names is not None and len(names) != ncols:
        raise InputError(f"{p}: the header names {len(names)} columns but the data has {ncols}")
    if names is None and comment_names is not None and len(comment_names) == ncols and not all(
        _is_number(t.encode()) for t in comment_names
    ):
        names = comment_names
    table = None
    if delim is not None:
        table = bytes.maketrans(delim, b" ")
    body = data[pos:]
    del data
    parts = []
    start = 0
    line_base = lineno - 1  # lines before the first data line
    nb = len(body)
    while start < nb:
        end = min(start + _BLOCK, nb)
        if end < nb:
            cut = body.rfind(b"\n", start, end)
            end = cut + 1 if cut >= start else (body.find(b"\n", end) + 1 or nb)
        block = body[start:end]
        if table is not None:
            block = block.translate(table)
        vals = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", DeprecationWarning)
                vals = np.fromstring(block, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            vals = None
        if vals is None:
            _text_diagnose(p, block, ncols, line_base, True)
        _check_row_lengths(p, block, ncols, line_base)
        parts.append(vals)
        line_base += block.count(b"\n")
        start = end
    vals = np.concatenate(parts) if parts else np.zeros(0)
    if vals.size % ncols:
        raise InputError(f"{p}: ragged rows: {vals.size} values are not a multiple of {ncols} columns")
    M = vals.reshape(-1, ncols)
    had_header = names is not None
    if names is None:
        names = ["x", "y", "z"] + [f"col{i}" for i in range(3, ncols)]
    names = _dedupe(names)
    low = [nm.lower().lstrip("/") for nm in names]
    if all(c in low for c in ("x", "y", "z")):
        xi = [low.index("x"), low.index("y"), low.index("z")]
    else:
        xi = [0, 1, 2]
    xyz = M[:, xi]
    attrs = {nm: np.ascontiguousarray(M[:, j]) for j, nm in enumerate(names) if j not in xi}
    meta = {
        "format": "text",
        "text_delimiter": delim.decode() if delim is not None else ("\t" if b"\t" in first else " "),
        "text_header": had_header,
        "text_columns": names,
        "text_xyz_names": [names[j] for j in xi],
    }
    return PointCloud(xyz=xyz, attributes=attrs, meta=meta)


_SEP_BYTES = np.zeros(256, bool)
for _c in b" \t\r\n\x0b\x0c":
    _SEP_BYTES[_c] = True


def _check_row_lengths(p: Path, block: bytes, ncols: int, line_base: int) -> None:
    """Every non-blank line of a (delimiter-translated) block has ``ncols`` tokens
    (vectorised token count per line)."""
    b = np.frombuffer(block, np.uint8)
    if b.size == 0:
        return
    sep = _SEP_BYTES[b]
    start = ~sep
    start[1:] &= sep[:-1]
    ends = np.flatnonzero(b == 10)
    if ends.size == 0 or ends[-1] != b.size - 1:
        ends = np.append(ends, b.size - 1)
    cs = np.cumsum(start, dtype=np.int64)[ends]
    per_line = np.diff(cs, prepend=0)
    bad = np.flatnonzero((per_line != 0) & (per_line != ncols))
    if bad.size:
        ln = int(bad[0])
        raise InputError(f"{p}: line {line_base + ln + 1}: expected {ncols} values, got {int(per_line[ln])}")


def _dedupe(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for i, nm in enumerate(names):
        nm = nm or f"col{i}"
        if nm in seen:
            seen[nm] += 1
            nm = f"{nm}_{seen[nm]}"
        else:
            seen[nm] = 0
        out.append(nm)
    return out


def _text_diagnose(p: Path, block: bytes, ncols: int, line_base: int, parse_failed: bool) -> None:
    """Slow path: find the first bad line of a block that failed the fast parse."""
    for i, line in enumerate(block.split(b"\n")):
        s = line.strip()
        if not s:
            continue
        toks = s.split()
        if len(toks) != ncols:
            raise InputError(
                f"{p}: line {line_base + i + 1}: expected {ncols} values, got {len(toks)} ({s[:80].decode('utf-8', 'replace')!r})"
            )
        for t in toks:
            if not _is_number(t):
                raise InputError(
                    f"{p}: line {line_base + i + 1}: cannot parse {t[:40].decode('utf-8', 'replace')!r} as a number"
                )
    if parse_failed:
        raise InputError(f"{p}: cannot parse the numeric data")


def _float_format(c: np.ndarray) -> str:
    """Shortest fixed-point format ``%.<d>f`` that reproduces every value of the column
    exactly, else ``%r`` (shortest round-trip repr).

    With I = rint(v * 10**d): if I / 10**d (one correctly rounded division of exact
    operands) equals v, then v * 10**d is within an ulp of the integer I, so "%.<d>f"
    prints exactly I / 10**d, which parses back to v.
    """
    if c.size == 0:
        return "%r"
    v = c.astype(np.float64)
    if not np.all(np.isfinite(v)):
        return "%r"
    big = np.abs(v).max()
    for d in range(0, 11):
        p10 = 10.0 ** d
        if big * p10 >= 2.0**53:
            break
        if np.array_equal(np.rint(v * p10) / p10, v):
            return f"%.{d}f"
    return "%r"


def _write_text(tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii) -> None:
    names, cols = _columns(cloud, attrs)
    src_text = cloud.meta.get("format") == "text"
    if src_text:
        delim = cloud.meta.get("text_delimiter", " ")
        header = bool(cloud.meta.get("text_header", True))
        xyzn = cloud.meta.get("text_xyz_names")
        if xyzn:
            names[:3] = xyzn
    else:
        delim = "," if target.suffix.lower() == ".csv" else " "
        header = True
    if delim == "\t":
        delim = "\t"
    fmts = []
    for c in cols:
        if np.issubdtype(c.dtype, np.integer) or c.dtype == bool:
            if c.size and (np.abs(c.astype(np.float64)).max() > 2**53):
                raise InputError("cloud.attributes: integer values beyond 2**53 cannot be written as text")
            fmts.append("%d")
        else:
            fmts.append(_float_format(c))
    row = delim.join(fmts) + "\n"
    ncol = len(cols)
    step = 200_000
    with open(tmp, "w", newline="\n") as f:
        if header:
            f.write(delim.join(names) + "\n")
        for s in range(0, len(cloud), step):
            M = np.empty((min(step, len(cloud) - s), ncol), np.float64)
            for j, c in enumerate(cols):
                M[:, j] = c[s: s + step]
            flat = M.ravel().tolist()
            k = len(M)
            f.write((row * k) % tuple(flat))


_READERS = {
    "las": _read_las,
    "laz": _read_las,
    "ply": _read_ply,
    "npy": _read_npy,
    "npz": _read_npz,
    "text": _read_text,
    "kitti": _read_kitti,
}
_WRITERS = {
    "las": _write_las,
    "laz": _write_las,
    "ply": _write_ply,
    "npy": _write_npy,
    "npz": _write_npz,
    "text": _write_text,
    "kitti": _write_kitti,
}
