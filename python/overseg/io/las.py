"""LAS / LAZ / COPC reading: header checks against the file size (before laspy
allocates anything), the header kept in ``meta``, every dimension with its dtype."""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .cloud import PointCloud, apply_labels

_LAS_MIN_RECORD = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}


def laz_backend():
    import laspy

    avail = laspy.LazBackend.detect_available()
    return avail[0] if avail else None


def check_las_file(p: Path) -> None:
    """Validate the public header against the file size before laspy sees the file
    (garbage headers can otherwise make it allocate or loop for a very long time)."""
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        raise InputError(
            f"{p}: not a LAS/LAZ file (no 'LASF' signature or header shorter than 227 bytes)"
        )
    major, minor = head[24], head[25]
    header_size, offset_points, n_vlrs = struct.unpack_from("<HII", head, 94)
    pf_raw, rec_len, legacy_count = struct.unpack_from("<BHI", head, 104)
    if major != 1 or minor > 4:
        raise InputError(f"{p}: unsupported LAS version {major}.{minor}")
    if header_size < 227 or header_size > size:
        raise InputError(f"{p}: corrupt LAS header (header size {header_size}, file size {size})")
    if offset_points < header_size or offset_points > size:
        raise InputError(
            f"{p}: corrupt or truncated LAS file (point data offset {offset_points} "
            f"beyond {size} bytes)"
        )
    if n_vlrs * 54 > offset_points - header_size:
        raise InputError(
            f"{p}: corrupt LAS header ({n_vlrs} VLRs do not fit before the point data)"
        )
    compressed = bool(pf_raw & 0x80) or bool(pf_raw & 0x40)
    pf = pf_raw & 0x3F
    if pf not in _LAS_MIN_RECORD or rec_len < _LAS_MIN_RECORD[pf]:
        raise InputError(f"{p}: corrupt LAS header (point format {pf}, record length {rec_len})")
    scales = struct.unpack_from("<3d", head, 131)
    offsets = struct.unpack_from("<3d", head, 155)
    if not all(math.isfinite(v) and v != 0 for v in scales) or not all(
        math.isfinite(v) for v in offsets
    ):
        raise InputError(
            f"{p}: corrupt LAS header (scale {scales}, offset {offsets}: expected finite, "
            "non-zero scales)"
        )
    count = legacy_count
    if minor >= 4:
        if len(head) < 375 or header_size < 375:
            raise InputError(
                f"{p}: corrupt LAS 1.4 header (header size {header_size}, expected 375)"
            )
        start_evlr, n_evlr, count14 = struct.unpack_from("<QIQ", head, 235)
        count = count14 or legacy_count
        if n_evlr and (
            start_evlr < offset_points or start_evlr > size or start_evlr + 60 * n_evlr > size
        ):
            raise InputError(f"{p}: corrupt or truncated LAS file (extended VLRs outside the file)")
        if n_evlr:
            _check_evlrs(p, size, start_evlr, n_evlr)
    if not compressed and offset_points + count * rec_len > size:
        have = max(size - offset_points, 0) // rec_len
        raise InputError(
            f"{p}: truncated LAS file: the header announces {count} points "
            f"but the file holds {have}"
        )
    if compressed and count > 0:
        if size - offset_points < 8:
            raise InputError(f"{p}: truncated LAZ file: no compressed point data")
        _check_laz_count(p, size, header_size, offset_points, n_vlrs, count)


def _check_evlrs(p: Path, size: int, start: int, n_evlr: int) -> None:
    """Every extended VLR's ``record_length_after_header`` against the file size (laspy
    allocates the announced length before reading it)."""
    pos = start
    with open(p, "rb") as f:
        for i in range(n_evlr):
            f.seek(pos)
            rec = f.read(60)
            if len(rec) < 60:
                raise InputError(
                    f"{p}: corrupt or truncated LAS file (extended VLR {i + 1} of {n_evlr} "
                    f"starts at byte {pos}, beyond the {size} bytes of the file)"
                )
            (length,) = struct.unpack_from("<Q", rec, 20)
            if length > size - pos - 60:
                raise InputError(
                    f"{p}: corrupt or truncated LAS file: extended VLR {i + 1} of {n_evlr} "
                    f"announces {length} bytes, beyond the {size} bytes of the file"
                )
            pos += 60 + length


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
            raise InputError(
                f"{p}: corrupt LAS header (a VLR of {length} bytes runs into the point data)"
            )
        if user_id == b"laszip encoded" and record_id == 22204:
            return f.read(length)
        pos += 54 + length
    raise InputError(f"{p}: corrupt LAZ file (compressed points but no LASzip VLR)")


def _check_laz_count(
    p: Path, size: int, header_size: int, offset_points: int, n_vlrs: int, count: int
) -> None:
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
        if (
            table_at == -1
        ):  # written by a streaming compressor: the offset is at the end of the file
            f.seek(size - 8)
            (table_at,) = struct.unpack("<q", f.read(8))
        if not offset_points + 8 <= table_at <= size - 8:
            raise InputError(
                f"{p}: corrupt or truncated LAZ file (chunk table offset {table_at} "
                "outside the point data)"
            )
        f.seek(table_at)
        version, n_chunks = struct.unpack("<II", f.read(8))
        if (
            n_chunks == 0 or n_chunks > table_at - offset_points
        ):  # every chunk holds a byte at least
            raise InputError(f"{p}: corrupt LAZ file (chunk table announces {n_chunks} chunks)")
        if chunk_size != 0xFFFFFFFF:
            if count > n_chunks * chunk_size:
                raise InputError(
                    f"{p}: corrupt LAZ header: it announces {count} points but the chunk "
                    "table holds at most "
                    f"{n_chunks * chunk_size}"
                )
            return
        try:
            f.seek(offset_points)
            table = lazrs.read_chunk_table(f, lazrs.LazVlr(vlr_data))
        except Exception as exc:  # noqa: BLE001
            raise InputError(
                f"{p}: corrupt LAZ chunk table ({type(exc).__name__}: {exc})"
            ) from None
        held = sum(int(c[0]) for c in table) if table is not None else count
        if count > held:
            raise InputError(
                f"{p}: corrupt LAZ header: it announces {count} points but the chunks hold {held}"
            )


def las_meta(header, fmt: str) -> dict[str, Any]:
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


def las_cloud(las, meta: dict[str, Any], header) -> PointCloud:
    """The cloud of the point records ``las``: whole fields are views of the record array
    (no copy; the cloud keeps the records, see :func:`las_records`), sub-byte fields are
    unpacked into arrays of their own."""
    pf = las.point_format
    raw = las.points.array
    xyz = np.empty((len(raw), 3), np.float64)
    sc, of = header.scales, header.offsets
    with np.errstate(over="ignore", invalid="ignore"):  # a corrupt scale: refused by read()
        for i, c in enumerate("XYZ"):  # in place: the same float64 products and sums
            np.multiply(raw[c], float(sc[i]), out=xyz[:, i])
            np.add(xyz[:, i], float(of[i]), out=xyz[:, i])
    attrs: dict[str, np.ndarray] = {}
    bits = _sub_fields(raw, int(pf.id))
    for name in pf.dimension_names:
        if name in ("X", "Y", "Z"):
            continue
        if name in raw.dtype.names:  # whole fields, scaled extra bytes as stored integers
            attrs[name] = raw[name]
        elif name in bits:  # sub-byte fields, unpacked from one contiguous copy of the byte
            attrs[name] = bits[name]
        else:
            attrs[name] = np.array(las[name])
    las_xyz = None
    if not xyz_recomputable(sc, of):
        las_xyz = np.stack([raw["X"], raw["Y"], raw["Z"]], 1)
    cloud = PointCloud(xyz=xyz, attributes=attrs, meta=dict(meta), las_xyz=las_xyz)
    cloud._las_records = raw  # noqa: SLF001 - read back by las_records() only
    return cloud


def _sub_fields(raw: np.ndarray, pf_id: int) -> dict[str, np.ndarray]:
    """The sub-byte fields (return_number, flags, classification of formats 0-5) of the
    records, as laspy unpacks them (``(byte & mask) >> lsb`` in the byte's dtype), each
    byte field read once."""
    from laspy.point import dims as ldims

    out: dict[str, np.ndarray] = {}
    for byte_name, subs in ldims.COMPOSED_FIELDS.get(pf_id, {}).items():
        if byte_name not in raw.dtype.names:
            continue
        b = np.ascontiguousarray(raw[byte_name])
        for sf in subs:
            mask = int(sf.mask)
            lsb = (mask & -mask).bit_length() - 1
            v = np.bitwise_and(b, b.dtype.type(mask))
            out[sf.name] = np.right_shift(v, lsb, out=v)
    return out


def las_records(cloud: PointCloud) -> np.ndarray | None:
    """The point record array a cloud was read from (its whole-field attributes are views
    of it), or None for clouds not read by :func:`read_las` / made otherwise. The LAS
    writer starts the output records from a copy of it instead of rebuilding every field."""
    raw = getattr(cloud, "_las_records", None)
    if raw is None or len(raw) != len(cloud):
        return None
    return raw


def xyz_recomputable(scales, offsets) -> bool:
    """Whether every int32 X/Y/Z comes back from its float64 coordinate ``X * s + o`` as
    ``round((x - o) / s)``: true unless the offset is so large (or the scale so small) that
    the float64 spacing near ``|o| + 2**31 * |s|`` is not well below the scale (1e16 with
    1 cm; the rounding errors of both directions stay under a quarter of a unit then)."""
    for s, o in zip(scales, offsets):
        s, o = abs(float(s)), abs(float(o))
        if not (math.isfinite(s) and math.isfinite(o)) or np.spacing(o + 2.0**31 * s) * 8 > s:
            return False
    return True


def read_las(p: Path) -> PointCloud:
    import laspy

    check_las_file(p)
    with laspy.open(str(p), laz_backend=laz_backend()) as reader:
        header = reader.header
        fmt = "laz" if header.are_points_compressed else "las"
        meta = las_meta(header, fmt)
        las = reader.read()
    n_expected = int(header.point_count)
    if len(las.points) != n_expected:
        raise InputError(
            f"{p}: truncated file: {len(las.points)} of {n_expected} points could be read"
        )
    return las_cloud(las, meta, las.header)


def iter_las_chunks(
    p: Path, chunk_size: int, fmt: str, *, labels: str | None = None
) -> Iterator[PointCloud]:
    """The points of LAS/LAZ file ``p`` in clouds of at most ``chunk_size`` (laspy's chunk
    iterator: memory bounded by the chunk)."""
    import laspy

    check_las_file(p)
    try:
        reader = laspy.open(str(p), laz_backend=laz_backend())
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
    with reader:
        header = reader.header
        meta = las_meta(header, fmt)
        try:
            for pts in reader.chunk_iterator(chunk_size):
                las = laspy.LasData(header=header, points=pts)
                cloud = las_cloud(las, meta, header)
                yield apply_labels(cloud, labels, p)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
