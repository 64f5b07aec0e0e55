"""PLY reading and writing (plyfile): vertex properties with their dtypes, other elements
and comments kept, CloudCompare ``scalar_NAME`` copies, the CRS as a comment."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .cloud import PointCloud, find_name, fits_dtype
from .crs import crs_of

_PLY_TYPES = {np.dtype(t) for t in ("i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8")}

#: accepted values of ``write(..., ply_names=)``
PLY_NAMES = ("both", "plain", "cloudcompare")
#: CloudCompare's scalar-field prefix: a vertex property ``scalar_NAME`` loads as field NAME
PLY_SCALAR_PREFIX = "scalar_"
# vertex properties CloudCompare loads under their own name (case-insensitive): no copy needed
_CC_NATIVE = frozenset(
    (
        "x",
        "y",
        "z",
        "nx",
        "ny",
        "nz",
        "red",
        "green",
        "blue",
        "alpha",
        "diffuse_red",
        "diffuse_green",
        "diffuse_blue",
        "diffuse_alpha",
        "intensity",
        "scalar",
        "gray",
        "grey",
    )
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
        needs = (
            low not in _CC_NATIVE
            and not low.startswith(PLY_SCALAR_PREFIX)
            and twin.lower() not in taken
        )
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
            base = k[len(PLY_SCALAR_PREFIX) :]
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
    wkt, epsg = crs_of(meta)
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
        if c.startswith(_EPSG_COMMENT) and c[len(_EPSG_COMMENT) :].strip().isdigit():
            meta["epsg"] = int(c[len(_EPSG_COMMENT) :].strip())
        elif c.startswith(_CRS_COMMENT) and c[len(_CRS_COMMENT) :].strip():
            meta["crs_wkt"] = c[len(_CRS_COMMENT) :].strip()
        else:
            rest.append(c)
    return rest


_PLY_SIZES = {
    "char": 1,
    "int8": 1,
    "uchar": 1,
    "uint8": 1,
    "short": 2,
    "int16": 2,
    "ushort": 2,
    "uint16": 2,
    "int": 4,
    "int32": 4,
    "uint": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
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
        raise InputError(
            f"{p}: corrupt PLY file (no 'end_header' line in the first {_PLY_HEADER_MAX} bytes)"
        )
    body = p.stat().st_size - end.end()
    lines = head[: end.start()].decode("latin-1").splitlines()
    fmt = next(
        (ln.split()[1] for ln in lines if ln.startswith("format ") and len(ln.split()) > 1), None
    )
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


def read_ply(p: Path) -> PointCloud:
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
        raise InputError(
            f"{p}: PLY file has no 'vertex' element (elements: {', '.join(names) or 'none'})"
        )
    v = ply["vertex"]
    data = v.data
    props = [pr.name for pr in v.properties]
    xn = [find_name(props, c, f"{p}: PLY vertex properties") for c in ("x", "y", "z")]
    if None in xn:
        raise InputError(
            f"{p}: PLY vertex element has no x, y, z properties (has: {', '.join(props)})"
        )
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
    meta.update(
        {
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
        }
    )
    return PointCloud(xyz=xyz, attributes=attrs, meta=meta)


def _ply_dtype(a: np.ndarray, name: str) -> tuple[np.dtype, np.ndarray]:
    if a.dtype == bool:
        a = a.astype(np.uint8)
    dt = np.dtype(a.dtype).newbyteorder("=")
    if dt in _PLY_TYPES:
        return dt, a
    if np.issubdtype(dt, np.integer):
        for cand in ("i4", "u4"):
            if fits_dtype(a, np.dtype(cand)):
                return np.dtype(cand), a.astype(cand)
        if a.size and (int(a.min()) < -(2**53) or int(a.max()) > 2**53):
            raise InputError(
                f"cloud.attributes[{name!r}]: {a.dtype} values in [{int(a.min())}, "
                f"{int(a.max())}] cannot be stored exactly in PLY (no 64-bit integer type; a "
                "double holds integers up to 2**53): write .las/.laz, .npz or .npy instead"
            )
        return np.dtype("f8"), a.astype("f8")  # exact: every value within 2**53
    if np.issubdtype(dt, np.floating):
        return np.dtype("f8"), a.astype("f8")
    raise InputError(f"cloud.attributes[{name!r}]: dtype {a.dtype} cannot be stored in PLY")


def _ply_ascii(what: str, text: str, kind: str) -> None:
    """PLY headers are ASCII lines: names without blanks, comments without line breaks."""
    if not text.isascii():
        raise InputError(
            f"{what}: {kind} {text[:60]!r} holds non-ASCII characters, which a PLY header "
            "cannot hold: write .las/.laz, .npz or a text file instead"
        )
    if kind == "name" and (not text or any(c.isspace() for c in text)):
        raise InputError(f"{what}: PLY property names hold no blanks, got {text!r}")
    if kind != "name" and any(c in text for c in "\r\n"):
        raise InputError(f"{what}: PLY comments are one line, got {text[:60]!r}")


def check_ply(cloud: PointCloud, attrs: dict[str, np.ndarray], names: str = "both") -> None:
    """Raise the InputError that :func:`write_ply` would raise, without writing."""
    _ply_plan(cloud, attrs, names)


def _ply_plan(cloud: PointCloud, attrs: dict[str, np.ndarray], names: str):
    """The vertex fields, their columns and the comments of the PLY file of ``cloud``;
    InputError for what PLY cannot hold (before anything is written)."""
    meta = cloud.meta if cloud.meta.get("format") == "ply" else {}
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
    for name, dt in fields:
        if dt is object and name not in list_props:
            raise InputError(f"cloud.attributes[{name!r}]: object arrays cannot be stored in PLY")
        _ply_ascii("cloud.attributes", name, "name")
    comments = [
        c
        for c in meta.get("ply_comments", [])
        if not (c.startswith(_CRS_COMMENT) or c.startswith(_EPSG_COMMENT))
    ]
    for c in _ply_crs_comments(cloud.meta):
        _ply_ascii("cloud.meta['crs_wkt']", c[len(_CRS_COMMENT) :], "CRS (WKT)")
        comments.append(c)
    for c in comments:
        _ply_ascii("cloud.meta['ply_comments']", c, "comment")
    return meta, fields, cols, list_props, comments


def write_ply(
    tmp: Path,
    target: Path,
    cloud: PointCloud,
    attrs: dict[str, np.ndarray],
    spfield,
    fmt,
    ascii_,
    names: str = "both",
) -> None:
    import plyfile

    meta, fields, cols, list_props, comments = _ply_plan(cloud, attrs, names)
    arr = np.empty(len(cloud), dtype=fields)
    for name, c in cols:
        arr[name] = c
    len_types = {k: v[0] for k, v in list_props.items()}
    val_types = {k: v[1] for k, v in list_props.items()}
    el = plyfile.PlyElement.describe(
        arr,
        "vertex",
        len_types=len_types,
        val_types=val_types,
        comments=meta.get("ply_vertex_comments", []),
    )
    text = bool(meta.get("ply_text", False)) if ascii_ is None else bool(ascii_)
    elements = [el] + list(meta.get("ply_other_elements", []))
    ply = plyfile.PlyData(
        elements,
        text=text,
        byte_order="<" if not text else "=",
        comments=comments,
        obj_info=meta.get("ply_obj_info", []),
    )
    with open(tmp, "wb") as f:
        ply.write(f)
