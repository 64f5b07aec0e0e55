"""Format names: the extension table and the sniffing of unknown extensions."""

from __future__ import annotations

import re
from typing import Any

from ..errors import InputError
from .cloud import PathLike, as_path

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


def detect_format(path: PathLike, head: bytes | None = None) -> str:
    """Format name of ``path`` from its extension, else from its first bytes."""
    p = as_path(path)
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


def check_format(fmt: Any) -> str:
    names = sorted(set(FORMATS.values()))
    if fmt == "xyz" or fmt == "csv" or fmt == "txt":
        return "text"
    if not isinstance(fmt, str) or fmt.lower() not in names:
        raise InputError(f"format: expected one of {names}, got {fmt!r}")
    return fmt.lower()
