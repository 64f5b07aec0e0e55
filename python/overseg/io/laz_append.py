"""New per-point fields added to a LAZ 1.4 file without decoding its points again.

LAZ files of point formats 6-8 (LASzip's "layered" chunks) store each field of each chunk
as its own compressed layer. A job that only adds fields (the superpoint ids) can copy
every layer of the source verbatim and encode the new extra bytes alone
(:func:`overseg.ops.laz.encode_byte_layers`): the output holds the source's points bit
for bit, its header, VLRs and EVLRs, with the new fields declared as extra dimensions.
This is what ``overseg segment IN.laz -o OUT.laz`` does for such files; other files (LAS,
LAZ of point formats 0-5 or 9-10, COPC) are read and written whole.

Layout of a layered chunk (what LASzip, lazrs and PDAL write and read): the first point
raw; the number of points (uint32); the byte length (uint32) of every layer, item by item
(POINT14: 9 layers, RGB14: 1, RGBNIR14: 2, BYTE14: one per extra byte); the layers in the
same order. New extra bytes go to the end of the record, so their raw first-point bytes
follow the source's first point, their lengths follow the source's lengths and their
layers follow the source's layers; the chunk table is rewritten with the new lengths.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..ops.laz import encode_byte_layers
from .atomic import atomic_path, failure_reason
from .cloud import SUPERPOINT_FIELDS, PathLike, PointCloud, as_path, check_field
from .dispatch import read, write
from .las import check_las_file, las_meta, laz_backend, xyz_recomputable

__all__ = [
    "LayeredLaz", "layered_laz", "layered_source", "read_layered_xyz", "in_channel_zero",
    "single_channel", "field_names", "append_fields", "write_appended", "add_fields",
]

#: LASzip item types and the number of layers each has in a chunk (version 3 items)
_LAYERS = {10: 9, 11: 1, 12: 2}
_POINT14, _BYTE14 = 10, 14
#: LAS extra-bytes data type codes (LAS 1.4 R15, table 24)
_EB_TYPES = {
    "u1": 1, "i1": 2, "u2": 3, "i2": 4, "u4": 5, "i4": 6, "u8": 7, "i8": 8, "f4": 9, "f8": 10,
}
#: bytes per value of the extra-bytes types 1..10, and the record size of formats 6-8
_EB_SIZES = (1, 1, 2, 2, 4, 4, 8, 8, 4, 8)
_BASE_SIZE = {6: 30, 7: 36, 8: 38}
_VLR_HEADER = 54
_BLOCK = 1 << 21  # points per batch of the new fields (whole chunks)
_EB_STRUCT = 192


@dataclass(frozen=True)
class LayeredLaz:
    """The parts of a layered LAZ 1.4 file that adding fields needs (no point decoded)."""

    path: Path
    header: bytes  #: the header block (``header_size`` bytes)
    vlrs: tuple[tuple[bytes, bytes], ...]  #: (54-byte VLR header, record data) in order
    after_vlrs: bytes  #: bytes between the last VLR and the point data
    record_length: int
    n_points: int
    items: tuple[tuple[int, int, int], ...]  #: LASzip items (type, size, version)
    n_layers: int  #: layer lengths per chunk
    chunk_table: tuple[tuple[int, int], ...]  #: (points, bytes) per chunk
    points_start: int  #: offset of the first chunk (after the chunk-table offset)
    evlr_start: int  #: offset of the first EVLR (0: none)
    laszip_index: int  #: position of the LASzip VLR in ``vlrs``


def _vlr_key(vlr_header: bytes) -> tuple[bytes, int]:
    return vlr_header[2:18].rstrip(b"\0"), struct.unpack_from("<H", vlr_header, 18)[0]


def layered_laz(path: PathLike) -> LayeredLaz | None:
    """The layered-LAZ description of ``path``, or None when new fields cannot be added to
    it layer by layer (not LAZ 1.4 of point format 6, 7 or 8 with LASzip v3 items, a COPC
    file, no chunk table, a record the items do not describe)."""
    import lazrs

    p = as_path(path)
    check_las_file(p)
    with open(p, "rb") as f:
        head = f.read(375)
        if len(head) < 375 or head[:4] != b"LASF" or (head[24], head[25]) != (1, 4):
            return None
        header_size, offset, n_vlrs = struct.unpack_from("<HII", head, 94)
        pf_byte, record_length = head[104], struct.unpack_from("<H", head, 105)[0]
        if not pf_byte & 0x80 or (pf_byte & 0x3F) not in (6, 7, 8) or header_size < 375:
            return None
        f.seek(0)
        header = f.read(header_size)
        vlrs = []
        laszip = None
        for i in range(n_vlrs):
            vh = f.read(_VLR_HEADER)
            if len(vh) < _VLR_HEADER:
                return None
            data = f.read(struct.unpack_from("<H", vh, 20)[0])
            key = _vlr_key(vh)
            if key[0] == b"copc":
                return None
            if key == (b"laszip encoded", 22204):
                laszip = i
            vlrs.append((vh, data))
        if laszip is None or f.tell() > offset:
            return None
        after_vlrs = f.read(offset - f.tell())
        items = _laszip_items(vlrs[laszip][1])
        if items is None:
            return None
        if sum(size for _, size, _ in items) != record_length:
            return None
        eb = [d for vh, d in vlrs if _vlr_key(vh) == (b"LASF_Spec", 4)]
        if _described_bytes(eb[0] if eb else b"") != record_length - _BASE_SIZE[pf_byte & 0x3F]:
            return None  # undocumented extra bytes: new fields would be declared at their place
        try:
            table = lazrs.read_chunk_table(f, lazrs.LazVlr(vlrs[laszip][1]))
        except Exception:  # noqa: BLE001 - no (or a broken) chunk table: the whole-file path
            return None
        points_start = offset + 8
    n_points = struct.unpack_from("<Q", header, 247)[0]
    chunk_size = struct.unpack_from("<I", vlrs[laszip][1], 12)[0]
    if chunk_size != 0xFFFFFFFF and table:  # fixed-size chunks: the table holds no counts
        last = n_points - chunk_size * (len(table) - 1)
        if not 0 < last <= chunk_size:
            return None
        table = [(chunk_size, b) for _, b in table[:-1]] + [(last, table[-1][1])]
    if not table or sum(c for c, _ in table) != n_points:
        return None
    evlr_start, n_evlrs = struct.unpack_from("<QI", header, 235)
    n_layers = sum(_LAYERS.get(t, size) for t, size, _ in items)
    return LayeredLaz(
        path=p,
        header=header,
        vlrs=tuple(vlrs),
        after_vlrs=after_vlrs,
        record_length=record_length,
        n_points=n_points,
        items=items,
        n_layers=n_layers,
        chunk_table=tuple((int(c), int(b)) for c, b in table),
        points_start=points_start,
        evlr_start=evlr_start if n_evlrs else 0,
        laszip_index=laszip,
    )


def layered_source(source: PathLike, target: PathLike) -> LayeredLaz | None:
    """``source`` as a layered LAZ file when ``target`` can be written by adding the
    superpoint fields to its compressed layers: both ``.laz``, :func:`layered_laz` takes the
    source, and the source has no superpoint fields of an earlier run (the whole-file
    writers replace those). None otherwise, also for a header laspy cannot read (the
    whole-file reader names the problem)."""
    if as_path(source).suffix.lower() != ".laz" or as_path(target).suffix.lower() != ".laz":
        return None
    try:
        src = layered_laz(source)
        if src is None or any(SUPERPOINT_FIELDS.match(n) for n in field_names(src)):
            return None
    except InputError:
        return None
    return src


def _described_bytes(data: bytes) -> int | None:
    """The number of extra bytes per point the extra-bytes VLR ``data`` describes."""
    if len(data) % _EB_STRUCT:
        return None
    total = 0
    for k in range(0, len(data), _EB_STRUCT):
        t, options = data[k + 2], data[k + 3]
        if t == 0:
            total += options  # "undocumented extra bytes": options holds their number
        elif 1 <= t <= 30:
            total += (1 + (t - 1) // 10) * _EB_SIZES[(t - 1) % 10]
        else:
            return None
    return total


def _laszip_items(data: bytes) -> tuple[tuple[int, int, int], ...] | None:
    """The items of a LASzip VLR when they are layered v3 items this module can extend."""
    if len(data) < 34:
        return None
    compressor, coder = struct.unpack_from("<HH", data, 0)
    n_items = struct.unpack_from("<H", data, 32)[0]
    if compressor != 3 or coder != 0 or len(data) != 34 + 6 * n_items:
        return None
    items = tuple(struct.unpack_from("<HHH", data, 34 + 6 * i) for i in range(n_items))
    if not items or items[0][:2] != (_POINT14, 30):
        return None
    for k, (t, _, version) in enumerate(items):
        if version != 3 or (t not in _LAYERS and t != _BYTE14):
            return None
        if t == _BYTE14 and k != len(items) - 1:
            return None
    return items


def _decoded_batches(src: LayeredLaz, selection: int, batch: int):
    """(a, b, records) for consecutive point ranges [a, b) of whole chunks, about ``batch``
    points each, decoded by lazrs (in parallel over the chunks) with only the layers of
    ``selection`` (a ``lazrs.SELECTIVE_DECOMPRESS_*`` mask) into one reused buffer; the
    records are a view of it (X, Y, Z and the channel/flags byte), valid until the next."""
    import lazrs

    n, rec = src.n_points, src.record_length
    layout = np.dtype({"names": ["X", "Y", "Z", "flags"], "formats": ["<i4", "<i4", "<i4", "u1"],
                       "offsets": [0, 4, 8, 15], "itemsize": rec})
    bounds, acc = [0], 0
    for count, _ in src.chunk_table:  # the parallel decompressor splits a call by chunk
        acc += count
        if acc - bounds[-1] >= batch or acc == n:
            bounds.append(acc)
    buf = bytearray(min(n, max(b - a for a, b in zip(bounds, bounds[1:]))) * rec)
    with open(src.path, "rb") as f:
        f.seek(src.points_start - 8)
        dec = lazrs.ParLasZipDecompressor(f, src.vlrs[src.laszip_index][1],
                                          lazrs.DecompressionSelection(selection))
        for a, b in zip(bounds, bounds[1:]):
            view = memoryview(buf)[: (b - a) * rec]
            try:
                dec.decompress_many(view)
            except Exception as exc:  # noqa: BLE001 - a truncated or corrupt chunk
                raise InputError(f"{src.path}: cannot read as LAZ ({type(exc).__name__}: "
                                 f"{exc})") from None
            pts = np.frombuffer(view, layout)
            yield a, b, pts
            del pts, view


def read_layered_xyz(src: LayeredLaz, *, batch: int = 1 << 20) -> tuple[PointCloud, np.ndarray]:
    """The coordinates of ``src`` and the scanner channel of every point, decoding only the
    x/y (with returns and channel) and z layers, ``batch`` points at a time (whole chunks)
    into one reused buffer: a cloud with ``xyz`` (float64, the same values
    :func:`overseg.io.read` computes) and no attributes, its ``meta`` the whole file's
    (header, field names), and the channels (uint8) for :func:`single_channel`."""
    import lazrs

    meta = las_meta(_header(src), "laz")
    n = src.n_points
    sc = [float(v) for v in meta["scale"]]
    of = [float(v) for v in meta["offset"]]
    xyz = np.empty((n, 3), np.float64)
    ints = None if xyz_recomputable(sc, of) else np.empty((n, 3), np.int32)
    channels = np.empty(n, np.uint8)
    sel = lazrs.SELECTIVE_DECOMPRESS_XY_RETURNS_CHANNEL | lazrs.SELECTIVE_DECOMPRESS_Z
    for a, b, pts in _decoded_batches(src, sel, batch):
        with np.errstate(over="ignore", invalid="ignore"):  # as las_cloud computes them
            for i, c in enumerate("XYZ"):
                np.multiply(pts[c], sc[i], out=xyz[a:b, i])
                np.add(xyz[a:b, i], of[i], out=xyz[a:b, i])
                if ints is not None:
                    ints[a:b, i] = pts[c]
        np.right_shift(pts["flags"], 4, out=channels[a:b])
        channels[a:b] &= 3
    return PointCloud(xyz=xyz, attributes={}, meta=meta, las_xyz=ints), channels


def in_channel_zero(src: LayeredLaz, *, batch: int = 1 << 20) -> bool:
    """Whether every point of ``src`` is in scanner channel 0 (:func:`single_channel`),
    decoding the first layer only, batch by batch (stops at the first other channel)."""
    import lazrs

    for _, _, pts in _decoded_batches(src, lazrs.SELECTIVE_DECOMPRESS_XY_RETURNS_CHANNEL, batch):
        if np.any(pts["flags"] & 0x30):
            return False
    return True


def field_names(src: LayeredLaz) -> list[str]:
    """Every dimension name of ``src`` (standard and extra), from its header."""
    return list(_header(src).point_format.dimension_names)


def _header(src: LayeredLaz):
    """laspy's header of ``src``; its errors (a corrupt VLR) as an InputError."""
    import laspy

    try:
        with laspy.open(str(src.path), laz_backend=laz_backend()) as reader:
            return reader.header
    except Exception as exc:  # noqa: BLE001 - every backend error becomes a clear InputError
        raise InputError(f"{src.path}: cannot read as LAZ ({type(exc).__name__}: {exc})"
                         ) from None


def _field_types(fields: dict[str, Any], n: int) -> list[tuple[str, np.dtype, bytes]]:
    """(name, little-endian dtype, extra-bytes descriptor) of every new field, checked; the
    min and max in the descriptor are read block by block (fields may be memory-mapped)."""
    out = []
    for name, values in fields.items():
        shape, dt = np.shape(values), np.asarray(values[:0]).dtype
        if shape != (n,):
            raise InputError(f"fields[{name!r}]: expected one value per point ({n}), got "
                             f"shape {shape}")
        code = _EB_TYPES.get(dt.newbyteorder("=").str.lstrip("<>=|"))
        if code is None:
            raise InputError(f"fields[{name!r}]: dtype {dt} cannot be an extra dimension")
        raw = name.encode("ascii", "replace")
        if len(raw) > 32:
            raise InputError(f"fields: LAS field names have at most 32 characters, got {name!r}")
        desc = bytearray(_EB_STRUCT)
        desc[2], desc[3] = code, 6  # options: min and max are set
        desc[4 : 4 + len(raw)] = raw
        kind = "<d" if dt.kind == "f" else ("<q" if dt.kind == "i" else "<Q")
        if n:
            lo = min(np.asarray(values[i : i + _BLOCK]).min() for i in range(0, n, _BLOCK))
            hi = max(np.asarray(values[i : i + _BLOCK]).max() for i in range(0, n, _BLOCK))
            struct.pack_into(kind, desc, 64, lo.item())
            struct.pack_into(kind, desc, 88, hi.item())
        out.append((name, dt.newbyteorder("<"), bytes(desc)))
    return out


def _field_bytes(fields: dict[str, Any], types, a: int, b: int) -> np.ndarray:
    """Points [a, b) of the new fields as (b - a, M) little-endian bytes, in field order."""
    cols = [np.ascontiguousarray(fields[name][a:b], dt).view(np.uint8).reshape(b - a, -1)
            for name, dt, _ in types]
    return np.ascontiguousarray(cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1))


def _new_vlrs(src: LayeredLaz, structs: list[bytes], m: int) -> tuple[list[bytes], bytes]:
    """The VLR block with the new extra dimensions declared (the extra-bytes VLR extended
    or added, the LASzip items extended by ``m`` bytes), and the new LASzip record data."""
    out = []
    eb_done = False
    laszip_data = b""
    for i, (vh, data) in enumerate(src.vlrs):
        if _vlr_key(vh) == (b"LASF_Spec", 4) and not eb_done:
            data = data + b"".join(structs)
            eb_done = True
        elif i == src.laszip_index:
            items = list(src.items)
            if items[-1][0] == _BYTE14:
                items[-1] = (_BYTE14, items[-1][1] + m, 3)
            else:
                items.append((_BYTE14, m, 3))
            data = data[:32] + struct.pack("<H", len(items)) + b"".join(
                struct.pack("<HHH", *it) for it in items
            )
            laszip_data = data
        out.append(vh[:20] + struct.pack("<H", len(data)) + vh[22:] + data)
    if not eb_done:
        data = b"".join(structs)
        vh = (b"\0\0" + b"LASF_Spec".ljust(16, b"\0") + struct.pack("<HH", 4, len(data))
              + b"Extra Bytes Record".ljust(32, b"\0"))
        out.insert(src.laszip_index, vh + data)
    return out, laszip_data


def single_channel(channels: np.ndarray) -> bool:
    """Whether every point is in scanner channel 0: the files :func:`append_fields` takes.

    Readers do not agree on the coding context of a multi-channel file's extra bytes
    (LASzip keeps the current channel, lazrs 0 between channel switches), so the new
    bytes of such a file are left to the whole-file writer (lazrs), as before."""
    return not np.any(channels)


def append_fields(
    src: LayeredLaz,
    tmp: Path,
    fields: dict[str, Any],
    *,
    threads: int = 0,
    batch: int = _BLOCK,
) -> None:
    """Write ``src`` with the extra dimensions ``fields`` (name -> (N,) numbers, numpy or
    memory-mapped) added to ``tmp``: every compressed layer of the source copied, only the
    new bytes encoded, about ``batch`` points (whole chunks) at a time, so memory stays
    bounded by the batch. Every point of ``src`` must be in scanner channel 0
    (:func:`single_channel`)."""
    import lazrs

    types = _field_types(fields, src.n_points)
    m = sum(dt.itemsize for _, dt, _ in types)
    starts = np.concatenate([[0], np.cumsum([c for c, _ in src.chunk_table])]).astype(np.int64)
    vlr_blocks, laszip_data = _new_vlrs(src, [d for _, _, d in types], m)
    header = bytearray(src.header)
    offset = len(header) + sum(len(b) for b in vlr_blocks) + len(src.after_vlrs)
    struct.pack_into("<II", header, 96, offset, len(vlr_blocks))
    struct.pack_into("<H", header, 105, src.record_length + m)
    table = []
    with open(src.path, "rb") as f, open(tmp, "wb") as out:
        out.write(header)
        for b in vlr_blocks:
            out.write(b)
        out.write(src.after_vlrs)
        out.write(b"\0" * 8)  # the chunk table's offset, set below
        f.seek(src.points_start)
        c0 = 0
        while c0 < len(src.chunk_table):  # a batch of whole chunks [c0, c1)
            c1 = int(np.searchsorted(starts, starts[c0] + batch, "right")) - 1
            c1 = min(max(c1, c0 + 1), len(src.chunk_table))
            a, b = int(starts[c0]), int(starts[c1])
            values = _field_bytes(fields, types, a, b)
            layers, sizes = encode_byte_layers(values, starts[c0 : c1 + 1] - a, threads=threads)
            at = 0
            for c in range(c0, c1):
                at = _copy_chunk(src, f, out, c, values[int(starts[c]) - a], sizes[c - c0],
                                 layers, at, table)
            c0 = c1
        table_at = out.tell()
        lazrs.write_chunk_table(out, table, lazrs.LazVlr(laszip_data))
        if src.evlr_start:
            struct.pack_into("<Q", header, 235, out.tell())
            f.seek(src.evlr_start)
            while block := f.read(1 << 24):
                out.write(block)
        out.seek(0)
        out.write(header)
        out.seek(offset)
        out.write(struct.pack("<q", table_at))


def _copy_chunk(src: LayeredLaz, f, out, c: int, first: np.ndarray, sizes: np.ndarray,
                layers: np.ndarray, at: int, table: list) -> int:
    """Chunk ``c`` read from ``f`` (positioned at it) written to ``out`` with the new bytes:
    ``first`` (the chunk's first point, stored raw), their layer lengths ``sizes`` and
    layers (``layers[at:]``). Appends the new chunk's (points, bytes) to ``table``; returns
    the position in ``layers`` after this chunk's."""
    count, nbytes = src.chunk_table[c]
    rec, nl = src.record_length, src.n_layers
    head_len = rec + 4 + 4 * nl  # raw first point, point count, layer lengths
    chunk = f.read(nbytes)  # chunks follow each other: one sequential read
    old = np.frombuffer(chunk, "<u4", nl, rec + 4) if len(chunk) >= head_len else None
    if (old is None or len(chunk) != nbytes or struct.unpack_from("<I", chunk, rec)[0] != count
            or head_len + int(old.sum(dtype=np.int64)) != nbytes):
        raise InputError(f"{src.path}: corrupt LAZ chunk {c} (its layer lengths do not add up "
                         "to the chunk table's size)")
    new_len = int(sizes.sum(dtype=np.int64))
    view = memoryview(chunk)
    out.write(view[:rec])
    out.write(first.tobytes())
    out.write(view[rec:head_len])
    out.write(sizes.astype("<u4").tobytes())
    out.write(view[head_len:])
    out.write(layers[at : at + new_len].data)
    m = len(first)
    table.append((count, nbytes + m + 4 * m + new_len))
    return at + new_len


def add_fields(
    source: PathLike,
    destination: PathLike,
    fields: dict[str, Any],
    *,
    threads: int = 0,
) -> Path:
    """Write ``source`` (a LAS/LAZ file) to ``destination`` with new per-point fields.

    Every point, attribute, VLR and EVLR of the source is kept; ``fields`` (name -> one
    integer or float per point, in file order) become LAS extra dimensions. For LAZ 1.4
    files of point formats 6-8 the source's compressed layers are copied verbatim and only
    the new bytes are encoded (a fraction of a decode + encode); other files are read and
    written whole (:func:`overseg.io.read` + :func:`overseg.io.write`), with the same
    points and fields as the result. The destination's extension must match the source's
    (.laz -> .laz, .las -> .las).

    Returns the written path (written under a temporary name and renamed).
    """
    src_path, dst = as_path(source), as_path(destination)
    if src_path.suffix.lower() != dst.suffix.lower() or src_path.suffix.lower() not in (
        ".las", ".laz"
    ):
        raise InputError(f"{dst}: add_fields writes a LAS/LAZ file like its source "
                         f"({src_path.name}); got {dst.suffix or 'no extension'!r}")
    if not dst.parent.exists():
        raise InputError(f"{dst}: directory {dst.parent} does not exist")
    for name in fields:
        check_field(name)
    layered = layered_laz(src_path) if src_path.suffix.lower() == ".laz" else None
    if layered is None:
        cloud = read(src_path)
        n, existing = len(cloud), set(cloud.attributes)
    else:
        n, existing = layered.n_points, set(field_names(layered))
    clash = [k for k in fields if k.lower() in {e.lower() for e in existing}]
    if clash:
        raise InputError(f"fields: {', '.join(clash)} already in {src_path.name}")
    arrays = {k: np.asarray(v) for k, v in fields.items()}
    for k, v in arrays.items():
        if v.shape != (n,):
            raise InputError(f"fields[{k!r}]: expected one value per point ({n}), "
                             f"got shape {v.shape}")
    if layered is None or not in_channel_zero(layered):
        if layered is not None:
            cloud = read(src_path)
        cloud.attributes.update(arrays)
        return write(dst, cloud)
    return write_appended(layered, dst, arrays, threads=threads)


def write_appended(
    src: LayeredLaz, destination: PathLike, fields: dict[str, np.ndarray], *, threads: int = 0
) -> Path:
    """:func:`append_fields` to ``destination`` under a temporary name, renamed when
    complete; a failed write (a full disk) raises an InputError naming the reason."""
    dst = as_path(destination)
    try:
        with atomic_path(dst) as tmp:
            try:
                append_fields(src, tmp, fields, threads=threads)
            except (InputError, MemoryError):
                raise
            except Exception as exc:  # noqa: BLE001 - the file system's reason, else the error
                reason = failure_reason(exc, tmp)
                raise InputError(
                    f"{dst}: cannot write ({reason or f'{type(exc).__name__}: {exc}'})"
                ) from None
    except OSError as exc:  # the rename
        raise InputError(f"{dst}: cannot write ({exc.strerror or exc})") from None
    return dst
