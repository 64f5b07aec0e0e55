"""Delimited text point files (.xyz/.txt/.csv/.pts/.asc): detected delimiter and header,
block parsing with ``np.fromstring``, exact shortest number formats on write."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from .cloud import PointCloud, find_name, flat_columns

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


_QUOTED = r'"(?:[^"]|"")*"'  # RFC 4180: a field in double quotes, "" is one quote


def _header_names(line: bytes) -> list[str]:
    """The names of a header line. Names in double quotes (RFC 4180, as :func:`write_text`
    writes names that hold the delimiter, a quote, a line break or blanks) are unquoted;
    other names lose surrounding quotes and blanks."""
    if b'"' not in line:
        toks = _split(line, _detect_delim(line))
        return [t.decode("utf-8", "replace").strip("\"'") for t in toks]
    text = line.decode("utf-8", "replace")
    delim = _detect_delim(re.sub(_QUOTED, "", text).encode())
    sep = r"\s+" if delim is None else re.escape(delim.decode())
    plain = r'[^"\s]+' if delim is None else rf'[^"{re.escape(delim.decode())}]+'
    fields: list[list[str]] = [[]]
    for tok in re.findall(rf"{_QUOTED}|{sep}|{plain}|\"", text):
        if re.fullmatch(sep, tok):
            fields.append([])
        elif tok.startswith('"') and len(tok) > 1 and tok.endswith('"'):
            fields[-1].append(tok[1:-1].replace('""', '"'))
        else:
            fields[-1].append(tok.strip())
    return ["".join(f) for f in fields]


def _header_name(name: str, delim: str) -> str:
    """``name`` as written in a header: in double quotes (a quote doubled) when it holds a
    delimiter the reader detects (comma, semicolon, tab), a quote, a line break or blanks at
    its ends (or any blank with a blank delimiter), or reads as a number; else as it is."""
    blank = delim.isspace() and any(c.isspace() for c in name)
    special = any(c in name for c in (delim, ",", ";", "\t", '"', "\n", "\r"))
    special = special or name != name.strip()
    if blank or special or _is_number(name.encode()):
        return '"' + name.replace('"', '""') + '"'
    return name


def read_text(p: Path) -> PointCloud:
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
            comment_names = [
                t.decode("utf-8", "replace") for t in _split(body, _detect_delim(body)) if t
            ]
            pos = nxt
            continue
        while names is None and line.count(b'"') % 2 and nl >= 0:
            nl = data.find(b"\n", nxt)  # a quoted name holds a line break: the header goes on
            end = n_total if nl < 0 else nl
            line = data[pos:end].strip()
            lineno += 1
            nxt = end + 1
        toks = _split(line, _detect_delim(line))
        if names is None and not all(_is_number(t) for t in toks if t):
            names = _header_names(line)
            pos = nxt
            continue
        if len(toks) == 1 and _is_number(toks[0]) and names is None and first is None:
            # .pts style: a point count line before the data
            nl2 = data.find(b"\n", nxt)
            nline = data[nxt : n_total if nl2 < 0 else nl2].strip()
            if len(_split(nline, _detect_delim(nline))) >= 3:
                pos = nxt
                continue
        first = line
        break
    if first is None:
        if names is not None and len(names) >= 3:  # a header and no rows: an empty cloud
            names = _dedupe(names)
            xi = _xyz_columns(names, p)
            delim0 = b"," if b"," in data else (b";" if b";" in data else None)
            return PointCloud(
                xyz=np.zeros((0, 3)),
                attributes={nm: np.zeros(0) for j, nm in enumerate(names) if j not in xi},
                meta={
                    "format": "text",
                    "text_delimiter": delim0.decode() if delim0 else " ",
                    "text_header": True,
                    "text_columns": names,
                    "text_xyz_names": [names[j] for j in xi],
                },
            )
        raise InputError(f"{p}: no numeric data lines found")
    delim = _detect_delim(first)
    ncols = len(_split(first, delim))
    if ncols > _TEXT_MAX_COLUMNS:
        raise InputError(
            f"{p}: line {lineno}: {ncols} columns; a point file has at most {_TEXT_MAX_COLUMNS}"
        )
    if ncols < 3:
        raise InputError(f"{p}: line {lineno}: expected at least 3 columns (x y z), got {ncols}")
    if names is not None and len(names) != ncols:
        raise InputError(f"{p}: the header names {len(names)} columns but the data has {ncols}")
    if (
        names is None
        and comment_names is not None
        and len(comment_names) == ncols
        and not all(_is_number(t.encode()) for t in comment_names)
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
        raise InputError(
            f"{p}: ragged rows: {vals.size} values are not a multiple of {ncols} columns"
        )
    M = vals.reshape(-1, ncols)
    had_header = names is not None
    if names is None:
        names = ["x", "y", "z"] + [f"col{i}" for i in range(3, ncols)]
    names = _dedupe(names)
    xi = _xyz_columns(names, p)
    xyz = M[:, xi]
    attrs = {nm: np.ascontiguousarray(M[:, j]) for j, nm in enumerate(names) if j not in xi}
    meta = {
        "format": "text",
        "text_delimiter": delim.decode()
        if delim is not None
        else ("\t" if b"\t" in first else " "),
        "text_header": had_header,
        "text_columns": names,
        "text_xyz_names": [names[j] for j in xi],
    }
    return PointCloud(xyz=xyz, attributes=attrs, meta=meta)


def _xyz_columns(names: list[str], p: Path) -> list[int]:
    """Indices of the x, y, z columns (names compared without a leading ``//``): the exact
    name first, else the one name equal to it ignoring case; the first three columns when a
    coordinate has no name."""
    bare = [nm.lstrip("/") for nm in names]
    found = [find_name(bare, c, f"{p}: text columns") for c in ("x", "y", "z")]
    if None in found:
        return [0, 1, 2]
    return [bare.index(nm) for nm in found]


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
        raise InputError(
            f"{p}: line {line_base + ln + 1}: expected {ncols} values, got {int(per_line[ln])}"
        )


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
                f"{p}: line {line_base + i + 1}: expected {ncols} values, got {len(toks)} "
                f"({s[:80].decode('utf-8', 'replace')!r})"
            )
        for t in toks:
            if not _is_number(t):
                raise InputError(
                    f"{p}: line {line_base + i + 1}: cannot parse "
                    f"{t[:40].decode('utf-8', 'replace')!r} as a number"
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
        p10 = 10.0**d
        if big * p10 >= 2.0**53:
            break
        if np.array_equal(np.rint(v * p10) / p10, v):
            return f"%.{d}f"
    return "%r"


def _check_text_integers(names: list[str], cols: list[np.ndarray]) -> None:
    """Text rows are formatted from float64: integers beyond 2**53 would change."""
    for nm, c in zip(names, cols):
        if c.size and np.issubdtype(c.dtype, np.integer):
            lo, hi = int(c.min()), int(c.max())
            if lo < -(2**53) or hi > 2**53:
                raise InputError(
                    f"cloud.attributes[{nm!r}]: {c.dtype} values in [{lo}, {hi}] cannot be "
                    "written exactly as text (integers up to 2**53): write .las/.laz, .npz "
                    "or .npy instead"
                )


def check_text(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> None:
    """Raise the InputError that :func:`write_text` would raise, without writing."""
    names, cols = flat_columns(cloud, attrs)
    _check_text_integers(names, cols)


def write_text(
    tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii
) -> None:
    names, cols = flat_columns(cloud, attrs)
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
    _check_text_integers(names, cols)
    fmts = []
    for c in cols:
        if np.issubdtype(c.dtype, np.integer) or c.dtype == bool:
            fmts.append("%d")
        else:
            fmts.append(_float_format(c))
    row = delim.join(fmts) + "\n"
    ncol = len(cols)
    step = 200_000
    with open(tmp, "w", newline="\n") as f:
        if header:
            f.write(delim.join(_header_name(nm, delim) for nm in names) + "\n")
        for s in range(0, len(cloud), step):
            M = np.empty((min(step, len(cloud) - s), ncol), np.float64)
            for j, c in enumerate(cols):
                M[:, j] = c[s : s + step]
            flat = M.ravel().tolist()
            k = len(M)
            f.write((row * k) % tuple(flat))
