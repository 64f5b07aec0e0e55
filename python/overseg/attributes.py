"""The scan attributes the segmentation uses: which, normalised how, and what was absent.

:func:`point_attributes` turns a :class:`~overseg.io.PointCloud` (or a dict of per-point
fields; a bare ``(N, 3)`` array has none and stays geometry-only) and a spec into per-point
columns, their names and an :class:`AttributeReport` of what was used and what the scan
lacked; nothing is silently zero-filled. It is the one rule of
``segment(PointCloud, attributes=spec)`` and of the CLI's ``--features spec`` (``overseg
segment FILE``), both through :func:`overseg.pipeline.inputs.attribute_columns`, so a file
gives the same superpoints through both:

``"none"`` (or None)
    No columns.
``"auto"``
    Every known attribute the scan has, in this order: ``intensity``, ``red``, ``green``,
    ``blue`` (the CLI's former ``auto`` columns, first and in their order), ``nir``, then the return
    columns ``return_ratio``, ``number_of_returns``, ``is_last``, ``is_single``. A field that
    is constant over the scan carries nothing (LAS files store 0 where a sensor recorded no
    colour or intensity) and is left out; the report names it under ``constant``.
a list (``"intensity,red"`` or a sequence of names)
    Those fields, in that order. ``"rgb"`` (or ``"colour"``/``"color"``) stands for red,
    green, blue; ``"returns"`` (or ``return_number`` / ``number_of_returns``) for the four
    return columns; any other field of the cloud is used as is (robustly normalised, one
    column per value of a multi-valued field). A named field the scan lacks raises
    :class:`~overseg.errors.InputError` (``missing="error"``) or is reported absent
    (``missing="skip"``).

Normalisation (``normalise=True``, the default) is robust and per scan, so that scans of
other sensors, flights and years are comparable:

- **intensity**: ``(x - median) / (1.4826 MAD)`` per scan. When the cloud has a
  ``point_source_id`` with several values (flight lines, whose intensity calibration
  differs), the lines are first brought to one calibration where they overlap
  (:func:`align_flight_lines`: a gain and an offset per line, from the surfaces both lines
  saw) and then standardised together; a line that overlaps no other (or a dict without
  coordinates) is standardised by its own statistics, and one with fewer than
  ``MIN_LINE_POINTS`` points by the scan's;
- **colour and NIR**: the colour depth is detected (16-bit when any value of the channels
  exceeds 255, else 8-bit) and values scaled to [0, 1], then robustly standardised per scan
  like intensity (one median / MAD per channel);
- **returns**: fixed scales that mean the same in every scan: ``return_ratio`` =
  return_number / number_of_returns (1 = last return), ``number_of_returns`` as
  ``(n - 1) / 4`` clipped to [0, 1], ``is_last`` and ``is_single`` as 0/1 flags; a return
  number of 0 or above the number of returns (invalid in LAS) is clamped and counted in the
  report;
- other fields: robust per scan.

A spread of zero falls back to the IQR / 1.349, then to the standard deviation, then to 1
(the column is reported ``constant``); standardised values are clipped to +-``CLIP``. With
``normalise=False`` the columns are the raw field values (float64 as the CLI gives them)
and the return columns as above. NaN or inf in a used field raises InputError.

The rule is a fit and an apply: :func:`fit_attributes` fits it on a scan (which columns, the
colour depth, the per-column median / spread, the per-line gain / offset) into a small frozen
:class:`AttributeNormaliser`, whose ``apply(points)`` gives the columns of any of the scan's
points, per point; ``point_attributes(cloud)`` is ``fit_attributes(cloud).apply(cloud)``
(tiled and streamed runs fit once and apply per tile). :func:`neighbour_differences` and
:func:`edge_differences` give per-voxel / per-edge attribute differences (vectorised numpy).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .validation import as_array, as_float_array, as_index_array, as_list, check_positive, describe

__all__ = [
    "AUTO_ORDER",
    "RETURN_COLUMNS",
    "CLIP",
    "MIN_LINE_POINTS",
    "AttributeReport",
    "AttributeColumns",
    "ColumnRule",
    "AttributeNormaliser",
    "point_attributes",
    "fit_attributes",
    "spec_fields",
    "parse_spec",
    "robust_standardise",
    "align_flight_lines",
    "colour_depth",
    "neighbour_differences",
    "edge_differences",
]

#: the fields ``"auto"`` looks for, in column order (the CLI's intensity, red, green, blue first)
AUTO_ORDER: tuple[str, ...] = (
    "intensity", "red", "green", "blue", "nir", "return_number", "number_of_returns",
)  # fmt: skip
#: the columns derived from return_number and number_of_returns
RETURN_COLUMNS: tuple[str, ...] = ("return_ratio", "number_of_returns", "is_last", "is_single")
CLIP = 10.0  # standardised values are clipped to +-CLIP
LINE_CELL = 2.0  # metres: the grid on which overlapping flight lines are compared
MIN_OVERLAP_CELLS = 20  # cells two lines must share to align them
MIN_LINE_POINTS = 32  # a flight line with fewer points uses the scan-wide statistics
_MAD_TO_SIGMA = 1.4826
_COLOUR = ("red", "green", "blue")
_GROUPS = {"rgb": _COLOUR, "colour": _COLOUR, "color": _COLOUR}
_RETURN_NAMES = ("returns", "return_number", "number_of_returns")
_STATS = ("mean_abs", "max_abs", "mean")


@dataclass(frozen=True)
class AttributeReport:
    """What :func:`point_attributes` used and what it did not find.

    Attributes
    ----------
    spec : the spec as given ("auto", "none" or the tuple of names)
    used : source fields read, in column order (e.g. ``("intensity", "red", ...)``)
    absent : fields the spec asked for (auto: every known one) that the cloud lacks
    constant : fields left out by ``auto`` (or kept by a list) because they do not vary
    columns : names of the output columns
    per_line : whether intensity was normalised per flight line (``point_source_id``)
    n_lines : distinct point_source_id values (0 when the field is absent)
    line_calibration : per line, how its intensity was brought to the others'
        (:func:`align_flight_lines`): point_source_id, gain, offset, method ("reference",
        "overlap", "own" or "scan")
    colour_depth : 8 or 16 (bits) when colour was used, else None
    nir_depth : 8 or 16 when NIR was used, else None
    invalid_returns : points whose return numbers were clamped (0, or above the count)
    normalised : whether the columns are standardised
    """

    spec: Any
    used: tuple[str, ...]
    absent: tuple[str, ...]
    constant: tuple[str, ...]
    columns: tuple[str, ...]
    per_line: bool = False
    n_lines: int = 0
    line_calibration: tuple = ()
    colour_depth: int | None = None
    nir_depth: int | None = None
    invalid_returns: int = 0
    normalised: bool = True

    def to_dict(self) -> dict:
        """JSON-ready: lists for the tuples (:meth:`from_dict` reads it back)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AttributeReport:
        """The report of :meth:`to_dict`."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class AttributeColumns:
    """Per-point attribute columns: ``values`` (N, C) float32 (float64 raw with
    ``normalise=False``), their ``names`` and the ``report``."""

    values: np.ndarray
    names: tuple[str, ...]
    report: AttributeReport = field(repr=False)

    @property
    def features(self) -> np.ndarray | None:
        """``values``, or None without columns (what ``segment(features=...)`` takes)."""
        return self.values if self.values.shape[1] else None


# ------------------------------------------------------------------ normalisation helpers


def _center_spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column of (n, C): the median and 1.4826 MAD, falling back (only where the MAD is
    0) to IQR/1.349, then the standard deviation, then 0."""
    med = np.median(x, axis=0)
    sp = _MAD_TO_SIGMA * np.median(np.abs(x - med), axis=0)
    flat = np.flatnonzero(sp <= 1e-12)
    if len(flat):
        q75, q25 = np.percentile(x[:, flat], [75, 25], axis=0)
        iqr = (q75 - q25) / 1.349
        std = x[:, flat].std(axis=0)
        sp[flat] = np.where(iqr > 1e-12, iqr, np.where(std > 1e-12, std, 0.0))
    return med, sp


def robust_standardise(
    x: Any, groups: Any = None, *, min_group: int = MIN_LINE_POINTS, clip: float = CLIP
) -> np.ndarray:
    """``(x - median) / spread`` per column, clipped to +-``clip`` (float64).

    The spread is 1.4826 MAD, else IQR / 1.349, else the standard deviation, else 1 (a
    constant column becomes 0). With ``groups`` (one integer per row, e.g. the
    ``point_source_id``), each group with at least ``min_group`` rows is standardised by
    its own statistics, the others by those of all rows.
    """
    a = as_float_array(x, "x")
    one = a.ndim == 1
    if one:
        a = a[:, None]
    if len(a) == 0:
        return np.zeros_like(a[:, 0] if one else a)
    out = _scale(a, *_center_spread(a), clip)
    if groups is not None:
        groups = as_index_array(groups, "groups", length=len(a))
        ids, inv, counts = np.unique(groups, return_inverse=True, return_counts=True)
        for j in np.flatnonzero(counts >= min_group) if len(ids) > 1 else ():
            rows = np.flatnonzero(inv == j)
            out[rows] = _scale(a[rows], *_center_spread(a[rows]), clip)
    return out[:, 0] if one else out


def align_flight_lines(
    xyz: Any,
    values: Any,
    lines: Any,
    *,
    cell: float = LINE_CELL,
    min_cells: int = MIN_OVERLAP_CELLS,
) -> tuple[np.ndarray, list[dict]]:
    """Bring the intensity of overlapping flight lines to one calibration.

    The points are binned on a ``cell`` metre grid in x, y, and each line's median value per
    cell is taken. Starting from the line with most points, the line that shares most cells
    with the lines aligned so far is aligned next: the shared cells hold the same surfaces
    for both, so a least-squares line through the quantiles 5, 10, ..., 95 % of its cell
    medians against those of the aligned lines (over the same cells) gives its gain and
    offset. A line sharing fewer than ``min_cells`` cells with the aligned ones is left as it
    is (``method="none"``).

    Returns the aligned values (float64) and per line a dict ``point_source_id, gain,
    offset, method ("reference", "overlap" or "none"), cells`` (shared cells used).
    """
    pts, v = as_float_array(xyz, "xyz"), as_float_array(values, "values").reshape(-1)
    ln = as_array(lines, "lines").reshape(-1)
    if pts.ndim != 2 or pts.shape[1] < 2 or len(pts) != len(v) or len(ln) != len(v):
        raise InputError(
            f"align_flight_lines: expected (N, 3) xyz, N values and N line ids, got "
            f"{describe(pts)}, {describe(v)}, {describe(ln)}"
        )
    cell = check_positive(cell, "cell")
    out = v.copy()
    if len(v) == 0:
        return out, []
    ids, inv, counts = np.unique(ln, return_inverse=True, return_counts=True)
    ij = np.floor((pts[:, :2] - pts[:, :2].min(0)) / cell).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.argsort(inv, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(counts)])
    rows = [order[bounds[j]:bounds[j + 1]] for j in range(len(ids))]
    med = [_group_medians(key[r], v[r]) for r in rows]  # (cells, medians) per line
    gain = np.ones(len(ids))
    offset = np.zeros(len(ids))
    method = ["none"] * len(ids)
    shared = [0] * len(ids)
    ref = int(np.argmax(counts))
    method[ref] = "reference"
    ref_cells, ref_vals = med[ref]
    todo = set(range(len(ids))) - {ref}
    while todo:
        best, best_n = -1, 0
        for j in sorted(todo):
            n_common = len(np.intersect1d(med[j][0], ref_cells, assume_unique=True))
            if n_common > best_n:
                best, best_n = j, n_common
        if best < 0 or best_n < min_cells:
            break
        # the same surfaces seen by both: match the paired cell medians' quantiles
        cj, mj = med[best]
        _, ia, ib = np.intersect1d(cj, ref_cells, assume_unique=True, return_indices=True)
        g, o = _quantile_fit(mj[ia], ref_vals[ib])
        gain[best], offset[best], method[best], shared[best] = g, o, "overlap", len(ia)
        cells_all = np.concatenate([ref_cells, cj])
        vals_all = np.concatenate([ref_vals, g * mj + o])
        ref_cells, first = np.unique(cells_all, return_index=True)  # aligned medians win
        ref_vals = vals_all[first]
        todo.discard(best)
    out = gain[inv] * v + offset[inv]
    calib = [
        {"point_source_id": ids[j].item(), "gain": float(gain[j]), "offset": float(offset[j]),
         "method": method[j], "cells": int(shared[j])}
        for j in range(len(ids))
    ]  # fmt: skip
    return out, calib


def _group_medians(keys: np.ndarray, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique keys and the median of ``vals`` within each."""
    order = np.lexsort((vals, keys))
    k, v = keys[order], vals[order]
    uk, start, cnt = np.unique(k, return_index=True, return_counts=True)
    lo = start + (cnt - 1) // 2
    hi = start + cnt // 2
    return uk, 0.5 * (v[lo] + v[hi])


def _quantile_fit(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Gain and offset of ``b ~ gain * a + offset`` for paired samples of the same surfaces:
    least squares through their quantiles 5, 10, ..., 95 % (robust to outliers and to the
    clusters of a few materials); gain 1 and the median difference when either does not
    vary. The gain is kept within [0.2, 5]."""
    q = np.arange(5.0, 96.0, 5.0)
    qa, qb = np.percentile(a, q), np.percentile(b, q)
    if np.ptp(qa) > 0 and np.ptp(qb) > 0:
        g = float(np.polyfit(qa, qb, 1)[0])
        g = float(np.clip(g, 0.2, 5.0)) if np.isfinite(g) and g > 0 else 1.0
        return g, float(np.mean(qb) - g * np.mean(qa))
    return 1.0, float(np.median(b - a))


def colour_depth(*channels: np.ndarray) -> int:
    """16 when any value of the channels exceeds 255, else 8 (bits per channel)."""
    arrs = [as_array(c, "channels") for c in channels]
    return 16 if max((float(np.max(a)) if a.size else 0.0 for a in arrs), default=0.0) > 255 else 8


# ------------------------------------------------------------------ the field table


def _fields(cloud: Any) -> tuple[dict[str, Any], int | None]:
    if isinstance(cloud, Mapping):
        attrs = dict(cloud)
        n = None
    elif hasattr(cloud, "attributes") and hasattr(cloud, "xyz"):
        attrs = dict(cloud.attributes)
        n = len(cloud.xyz)
    elif getattr(cloud, "ndim", None) == 2 and hasattr(cloud, "shape"):
        attrs, n = {}, int(cloud.shape[0])  # a bare (N, 3) array: geometry only
    else:
        raise InputError(
            f"cloud: expected a PointCloud or a dict of per-point fields, got {describe(cloud)}"
        )
    return attrs, n


def _lookup(attrs: Mapping[str, Any], name: str) -> str | None:
    """The cloud's field for a canonical name: exact, then case-insensitive, then
    CloudCompare's ``scalar_`` prefix."""
    if name in attrs:
        return name
    low = {k.lower(): k for k in attrs}
    for cand in (name.lower(), "scalar_" + name.lower()):
        if cand in low:
            return low[cand]
    return None


def _column(attrs, key: str, n: int | None, name: str) -> np.ndarray:
    a = as_array(attrs[key], f"cloud.attributes[{key!r}]")
    if a.ndim == 0 or (n is not None and a.shape[0] != n):
        want = f"{n} rows" if n is not None else "one value per point"
        raise InputError(f"cloud.attributes[{key!r}]: expected {want}, got {describe(a)}")
    if a.dtype == bool:
        a = a.astype(np.uint8)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise InputError(f"cloud.attributes[{key!r}]: expected numbers, got {describe(a)}")
    a = a.reshape(a.shape[0], -1) if a.ndim > 1 else a
    if np.issubdtype(a.dtype, np.floating) and a.size and not np.isfinite(a).all():
        bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
        raise InputError(
            f"cloud.attributes[{key!r}] ({name}): NaN or inf in {int(bad.sum())} point(s) "
            f"(first at row {int(np.flatnonzero(bad)[0])}); fill or drop them first"
        )
    return a


def parse_spec(spec: Any) -> tuple[str, tuple[str, ...]]:
    """``("none", ())``, ``("auto", ())`` or ``("list", names)`` for a spec (InputError if it is
    none of "auto", "none"/None/"", a comma-separated string or a sequence of names)."""
    if spec is None:
        return "none", ()
    if isinstance(spec, str):
        s = spec.strip()
        if s.lower() in ("none", ""):
            return "none", ()
        if s.lower() == "auto":
            return "auto", ()
        return "list", tuple(p.strip() for p in s.split(",") if p.strip())
    if isinstance(spec, Sequence) and all(isinstance(p, str) for p in spec):
        return "list", tuple(p.strip() for p in spec if p.strip())
    raise InputError(f"attributes: expected 'auto', 'none' or a list of field names, got {spec!r}")


# ------------------------------------------------------------------ fit and apply


@dataclass(frozen=True)
class ColumnRule:
    """How one field of the scan (the two return fields for the return columns) becomes
    columns, with the statistics :func:`fit_attributes` fitted on the scan.

    ``kind``: ``"robust"`` (``(x / divisor - center) / spread`` per column, 0 where the
    spread is 0, clipped to +-``CLIP``), ``"lines"`` (intensity per flight line: ``gain * x +
    offset`` when ``aligned``, then the line's center and spread; ``lines`` holds
    ``(point_source_id, gain, offset, center, spread)`` per line, ``center`` / ``spread`` the
    scan's, for lines the fit did not see), ``"returns"`` (the four return columns) or
    ``"raw"`` (the values as they are). ``fields``: the keys read (``"lines"``: intensity,
    point_source_id; ``"returns"``: return_number, number_of_returns); ``names``: the columns.
    """

    kind: str
    fields: tuple[str, ...]
    names: tuple[str, ...]
    divisor: float = 1.0
    center: tuple[float, ...] = ()
    spread: tuple[float, ...] = ()
    lines: tuple[tuple, ...] = ()
    aligned: bool = False

    def columns(self, attrs: Mapping[str, Any], n: int) -> np.ndarray:
        """(n, C) float64 columns of the fields in ``attrs``."""
        if self.kind == "returns":
            rn, nr = (_column(attrs, k, n, w).astype(np.float64).reshape(n)
                      for k, w in zip(self.fields, ("return_number", "number_of_returns")))
            return _return_columns(rn, nr)[0]
        a = _column(attrs, self.fields[0], n, self.names[0]).astype(np.float64)
        a = a[:, None] if a.ndim == 1 else a.reshape(n, -1)  # (n, C), also for n = 0
        if self.kind == "raw":
            return a
        if self.kind == "robust":
            x = a / self.divisor if self.divisor != 1.0 else a
            return _scale(x, np.asarray(self.center), np.asarray(self.spread))
        ln = _column(attrs, self.fields[1], n, "point_source_id")
        ln = ln if ln.ndim == 1 else ln[:, 0]
        ids = np.asarray([t[0] for t in self.lines])
        table = np.asarray([t[1:] for t in self.lines] + [(1.0, 0.0, *self.center, *self.spread)],
                           np.float64)  # fmt: skip
        row = np.full(n, len(ids), np.int64)  # a line the fit did not see: the scan's statistics
        if len(ids) and n:
            pos = np.minimum(np.searchsorted(ids, ln), len(ids) - 1)
            row = np.where(ids[pos] == ln, pos, row)
        v = a[:, 0]
        x = table[row, 0] * v + table[row, 1] if self.aligned else v
        return _scale(x[:, None], table[row, 2][:, None], table[row, 3][:, None])

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ColumnRule:
        """The rule of ``dataclasses.asdict(rule)`` (after a JSON round trip too)."""
        d = dict(d, lines=tuple(map(tuple, d["lines"])))
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class AttributeNormaliser:
    """The attribute rule fitted on a scan (:func:`fit_attributes`), applied to any of its
    points: a frozen, picklable record of per-column statistics (a few hundred bytes; the
    tiles of a tiled or streamed run each get it). ``apply(fields)`` gives the columns of
    :func:`point_attributes` for those points: fitted on a whole cloud, ``apply`` of the
    cloud is bit-identical to ``point_attributes(cloud)`` and ``apply`` of any subset of its
    points the same rows (every step after the fit is per point)."""

    rules: tuple[ColumnRule, ...]
    report: AttributeReport

    @property
    def names(self) -> tuple[str, ...]:
        """The output columns, in order."""
        return self.report.columns

    @property
    def fields(self) -> tuple[str, ...]:
        """The fields ``apply`` reads, each once, in order."""
        return tuple(dict.fromkeys(k for r in self.rules for k in r.fields))

    def apply(self, cloud: Any) -> np.ndarray:
        """(N, C) columns (float32; float64 raw when fitted with ``normalise=False``) of a
        PointCloud or a dict of per-point fields (at least :attr:`fields`)."""
        attrs, n = _fields(cloud)
        if n is None:  # a dict: the length of the fields read (of any field without one)
            first = [k for k in self.fields if k in attrs] or list(attrs)
            n = len(as_array(attrs[first[0]], first[0])) if first else 0
        for k in (k for k in self.fields if k not in attrs):
            raise InputError(f"attributes: the points have no field {k!r} "
                             f"(the fitted rule reads {', '.join(self.fields)})")  # fmt: skip
        dtype = np.float32 if self.report.normalised else np.float64
        cols = [r.columns(attrs, n) for r in self.rules] or [np.zeros((n, 0))]
        return np.ascontiguousarray(np.concatenate(cols, axis=1).astype(dtype))

    def to_dict(self) -> dict:
        """JSON-ready; :meth:`from_dict` gives an equal record (floats round-trip exactly)."""
        return {"rules": [asdict(r) for r in self.rules], "report": self.report.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AttributeNormaliser:
        """The normaliser of :meth:`to_dict` (after a JSON round trip too)."""
        rules = tuple(ColumnRule.from_dict(r) for r in d["rules"])
        return cls(rules, AttributeReport.from_dict(d["report"]))


def _scale(x: np.ndarray, center, spread, clip: float = CLIP) -> np.ndarray:
    """``(x - center) / spread`` (0 where the spread is 0), clipped to +-``clip``."""
    out = np.where(spread > 0, (x - center) / np.where(spread > 0, spread, 1.0), 0.0)
    return np.clip(out, -clip, clip, out=out)


def _fit_stats(x: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per column of (n, C): the center and spread of :func:`robust_standardise`."""
    if len(x) == 0:
        return (0.0,) * x.shape[1], (0.0,) * x.shape[1]
    med, sp = _center_spread(x)
    return tuple(map(float, med)), tuple(map(float, sp))


def _fit_lines(key: str, src_key: str, v: np.ndarray, lines: np.ndarray, xyz) -> tuple:
    """The "lines" rule of intensity (:func:`align_flight_lines` where lines overlap, else
    each line's or the scan's statistics) and the per-line calibration of the report."""
    ids, inv, counts = np.unique(lines, return_inverse=True, return_counts=True)
    if xyz is not None:
        aligned, calib = align_flight_lines(xyz, v, lines)
    else:
        aligned = v
        calib = [{"point_source_id": i.item(), "gain": 1.0, "offset": 0.0, "method": "none",
                  "cells": 0} for i in ids]  # fmt: skip
    joint = np.array([c["method"] in ("reference", "overlap") for c in calib])
    if joint.sum() < 2:  # nothing overlapped the reference: every line on its own
        joint[:] = False
    scan = _fit_stats(aligned[:, None])
    together = _fit_stats(aligned[joint[inv]][:, None]) if joint.any() else scan
    table = []
    for j in range(len(ids)):
        stats = together
        if not joint[j]:
            own = counts[j] >= MIN_LINE_POINTS
            calib[j]["method"] = "own" if own else "scan"
            stats = _fit_stats(aligned[np.flatnonzero(inv == j)][:, None]) if own else scan
        table.append((ids[j].item(), float(calib[j]["gain"]), float(calib[j]["offset"]),
                      stats[0][0], stats[1][0]))  # fmt: skip
    rule = ColumnRule("lines", (key, src_key), ("intensity",), center=scan[0], spread=scan[1],
                      lines=tuple(table), aligned=xyz is not None)  # fmt: skip
    return rule, tuple(calib)


def _wanted(mode: str, names: tuple[str, ...]) -> list[str]:
    """The fields a spec asks for, in column order ("returns": the two return fields)."""
    if mode == "auto":
        return [*AUTO_ORDER[:-2], "returns"]  # the two return fields give the return columns
    wanted: list[str] = []
    for nm in names if mode == "list" else ():
        group = _GROUPS.get(nm.lower())
        if group:
            wanted += [g for g in group if g not in wanted]
        elif nm.lower() in _RETURN_NAMES:
            if "returns" not in wanted:
                wanted.append("returns")
        elif nm not in wanted:
            wanted.append(nm)
    return wanted


def spec_fields(spec: Any, available: Sequence[str]) -> tuple[str, ...]:
    """The fields among ``available`` (e.g. a LAS file's dimension names) that
    :func:`fit_attributes` may read for ``spec``, point_source_id included when intensity is
    read (what a streamed run copies per point before the fit); a listed field that is not
    available raises InputError."""
    mode, names = parse_spec(spec)
    fields = available if isinstance(available, Mapping) else as_list(available, "available")
    attrs = dict.fromkeys(fields)
    keys: list[str] = []
    for w in _wanted(mode, names):
        for x in ("return_number", "number_of_returns") if w == "returns" else (w,):
            k = _lookup(attrs, x)
            if k is None and mode == "list":
                raise InputError(f"attributes: the points have no field {x!r} "
                                 f"(fields: {', '.join(sorted(attrs))})")  # fmt: skip
            if k is not None and k not in keys:
                keys.append(k)
    src = _lookup(attrs, "point_source_id")
    if src is not None and src not in keys and _lookup(dict.fromkeys(keys), "intensity"):
        keys.append(src)
    return tuple(keys)


def fit_attributes(
    cloud: Any, spec: Any = "auto", *, normalise: bool = True, missing: str = "error"
) -> AttributeNormaliser:
    """The attribute rule of ``spec`` fitted on ``cloud`` (see the module docstring): which
    columns (a field constant over the cloud is left out by ``auto``), the colour depth, the
    per-column median / spread and the per-flight-line gain / offset. Arguments as
    :func:`point_attributes`; ``.apply(points)`` gives the columns of any of the scan's points
    (``point_attributes(cloud)`` is ``fit_attributes(cloud).apply(cloud)``)."""
    if missing not in ("error", "skip"):
        raise InputError(f"missing: expected 'error' or 'skip', got {missing!r}")
    attrs, n = _fields(cloud)
    has_xyz = hasattr(cloud, "xyz") and not isinstance(cloud, Mapping)
    xyz = np.asarray(cloud.xyz) if has_xyz else None
    mode, names = parse_spec(spec)
    if n is None:
        n = next((len(as_array(v, k)) for k, v in attrs.items()), 0)
    rules: list[ColumnRule] = []
    used: list[str] = []
    absent: list[str] = []
    constant: list[str] = []
    info: dict[str, Any] = {"per_line": False, "n_lines": 0, "colour_depth": None,
                            "nir_depth": None, "invalid_returns": 0,
                            "line_calibration": ()}  # fmt: skip

    src_key = _lookup(attrs, "point_source_id")
    lines = None
    if src_key is not None:
        lines = _column(attrs, src_key, n, "point_source_id")
        lines = lines if lines.ndim == 1 else lines[:, 0]
        info["n_lines"] = int(len(np.unique(lines))) if len(lines) else 0

    def lacking(what: str) -> None:
        if mode == "list" and missing == "error":
            raise InputError(
                f"attributes: the cloud has no field {what!r} (fields: {', '.join(sorted(attrs))})"
            )
        absent.append(what)

    # the colour depth is one for the three channels: detected over all that the cloud has
    colour_keys = {c: _lookup(attrs, c) for c in _COLOUR}
    colour_vals = {c: _column(attrs, k, n, c) for c, k in colour_keys.items() if k is not None}

    for w in _wanted(mode, names):
        if w == "returns":
            rk, nk = _lookup(attrs, "return_number"), _lookup(attrs, "number_of_returns")
            if rk is None or nk is None:
                for nm, k in (("return_number", rk), ("number_of_returns", nk)):
                    if k is None:
                        lacking(nm)
                continue
            rn = _column(attrs, rk, n, "return_number").astype(np.float64).reshape(n)
            nr = _column(attrs, nk, n, "number_of_returns").astype(np.float64).reshape(n)
            if mode == "auto" and n and np.all(nr == nr[0]) and np.all(rn == rn[0]):
                constant += ["return_number", "number_of_returns"]
                continue
            info["invalid_returns"] = _return_columns(rn, nr)[1]
            rules.append(ColumnRule("returns", (rk, nk), RETURN_COLUMNS))
            used += [rk, nk]
            continue
        key = colour_keys.get(w) if w in _COLOUR else _lookup(attrs, w)
        if key is None:
            lacking(w)
            continue
        a = colour_vals[w] if w in colour_vals else _column(attrs, key, n, w)
        a2 = a.astype(np.float64)
        a2 = a2[:, None] if a2.ndim == 1 else a2.reshape(n, -1)  # (n, C), also for n = 0
        if n and np.all(a2 == a2[:1]):
            constant.append(w)
            if mode == "auto":
                continue
        cols = (w,) if a2.shape[1] == 1 else tuple(f"{w}[{i}]" for i in range(a2.shape[1]))
        divisor = 1.0
        if w in _COLOUR or w == "nir":
            depth = colour_depth(*colour_vals.values()) if w in _COLOUR else colour_depth(a)
            info["colour_depth" if w in _COLOUR else "nir_depth"] = depth
            divisor = 65535.0 if depth == 16 else 255.0
        per_line = (w == "intensity" and normalise and lines is not None
                    and info["n_lines"] > 1 and a2.shape[1] == 1)  # fmt: skip
        if w == "intensity":
            info["per_line"] = bool(per_line)
        if not normalise:
            rule = ColumnRule("raw", (key,), cols)
        elif per_line:
            rule, info["line_calibration"] = _fit_lines(key, src_key, a2[:, 0], lines, xyz)
        else:
            center, spread = _fit_stats(a2 / divisor if divisor != 1.0 else a2)
            rule = ColumnRule("robust", (key,), cols, divisor, center, spread)
        rules.append(rule)
        used.append(key)

    report = AttributeReport(
        spec=mode if mode != "list" else names,
        used=tuple(used),
        absent=tuple(absent),
        constant=tuple(constant),
        columns=tuple(c for r in rules for c in r.names),
        normalised=bool(normalise),
        **info,
    )
    return AttributeNormaliser(tuple(rules), report)


def point_attributes(
    cloud: Any, spec: Any = "auto", *, normalise: bool = True, missing: str = "error"
) -> AttributeColumns:
    """Per-point attribute columns of ``cloud`` for ``spec`` (see the module docstring):
    :func:`fit_attributes` on the cloud, applied to the cloud.

    Parameters
    ----------
    cloud : PointCloud, dict of per-point arrays, or a bare (N, 3) array (no attributes:
        geometry only, every auto field reported absent)
    spec : "auto", "none"/None, a comma-separated string or a sequence of field names
    normalise : robust per-scan (per flight line for intensity) standardisation
    missing : "error" (a listed field the cloud lacks raises InputError) or "skip"
        (reported in ``report.absent``)

    Returns
    -------
    AttributeColumns with ``values`` (N, C), ``names`` and ``report``.
    """
    fit = fit_attributes(cloud, spec, normalise=normalise, missing=missing)
    return AttributeColumns(values=fit.apply(cloud), names=fit.names, report=fit.report)


def _return_columns(rn: np.ndarray, nr: np.ndarray) -> tuple[np.ndarray, int]:
    """(n, 4) return_ratio, number_of_returns, is_last, is_single; and the clamped count."""
    bad = (rn < 1) | (nr < 1) | (rn > nr)
    nr_c = np.maximum(np.maximum(nr, rn), 1.0)
    rn_c = np.clip(rn, 1.0, nr_c)
    out = np.empty((len(rn), 4))
    out[:, 0] = rn_c / nr_c
    out[:, 1] = np.clip((nr_c - 1.0) / 4.0, 0.0, 1.0)
    out[:, 2] = rn_c == nr_c
    out[:, 3] = nr_c == 1
    return out, int(bad.sum())


# ------------------------------------------------------------------ differences to neighbours


def neighbour_differences(
    values: Any,
    neighbors: Any,
    *,
    stats: Sequence[str] = ("mean_abs",),
    names: Sequence[str] | None = None,
    chunk: int = 1 << 16,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per-voxel attribute differences to the k-NN neighbours.

    Parameters
    ----------
    values : (M, C) voxel means of the attribute columns (finite)
    neighbors : (M, k) neighbour ids (``ops.knn``); -1 padding and a row's own id are skipped
    stats : any of ``"mean_abs"`` (mean ``|v_i - v_j|`` over the neighbours j), ``"max_abs"``
        (the largest), ``"mean"`` (v_i minus the neighbours' mean: signed contrast)
    names : names of the C columns (default ``c0..``); output names are ``name:stat``

    Returns
    -------
    (M, C * len(stats)) float32 (grouped by stat, columns in ``values`` order within each)
    and the output names. A voxel without any neighbour gets 0.
    """
    v = as_array(values, "values")
    if v.ndim != 2:
        raise InputError(f"values: expected shape (M, C), got {describe(v)}")
    v = v.astype(np.float64, copy=False)
    if v.size and not np.isfinite(v).all():
        raise InputError("values: expected finite values, found NaN or inf")
    nb = as_array(neighbors, "neighbors")
    if nb.ndim != 2 or nb.shape[0] != v.shape[0]:
        raise InputError(f"neighbors: expected shape ({v.shape[0]}, k), got {describe(nb)}")
    if not np.issubdtype(nb.dtype, np.integer):
        raise InputError(f"neighbors: expected integer ids, got {describe(nb)}")
    m, c = v.shape
    if nb.size and (nb.min() < -1 or nb.max() >= m):
        raise InputError(f"neighbors: ids must be -1 (padding) or in [0, {m}), got "
                         f"[{int(nb.min())}, {int(nb.max())}]")  # fmt: skip
    stats = tuple(stats)
    for s in stats:
        if s not in _STATS:
            raise InputError(f"stats: expected some of {_STATS}, got {s!r}")
    if names is None:
        names = [f"c{i}" for i in range(c)]
    names = [str(s) for s in names]
    if len(names) != c:
        raise InputError(f"names: expected {c} names, got {len(names)}")
    out = np.zeros((m, c * len(stats)), np.float32)
    for r0 in range(0, m, chunk):
        rows = np.arange(r0, min(m, r0 + chunk))
        idx = nb[rows].astype(np.int64)
        ok = (idx >= 0) & (idx != rows[:, None])
        cnt = ok.sum(1)
        safe = np.where(ok, idx, rows[:, None])
        d = v[safe] - v[rows][:, None, :]  # (r, k, C), 0 where not ok
        d[~ok] = 0.0
        denom = np.maximum(cnt, 1)[:, None]
        for si, s in enumerate(stats):
            if s == "mean_abs":
                res = np.abs(d).sum(1) / denom
            elif s == "max_abs":
                res = np.abs(d).max(1)
            else:  # own value minus the neighbours' mean
                res = -d.sum(1) / denom
            res[cnt == 0] = 0.0
            out[rows, si * c:(si + 1) * c] = res
    out_names = tuple(f"{nm}:{s}" for s in stats for nm in names)
    return out, out_names


def edge_differences(values: Any, edges: Any) -> np.ndarray:
    """``|v[a] - v[b]|`` per edge: (E, C) float32 for (E, 2) voxel ids (a learned boundary's
    input)."""
    v = as_array(values, "values")
    if v.ndim != 2:
        raise InputError(f"values: expected shape (M, C), got {describe(v)}")
    if v.size and not np.isfinite(v).all():
        raise InputError("values: expected finite values, found NaN or inf")
    e = as_array(edges, "edges")
    if e.size == 0:
        return np.zeros((0, v.shape[1]), np.float32)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        raise InputError(f"edges: expected (E, 2) integer ids, got {describe(e)}")
    if e.min() < 0 or e.max() >= len(v):
        raise InputError(
            f"edges: ids must be in [0, {len(v)}), got [{int(e.min())}, {int(e.max())}]"
        )
    return np.abs(v[e[:, 0]].astype(np.float64) - v[e[:, 1]]).astype(np.float32)
