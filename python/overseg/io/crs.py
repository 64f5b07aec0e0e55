"""Coordinate reference systems: WKT / EPSG from ``meta`` and the ``.prj`` sidecar of
formats that cannot carry a CRS themselves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import InputError
from .atomic import commit, discard, partial_path

PRJ_FORMATS = ("text", "npy", "kitti")  # formats whose CRS goes to a .prj sidecar (WKT)


def _clean_wkt(wkt: Any) -> str | None:
    """One-line WKT (newlines and runs of blanks collapsed, trailing NULs dropped)."""
    if not isinstance(wkt, str):
        return None
    text = " ".join(wkt.replace("\x00", " ").split())
    return text or None


def crs_of(meta: dict[str, Any]) -> tuple[str | None, int | None]:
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


def write_prj(p: Path, meta: dict[str, Any]) -> None:
    """``name.prj`` (ESRI convention: the CRS as one WKT line) next to ``p`` when the cloud
    has a WKT CRS; an existing sidecar is left alone when it has none."""
    wkt, _ = crs_of(meta)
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


def read_prj(p: Path, meta: dict[str, Any]) -> None:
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
