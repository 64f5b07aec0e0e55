"""Interactive 3D view of a segmented cloud as one self-contained HTML file: :func:`write_view`.

The page needs no network access: the viewer (plain WebGL 1, in
``_view_template.html``) and the data are inlined. The cloud is subsampled to a point
budget (a uniform random sample with a fixed seed); each shown point carries its
coordinates quantised to uint16 over the bounding box, the index of its superpoint in each
hierarchy level (uint16 or uint32) and its label index (uint8 or uint16), all base64
encoded. Per-superpoint tables hold the id, the size and majority label with its purity
(over the full cloud, not the sample) and the palette colour of :mod:`overseg.colorize`
(touching superpoints get different colours).

Colour modes: each superpoint level, labels, the error map (points whose label differs from
their superpoint's majority label, red), the original RGB and height. A click shows the
superpoint under the cursor (the front-most point projected within a few pixels, searched on
the CPU) with its id, size and majority label.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .validation import (
    as_index_array,
    as_path,
    as_points,
    check_count,
    check_mapping,
    describe,
)

__all__ = ["write_view", "view_cloud", "DEFAULT_BUDGET", "superpoint_fields"]

DEFAULT_BUDGET = 2_000_000
TEMPLATE = "_view_template.html"
_DATA_MARK = "__OVERSEG_DATA__"


#: what the ``levels`` of :func:`write_view` are
LEVELS_KIND = "a dict of superpoint field name -> (N,) ids"


def _b64(a: np.ndarray) -> dict[str, str]:
    a = np.ascontiguousarray(a)
    dt = a.dtype.newbyteorder("<")
    return {
        "dtype": a.dtype.name,
        "b64": base64.b64encode(a.astype(dt, copy=False).tobytes()).decode("ascii"),
    }


def embed_json(data: Any) -> str:
    """``data`` as JSON that is safe inside ``<script type="application/json">``: ``<``, ``>``
    and ``&`` are written as ``\\u003c`` / ``\\u003e`` / ``\\u0026`` (JSON.parse reads them back),
    so no string in it (a file name, a field name) can close the element or open a
    ``<!--<script`` sequence that makes the HTML parser swallow the viewer's script."""
    text = json.dumps(data, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _smallest_uint(n_values: int) -> type:
    return np.uint8 if n_values <= 0xFF else (np.uint16 if n_values <= 0xFFFF else np.uint32)


def _sample(n: int, budget: int, seed: int) -> np.ndarray:
    if n <= budget:
        return np.arange(n, dtype=np.int64)
    return np.sort(np.random.default_rng(seed).choice(n, size=budget, replace=False))


def _majority(
    inv: np.ndarray, n_sp: int, lab: np.ndarray | None, n_lab: int
) -> tuple[np.ndarray, np.ndarray]:
    """Majority label index (-1: no labeled point) and its share in permille per superpoint
    (ties -> smallest label)."""
    maj = np.full(n_sp, -1, np.int32)
    purity = np.zeros(n_sp, np.uint16)
    if lab is None:
        return maj, purity
    ok = lab >= 0
    if not ok.any():
        return maj, purity
    key = inv[ok].astype(np.int64) * n_lab + lab[ok]
    uniq, cnt = np.unique(key, return_counts=True)
    sp = uniq // n_lab
    order = np.lexsort((-cnt, sp))
    first = np.ones(len(order), bool)
    first[1:] = sp[order][1:] != sp[order][:-1]
    best = order[first]
    labeled = np.bincount(sp, weights=cnt, minlength=n_sp)
    maj[sp[best]] = (uniq[best] % n_lab).astype(np.int32)
    purity[sp[best]] = np.round(1000.0 * cnt[best] / labeled[sp[best]]).astype(np.uint16)
    return maj, purity


def _rgb8(rgb: Any, n: int) -> np.ndarray | None:
    if rgb is None:
        return None
    a = np.asarray(rgb)
    if a.shape != (n, 3) or not np.issubdtype(a.dtype, np.number):
        raise InputError(f"rgb: expected an (N, 3) numeric array with N={n}, got shape {a.shape}")
    if a.size and a.max() > 255:  # 16-bit colours (LAS)
        a = a.astype(np.float64) / 257.0
    return np.clip(np.round(a), 0, 255).astype(np.uint8)


def write_view(
    path: str | os.PathLike,
    xyz: Any,
    levels: Mapping[str, Any] | None = None,
    *,
    labels: Any = None,
    label_names: Sequence[str] | None = None,
    label_field: str | None = None,
    rgb: Any = None,
    budget: int = DEFAULT_BUDGET,
    title: str | None = None,
    point_size: float | None = None,
    seed: int = 0,
    threads: int = 0,
) -> Path:
    """Write an interactive WebGL view of a cloud to one HTML file.

    Parameters
    ----------
    path : output ``.html`` file.
    xyz : (N, 3) coordinates (any scale).
    levels : mapping name -> (N,) int ids >= 0
        Superpoint fields to colour by (e.g. ``{"superpoint": ids}`` plus hierarchy levels
        ``superpoint_1``...). The first one is the default colouring.
    labels : (N,) int, optional
        Semantic labels (-1 = unlabeled): label colouring and the error map.
    label_names : names of labels ``0..C-1``; by default the raw label values are shown.
    label_field : name shown for the labels.
    rgb : (N, 3) original colours (8 or 16 bit), optional.
    budget : most points shown (a fixed-seed uniform sample; sizes and majorities are
        computed on every point).
    title : page heading (default: the file name).
    point_size : initial point size in pixels (default 2, 3 for small clouds).

    Returns the written path.
    """
    from .colorize import PALETTE, superpoint_adjacency, superpoint_palette

    p = Path(os.fspath(as_path(path, "path")))
    if not p.parent.exists():
        raise InputError(f"{p}: directory {p.parent} does not exist")
    pts = as_points(xyz, "xyz")
    n = len(pts)
    if n == 0:
        raise InputError("xyz: expected at least one point to show, got 0")
    budget = check_count(budget, "budget")
    levels = {} if levels is None else dict(check_mapping(levels, "levels", (), LEVELS_KIND))
    lab = None if labels is None else as_index_array(labels, "labels", length=n, low=-1)
    lab_compact, names = None, []
    if lab is not None:
        if label_names is not None:
            names = [str(s) for s in label_names]
            if lab.size and lab.max() >= len(names):
                raise InputError(
                    f"labels: value {int(lab.max())} has no name (label_names has {len(names)})"
                )
            lab_compact = lab
        else:
            vals = np.unique(lab[lab >= 0])
            names = [str(int(v)) for v in vals]
            lab_compact = np.where(lab >= 0, np.searchsorted(vals, lab), -1)
    n_lab = max(len(names), 1)
    idx = _sample(n, int(budget), seed)
    lo = pts.min(axis=0).astype(np.float64)
    hi = pts.max(axis=0).astype(np.float64)
    span = np.where(hi > lo, hi - lo, 1.0)
    q = np.round((pts[idx].astype(np.float64) - lo) / span * 65535.0).astype(np.uint16)

    out_levels = []
    for name, ids in levels.items():
        sp = as_index_array(ids, f"levels[{name!r}]", length=n, low=0)
        uniq, inv = np.unique(sp, return_inverse=True)
        inv = inv.reshape(-1)
        s = len(uniq)
        edges = superpoint_adjacency(pts, inv, threads=threads)
        _, color = superpoint_palette(np.arange(s), edges)
        maj, purity = _majority(inv, s, lab_compact, n_lab)
        out_levels.append({
            "field": str(name),
            "count": int(s),
            "index": _b64(inv[idx].astype(_smallest_uint(s - 1 if s else 0))),
            "ids": _b64(uniq.astype(np.uint32)),
            "sizes": _b64(np.bincount(inv, minlength=s).astype(np.uint32)),
            "majority": _b64(maj),
            "purity": _b64(purity),
            "color": _b64(color.astype(np.uint8)),
        })
    data: dict[str, Any] = {
        "title": title if title is not None else p.stem,
        "n": int(len(idx)),
        "n_total": int(n),
        "lo": lo.tolist(),
        "hi": (lo + span).tolist(),
        "xyz": _b64(q.reshape(-1)),
        "levels": out_levels,
        "palette": PALETTE.astype(int).tolist(),
        "point_size": (
            float(point_size) if point_size is not None else (3.0 if len(idx) < 200_000 else 2.0)
        ),
    }
    if lab_compact is not None:
        li = (lab_compact[idx] + 1).astype(_smallest_uint(len(names) + 1))
        data["labels"] = {"index": _b64(li), "names": names, "field": label_field or ""}
    rgb8 = _rgb8(rgb, n)
    if rgb8 is not None:
        data["rgb"] = _b64(rgb8[idx].reshape(-1))
    template = resources.files("overseg").joinpath(TEMPLATE).read_text(encoding="utf-8")
    text = embed_json(data)
    html = template.replace(_DATA_MARK, text, 1)
    from .io.atomic import atomic_write

    try:
        atomic_write(p, lambda tmp: tmp.write_text(html, encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


def _is_id_field(values: Any) -> bool:
    a = np.asarray(values)
    if a.ndim != 1:
        return False
    if np.issubdtype(a.dtype, np.integer):
        return True
    # text formats read every column back as float64
    return bool(
        np.issubdtype(a.dtype, np.floating)
        and np.all(np.isfinite(a))
        and np.all(a == np.round(a))
        and (a.size == 0 or a.min() >= 0)
    )


def superpoint_fields(attributes: Mapping[str, Any], field: str = "superpoint") -> list[str]:
    """``field`` and the hierarchy levels ``field_*`` (integer ids, or integer-valued floats as
    read from text files) among ``attributes``."""
    check_mapping(attributes, "attributes", (), "a dict of field name -> values")
    if not isinstance(field, str):
        raise InputError(f"field: expected a field name (str), got {describe(field)}")
    out = [field] if field in attributes else []
    for k, v in attributes.items():
        if k.startswith(field + "_") and _is_id_field(v):
            out.append(k)
    return out


def view_cloud(
    cloud: Any,
    path: str | os.PathLike,
    *,
    field: str = "superpoint",
    labels: Any = None,
    label_names: Sequence[str] | None = None,
    label_field: str | None = None,
    budget: int = DEFAULT_BUDGET,
    title: str | None = None,
    threads: int = 0,
) -> Path:
    """:func:`write_view` of a :class:`~overseg.io.PointCloud`: its ``field`` and
    ``field_*`` levels, ``labels`` (default: none), and its RGB (the pre-colourisation
    ``orig_*`` colours when present)."""
    from .colorize import ORIGINAL_COLOR_FIELDS
    from .io import PointCloud

    if not isinstance(cloud, PointCloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {type(cloud).__name__}")
    attrs = cloud.attributes
    names = superpoint_fields(attrs, field)
    if not names:
        raise InputError(
            f"field: the cloud has no superpoint field {field!r} "
            f"(fields: {', '.join(sorted(attrs)) or 'none'})"
        )
    rgb = None
    for cols in (ORIGINAL_COLOR_FIELDS, ("red", "green", "blue")):
        if all(c in attrs for c in cols):
            rgb = np.stack([np.asarray(attrs[c]) for c in cols], axis=1)
            break
    return write_view(
        path,
        cloud.xyz,
        {k: attrs[k] for k in names},
        labels=labels,
        label_names=label_names,
        label_field=label_field,
        rgb=rgb,
        budget=budget,
        title=title,
        threads=threads,
    )
