"""read / write / iter_chunks: the format chosen by suffix (or ``format=``), the file
checks common to every format, the atomic rename and the errors of a failed write."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import check_count
from .atomic import commit, discard, failure_reason, partial_path
from .cloud import (
    PathLike,
    PointCloud,
    apply_labels,
    as_path,
    check_field,
    check_superpoints,
    with_labels,
)
from .crs import PRJ_FORMATS, read_prj, write_prj
from .formats import check_format, detect_format
from .kitti import check_kitti, read_kitti, write_kitti
from .las import iter_las_chunks, read_las
from .las_write import check_las, write_las
from .npy import check_npy, check_npz, read_npy, read_npz, write_npy, write_npz
from .ply import PLY_NAMES, check_ply, read_ply, write_ply
from .text import check_text, read_text, write_text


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
    p = as_path(path)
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
    fmt = check_format(format) if format is not None else detect_format(p)
    reader = READERS[fmt]
    try:
        cloud = reader(p)
    except InputError:
        raise
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - every backend error becomes a clear InputError
        raise InputError(
            f"{p}: cannot read as {fmt.upper()} ({type(exc).__name__}: {exc})"
        ) from None
    _check_finite_xyz(cloud, p)
    cloud.meta.setdefault("format", fmt)
    cloud.meta["path"] = str(p)
    if fmt not in ("las", "laz"):
        read_prj(p, cloud.meta)
    return apply_labels(cloud, labels, p)


def _check_finite_xyz(cloud: PointCloud, p: Path) -> None:
    bad = ~np.isfinite(cloud.xyz).all(axis=1)
    if bad.any():
        raise InputError(
            f"{p}: {int(bad.sum())} point(s) have NaN or infinite coordinates "
            f"(first at point {int(np.argmax(bad))})"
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
    p, fmt, attrs, fieldname = _prepare(path, cloud, superpoints, field, format, ply_names)
    sp = attrs.get(fieldname) if superpoints is not None else None
    tmp = partial_path(p)
    try:
        if fmt == "ply":
            write_ply(
                tmp,
                p,
                cloud,
                attrs,
                fieldname if sp is not None else None,
                fmt,
                ascii,
                names=ply_names,
            )
        else:
            WRITERS[fmt](tmp, p, cloud, attrs, fieldname if sp is not None else None, fmt, ascii)
        commit(tmp, p)
        if fmt in PRJ_FORMATS:
            write_prj(p, cloud.meta)
    except InputError:
        discard(tmp)
        raise
    except MemoryError:
        discard(tmp)
        raise
    except Exception as exc:  # noqa: BLE001 - backend errors become a clear InputError
        reason = failure_reason(exc, tmp)
        discard(tmp)
        if reason:  # a full disk or a file size limit, also when seen through the LAZ compressor
            raise InputError(f"{p}: cannot write ({reason})") from None
        raise InputError(
            f"{p}: cannot write as {fmt.upper()} ({type(exc).__name__}: {exc})"
        ) from None
    except BaseException:
        discard(tmp)
        raise
    return p


def _prepare(path, cloud, superpoints, field, format, ply_names):
    """The checks of :func:`write` before any format code: (path, format, attributes to
    write with the ids under ``field`` when ``superpoints`` is not None, field)."""
    p = as_path(path)
    if not isinstance(cloud, PointCloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
    fieldname = check_field(field)
    if ply_names not in PLY_NAMES:
        raise InputError(f"ply_names: expected one of {', '.join(PLY_NAMES)}, got {ply_names!r}")
    sp = check_superpoints(superpoints, len(cloud))
    fmt = check_format(format) if format is not None else detect_format(p, head=b"")
    if fmt == "las" and p.suffix.lower() == ".laz":
        fmt = "laz"
    if not p.parent.exists():
        raise InputError(f"{p}: directory {p.parent} does not exist")
    attrs = with_labels(cloud)
    if sp is not None:
        for k in attrs:
            if k == fieldname:
                continue
            if k.lower() == fieldname.lower():
                raise InputError(f"field: {fieldname!r} clashes with the existing field {k!r}")
        attrs[fieldname] = sp
    return p, fmt, attrs, fieldname


def check_writable(
    path: PathLike,
    cloud: PointCloud,
    *,
    superpoints: bool = True,
    field: str = "superpoint",
    extra_fields: Iterable[str] = (),
    format: str | None = None,
    ply_names: str = "both",
) -> Path:
    """Refuse, before any work, what :func:`write` (or :class:`LasWriter`) would refuse when
    writing ``cloud`` to ``path`` after a segmentation: raises the InputError the writer
    would raise, writes nothing, returns the path.

    ``superpoints``: the ids will be written as ``field`` (uint32); ``extra_fields``: names
    of further uint32 fields the run adds (nested levels ``superpoint_0``, ...). Checked:
    the format, the folder, field names (identifiers; LAS extra dimensions of at most 32
    characters; PLY names and CRS WKT in ASCII, without blanks), clashes between names,
    dtypes each format can store, 64-bit integers a format cannot hold exactly (PLY, text),
    LAZ waveform fields of point formats 9 and 10, coordinates beyond the LAS scale, and
    what KITTI .bin cannot hold. Values are checked on the points of ``cloud``: for a
    streamed run pass its first chunk (:class:`LasWriter` checks every chunk again).
    """
    if not isinstance(cloud, PointCloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
    n = len(cloud)
    ids = np.zeros(n, np.uint32) if superpoints else None
    extra = [check_field(nm) for nm in extra_fields]
    if extra:
        cloud = PointCloud(
            cloud.xyz,
            {**cloud.attributes, **{nm: np.zeros(n, np.uint32) for nm in extra}},
            cloud.labels,
            cloud.meta,
            cloud.las_xyz,
        )
    p, fmt, attrs, _ = _prepare(path, cloud, ids, field, format, ply_names)
    CHECKS[fmt](p, cloud, attrs, fmt, ply_names)
    return p


def iter_chunks(
    path: PathLike, chunk_size: int = 1_000_000, *, labels: str | None = None
) -> Iterator[PointCloud]:
    """Iterate over a file in clouds of at most ``chunk_size`` points.

    LAS/LAZ files are streamed (laspy chunk iterator: memory bounded by the chunk);
    other formats are read once and sliced.
    """
    check_count(chunk_size, "chunk_size")
    p = as_path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    fmt = detect_format(p)
    if fmt not in ("las", "laz"):
        cloud = read(p, labels=labels)
        for s in range(0, len(cloud), int(chunk_size)):
            yield cloud.subset(slice(s, s + int(chunk_size)))
        return
    yield from iter_las_chunks(p, int(chunk_size), fmt, labels=labels)


CHECKS = {
    "las": lambda p, cloud, attrs, fmt, _names: check_las(p, cloud, attrs, fmt),
    "laz": lambda p, cloud, attrs, fmt, _names: check_las(p, cloud, attrs, fmt),
    "ply": lambda p, cloud, attrs, fmt, names: check_ply(cloud, attrs, names),
    "npy": lambda p, cloud, attrs, fmt, _names: check_npy(cloud, attrs),
    "npz": lambda p, cloud, attrs, fmt, _names: check_npz(cloud, attrs),
    "text": lambda p, cloud, attrs, fmt, _names: check_text(cloud, attrs),
    "kitti": lambda p, cloud, attrs, fmt, _names: check_kitti(cloud, attrs),
}
READERS = {
    "las": read_las,
    "laz": read_las,
    "ply": read_ply,
    "npy": read_npy,
    "npz": read_npz,
    "text": read_text,
    "kitti": read_kitti,
}
WRITERS = {
    "las": write_las,
    "laz": write_las,
    "ply": write_ply,
    "npy": write_npy,
    "npz": write_npz,
    "text": write_text,
    "kitti": write_kitti,
}
