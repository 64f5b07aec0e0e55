"""LAS / LAZ writing: the header planned from the source (or a new LAS 1.4 one), extra
dimensions for new fields, the untiled writer and :class:`LasWriter` for chunked output."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .atomic import commit, discard, failure_reason, partial_path
from .cloud import (
    PathLike,
    PointCloud,
    as_path,
    check_field,
    check_superpoints,
    fits_dtype,
    with_labels,
)
from .crs import crs_of
from .formats import detect_format
from .las import las_records, laz_backend, xyz_recomputable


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
    raise InputError(
        f"attribute of shape {a.shape} cannot be stored in LAS extra bytes "
        "(at most 3 values per point)"
    )


def _drop_copc_records(header) -> None:
    """Remove the COPC info/hierarchy records of a header read from a COPC file.

    They describe the octree layout of the source file; the output keeps the points in the
    input order (a plain LAS/LAZ file, which laspy writes and every COPC reader's fallback
    reads), so they would be wrong there.
    """
    header.vlrs = type(header.vlrs)([v for v in header.vlrs if getattr(v, "user_id", "") != "copc"])
    if getattr(header, "evlrs", None):
        header.evlrs = type(header.evlrs)(
            [v for v in header.evlrs if getattr(v, "user_id", "") != "copc"]
        )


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
                fits = fits_dtype(a, np.dtype(np.int64)) and (
                    a.size == 0 or (a.min() >= 0 and a.max() < 2**bits)
                )
            else:
                fits = fits_dtype(a, dt)
            if a.ndim == 1 and fits:
                target[name] = name
                continue
            dim = f"{name}_value"  # incompatible values (e.g. float intensity) kept as extra bytes
        if len(dim) > 32:
            raise InputError(
                f"cloud.attributes: LAS field names have at most 32 characters, got {dim!r}"
            )
        target[name] = dim
        if dim in existing:
            continue
        t, _ = _las_type(a)
        new_extra.append((dim, t))
        existing.add(dim)
    if new_extra:
        if header.version.minor < 4:
            # the header alone (no points: LasData(header) would allocate and convert
            # point_count zero records)
            empty = laspy.ScaleAwarePointRecord.zeros(0, header=header)
            header = laspy.convert(laspy.LasData(header, points=empty),
                                   file_version="1.4").header
        header.add_extra_dims([laspy.ExtraBytesParams(name=nm, type=t) for nm, t in new_extra])
    return header, target


def _las_data(
    header,
    cloud: PointCloud,
    attrs: dict[str, np.ndarray],
    target: dict[str, str],
    scaled,
    *,
    fixed_offset: bool = False,
):
    import laspy

    las = laspy.LasData(header)
    las.points = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header)
    std = set(header.point_format.standard_dimension_names)
    ints = _las_ints(las.header, cloud, fixed_offset=fixed_offset)
    las.X, las.Y, las.Z = ints
    for name, dim in target.items():
        _set_dim(las, header, std, scaled, dim, name, attrs[name])
    return las


def _set_dim(las, header, std, scaled, dim: str, name: str, values) -> None:
    """Store attribute ``name`` as dimension ``dim`` of ``las``."""
    a = np.asarray(values)
    if a.dtype == bool:
        a = a.astype(np.uint8)
    elif (
        dim == name
        and dim in std
        and np.issubdtype(a.dtype, np.floating)
        and not _las_float_dim(header, dim)
    ):
        a = a.astype(np.int64)  # whole numbers read from a text file (checked by _las_plan)
    if dim in scaled and not np.issubdtype(a.dtype, np.floating):
        las.points.array[dim] = a  # stored integers of a scaled extra dimension
    else:
        las[dim] = a


def _same_memory(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a`` is exactly the array view ``b`` (same bytes, layout and dtype)."""
    ia, ib = a.__array_interface__, b.__array_interface__
    return (
        a.dtype == b.dtype
        and a.shape == b.shape
        and a.strides == b.strides
        and ia["data"][0] == ib["data"][0]
    )


def _same_values(a: np.ndarray, stored: np.ndarray) -> bool:
    """Whether writing ``a`` over the field ``stored`` would leave its bytes unchanged."""
    if _same_memory(a, stored):
        return True
    if a.dtype != stored.dtype or a.shape != stored.shape:
        return False
    if a.dtype.kind == "f":  # bytes, not values: -0.0 and NaN payloads
        u = np.dtype(f"u{a.dtype.itemsize}")
        return bool(np.array_equal(a.view(u), stored.view(u)))
    return bool(np.array_equal(a, stored))


def _las_data_from_records(header, cloud: PointCloud, attrs, target, scaled):
    """The output records started from a copy of the source records the cloud was read
    from (:func:`las_records`), with only the fields that differ from them written (the new
    superpoint field, changed attributes, moved coordinates): the same point data as
    :func:`_las_data` builds from zeros, without rebuilding every field. None when the
    records cannot be used (a cloud not read from LAS, a changed point layout, a source
    field the output does not write)."""
    import laspy

    raw = las_records(cloud)
    src = cloud.meta.get("las_header")
    if raw is None or src is None or cloud.meta.get("format") not in ("las", "laz"):
        return None
    pf = header.point_format
    old, new = raw.dtype, pf.dtype()
    if old.names is None or sum(old[n].itemsize for n in old.names) != old.itemsize:
        return None  # padding bytes: the writer would zero them
    for n in old.names:
        if n not in new.names or new.fields[n][:2] != old.fields[n][:2]:
            return None
    src_dims = [d for d in src.point_format.dimension_names if d not in ("X", "Y", "Z")]
    if int(src.point_format.id) != int(pf.id) or any(target.get(d) != d for d in src_dims):
        return None
    n_pts = len(raw)
    out = np.zeros(n_pts, new)
    out.view(np.uint8).reshape(n_pts, new.itemsize)[:, : old.itemsize] = raw.view(
        np.uint8
    ).reshape(n_pts, old.itemsize)
    las = laspy.LasData(header)
    las.points = laspy.ScaleAwarePointRecord(out, pf, header.scales, header.offsets)
    sc = np.asarray(header.scales, np.float64)
    of = np.asarray(header.offsets, np.float64)
    src_sc = np.asarray(src.scales, np.float64)
    src_of = np.asarray(src.offsets, np.float64)
    moved = not (np.array_equal(sc, src_sc) and np.array_equal(of, src_of))
    if not xyz_recomputable(sc, of) and cloud.las_xyz is None:
        moved = True  # the integers are recomputed from xyz, as _las_data does
    if not moved:
        with np.errstate(over="ignore", invalid="ignore"):
            for i, c in enumerate("XYZ"):  # what the reader computed from these integers
                back = np.multiply(out[c], sc[i])
                back += of[i]
                if not np.array_equal(back, cloud.xyz[:, i]):
                    moved = True
                    break
                del back
    if moved:
        las.X, las.Y, las.Z = _las_ints(las.header, cloud)
    std = set(pf.standard_dimension_names)
    whole = set(old.names)
    same_bits = _unchanged_bit_fields(raw, int(pf.id), attrs, target)
    for name, dim in target.items():
        a = np.asarray(attrs[name])
        if dim == name and dim in whole and _same_values(a, raw[dim]):
            continue  # (the attributes read are views of raw: the same memory, no pass)
        if dim == name and dim in same_bits:
            continue
        _set_dim(las, header, std, scaled, dim, name, a)
    return las


def _unchanged_bit_fields(raw: np.ndarray, pf_id: int, attrs, target) -> set[str]:
    """The sub-byte fields (return_number, flags, ...) whose attributes, packed into their
    byte, give back that byte of ``raw`` exactly (one read of each byte field, not one
    unpacking per sub-field); only bytes whose bits the sub-fields cover entirely."""
    from laspy.point import dims as ldims

    same: set[str] = set()
    for byte_name, subs in ldims.COMPOSED_FIELDS[pf_id].items():
        if byte_name not in raw.dtype.names:
            continue
        dt = raw.dtype[byte_name]
        packed = np.zeros(len(raw), dt)
        cover = 0
        for sf in subs:
            a = attrs.get(sf.name)
            if target.get(sf.name) != sf.name or a is None:
                break
            a = np.asarray(a)
            mask = int(sf.mask)
            lsb = (mask & -mask).bit_length() - 1
            # _las_plan targets a sub-field under its own name only when 0 <= a < 2**bits
            if a.dtype.kind not in "biu" or a.shape != packed.shape:
                break
            packed |= np.left_shift(a.astype(dt), lsb, dtype=dt)
            cover |= mask
        else:
            if cover == (1 << (8 * dt.itemsize)) - 1 and np.array_equal(packed, raw[byte_name]):
                same.update(sf.name for sf in subs)
    return same


def _las_float_dim(header, name: str) -> bool:
    import laspy

    return header.point_format.dimension_by_name(name).kind == laspy.DimensionKind.FloatingPoint


def write_las(
    tmp: Path,
    target_path: Path,
    cloud: PointCloud,
    attrs: dict[str, np.ndarray],
    spfield,
    fmt: str,
    _ascii,
) -> None:
    header, target = _las_plan(cloud, attrs)
    _check_laz_waveform(header, fmt, attrs, target, target_path)
    scaled = (
        cloud.meta.get("las_scaled_extra", {}) if cloud.meta.get("las_header") is not None else {}
    )
    las = _las_data_from_records(header, cloud, attrs, target, scaled)
    if las is None:
        las = _las_data(header, cloud, attrs, target, scaled)
    compress = fmt == "laz"
    with open(tmp, "wb") as f:
        las.write(f, do_compress=compress, laz_backend=laz_backend() if compress else None)


def check_las(path: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], fmt: str) -> None:
    """Raise the InputError that :func:`write_las` would raise for these attributes (field
    names, types, waveform fields in LAZ, coordinates beyond the scale), without writing."""
    header, target = _las_plan(cloud, attrs)
    _check_laz_waveform(header, fmt, attrs, target, path)
    _las_ints(header, cloud)


#: the point format 9/10 fields that laspy + lazrs do not give back from LAZ (issue 23)
LAZ_INEXACT_WAVEFORM = (
    "wavepacket_offset",
    "wavepacket_size",
    "return_point_wave_location",
    "x_t",
    "y_t",
    "z_t",
)


def _check_laz_waveform(header, fmt: str, attrs: dict[str, np.ndarray], target, path) -> None:
    """LAZ output of point formats 9 and 10 with waveform values: laspy 2.7 + lazrs change
    them on compression (``laspy.read(f).write("x.laz")`` alone does), so they are refused;
    zeros (no waveforms) come back exactly."""
    pf = int(header.point_format.id)
    if fmt != "laz" or pf not in (9, 10):
        return
    bad = [
        name
        for name, dim in target.items()
        if dim in LAZ_INEXACT_WAVEFORM and np.any(np.asarray(attrs[name]) != 0)
    ]
    if bad:
        raise InputError(
            f"{path}: LAZ cannot hold the waveform fields of point format {pf} exactly "
            f"(laspy/lazrs compression changes {', '.join(bad)}); write a .las file instead"
        )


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

    def __init__(
        self,
        path: PathLike,
        template: PointCloud,
        *,
        superpoints: bool = True,
        field: str = "superpoint",
    ) -> None:
        import laspy

        p = as_path(path)
        fmt = detect_format(p, head=b"")
        if fmt not in ("las", "laz"):
            raise InputError(
                f"{p}: LasWriter writes .las or .laz files, got {p.suffix or 'no extension'!r}"
            )
        if not isinstance(template, PointCloud):
            raise InputError(
                f"template: expected an overseg.io.PointCloud, got {type(template).__name__}"
            )
        if not p.parent.exists():
            raise InputError(f"{p}: directory {p.parent} does not exist")
        self.path = p
        self.field = check_field(field) if superpoints else None
        attrs = with_labels(template)
        if self.field is not None:
            attrs[self.field] = np.zeros(len(template), np.uint32)
        self._names = list(attrs)
        self._header, self._target = _las_plan(template, attrs)
        self._fmt = "laz" if p.suffix.lower() == ".laz" else "las"
        _check_laz_waveform(self._header, self._fmt, attrs, self._target, p)
        self._scaled = (
            template.meta.get("las_scaled_extra", {})
            if template.meta.get("las_header") is not None
            else {}
        )
        self._tmp = partial_path(p)
        compress = p.suffix.lower() == ".laz"
        self._labels_field = template.meta.get("labels_field")
        self.count = 0
        self._file = self._writer = None
        try:  # the file is ours to close, also when laspy fails half-way (a full disk)
            self._file = open(self._tmp, "wb+")
            self._writer = laspy.open(
                self._file,
                mode="w",
                header=self._header,
                closefd=False,
                do_compress=compress,
                laz_backend=laz_backend() if compress else None,
            )
        except Exception as exc:  # noqa: BLE001
            self._fail(exc, "cannot open for writing")

    def write(self, cloud: PointCloud, superpoints: Any = None) -> None:
        if not isinstance(cloud, PointCloud):
            raise InputError(
                f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}"
            )
        attrs = with_labels(cloud)
        if self.field is not None:
            sp = check_superpoints(superpoints, len(cloud))
            if sp is None:
                raise InputError(
                    "superpoints: this writer stores superpoint ids; pass one id per point"
                )
            attrs[self.field] = sp
        elif superpoints is not None:
            raise InputError("superpoints: this writer was opened with superpoints=False")
        missing = [k for k in self._names if k not in attrs]
        if missing:
            raise InputError(
                f"cloud: chunk lacks the fields {', '.join(missing)} of the first chunk"
            )
        attrs = {k: attrs[k] for k in self._names}
        _check_laz_waveform(self._header, self._fmt, attrs, self._target, self.path)
        if self._writer is None:
            raise InputError(f"{self.path}: the writer is closed")
        try:
            las = _las_data(
                self._header, cloud, attrs, self._target, self._scaled, fixed_offset=True
            )
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(
                f"{self.path}: cannot write chunk ({type(exc).__name__}: {exc})"
            ) from None
        try:
            self._writer.write_points(las.points)
        except Exception as exc:  # noqa: BLE001
            self._fail(exc, "cannot write chunk")
        self.count += len(cloud)

    def close(self) -> None:
        """Finish the file and give it its name; on a failure (a full disk) the temporary is
        removed and an InputError says why."""
        if self._writer is not None:
            try:
                self._writer.close()
                self._file.close()
            except Exception as exc:  # noqa: BLE001
                self._fail(exc, "cannot finish")
            self._writer = self._file = None
            commit(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the file: close what is open (ignoring the errors of a failed write) and
        remove the temporary."""
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001
                pass
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
        self._writer = self._file = None
        discard(self._tmp)

    def _fail(self, exc: BaseException, what: str) -> None:
        """Abort, then raise one InputError: the file system's reason when there is one."""
        reason = failure_reason(exc, self._tmp)
        self.abort()
        if reason:
            raise InputError(f"{self.path}: cannot write ({reason})") from None
        raise InputError(f"{self.path}: {what} ({type(exc).__name__}: {exc})") from None

    def __enter__(self) -> LasWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _las_ints(h, cloud: PointCloud, *, fixed_offset: bool = False) -> list[np.ndarray]:
    """Integer X/Y/Z for header ``h``: the cloud's stored integers when it kept them
    (:attr:`PointCloud.las_xyz`), ``h`` has the scale and offset they were read with and
    ``xyz`` still equals what they scale to; else computed from the float coordinates (new
    offsets in ``h`` when they no longer fit 32-bit integers, unless ``fixed_offset``)."""
    xyz = cloud.xyz
    sc = np.asarray(h.scales, np.float64)
    of = np.asarray(h.offsets, np.float64)
    kept = _kept_ints(cloud, sc, of)
    ints = [
        kept[i] if kept[i] is not None else np.round((xyz[:, i] - of[i]) / sc[i])
        for i in range(3)
    ]
    if len(xyz) and any(v.min() < -(2**31) or v.max() > 2**31 - 1 for v in ints):
        if fixed_offset:
            raise InputError(
                "cloud.xyz: coordinates out of the range of the file's scale and offset"
            )
        of = np.floor(xyz.min(0))
        h.offsets = of
        ints = [np.round((xyz[:, i] - of[i]) / sc[i]) for i in range(3)]
        if any(v.min() < -(2**31) or v.max() > 2**31 - 1 for v in ints):
            raise InputError("cloud.xyz: coordinates span too far for the LAS scale factors")
    return [v.astype(np.int32) for v in ints]


def _kept_ints(cloud: PointCloud, sc: np.ndarray, of: np.ndarray) -> list[np.ndarray | None]:
    """Per axis, the stored integers of :attr:`PointCloud.las_xyz` when the header keeps
    the scale and offset they were read with and the axis's coordinates were not changed
    since; None for the other axes."""
    raw = cloud.las_xyz
    src = cloud.meta.get("las_header")
    if raw is None or src is None or cloud.meta.get("format") not in ("las", "laz"):
        return [None, None, None]
    src_sc = np.asarray(src.scales, np.float64)
    src_of = np.asarray(src.offsets, np.float64)
    out: list[np.ndarray | None] = []
    for i in range(3):
        same = src_sc[i] == sc[i] and src_of[i] == of[i]
        col = raw[:, i]
        out.append(col if same and np.array_equal(col * sc[i] + of[i], cloud.xyz[:, i]) else None)
    return out


def _add_las_crs(header, meta: dict[str, Any]) -> None:
    """WKT CRS VLR on a new LAS 1.4 header (clouds read from PLY/NPZ/text with a CRS)."""
    wkt, _ = crs_of(meta)
    if wkt is None:
        return
    from laspy.vlrs.known import WktCoordinateSystemVlr

    header.vlrs.append(WktCoordinateSystemVlr(wkt))
    header.global_encoding.wkt = True
