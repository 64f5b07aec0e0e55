"""Summaries and tables of evaluation results: micro-averages (raw counts summed over
scenes), the cost of nesting, markdown tables and the JSON file."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .. import protocol
from ..validation import as_list, as_path, check_mapping, check_records

__all__ = [
    "NESTED_SUFFIX",
    "RAW_COUNTS",
    "summarize",
    "nesting_cost",
    "markdown_table",
    "to_markdown",
    "write_json",
]

#: suffix of the rows of a nested run (:func:`overseg.evaluate.evaluate_nested`)
NESTED_SUFFIX = "-nested"
RAW_COUNTS = protocol.RAW_COUNTS  # the raw counts micro-averaging sums
#: the keys :func:`summarize` reads in a result row (and :func:`overseg.protocol.combine`'s)
ROW_KEYS = ("method", "target", "n_superpoints", "seconds", "seconds_total", *RAW_COUNTS)
#: the keys :func:`nesting_cost` reads in a summary row
SUMMARY_KEYS = ("method", "target", "ooa", "br", "bp", "mean_superpoints")


def check_result(
    result: Any, keys: tuple[str, ...] = ("summary", "results"), who: str = "evaluate()"
) -> Any:
    """``result`` when it is a dict holding ``keys`` (a result of ``overseg.evaluate.<who>``);
    :class:`~overseg.errors.InputError` naming what is missing otherwise."""
    return check_mapping(result, "result", keys, f"a result of overseg.evaluate.{who}")


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Micro-averaged metrics per (method, target): raw counts summed over scenes."""
    rows = check_records(rows, "rows", ROW_KEYS, "the rows of overseg.evaluate.evaluate()")
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["method"], int(r["target"])), []).append(r)
    out = []
    for (method, target), rs in groups.items():
        c = protocol.combine(rs)
        s = {key: c[key] for key in RAW_COUNTS}
        out.append(
            {
                "method": method,
                "target": target,
                "scenes": len(rs),
                "ooa": c["ooa"],
                "br": c["br"],
                "bp": c["bp"],
                "mean_superpoints": float(np.mean([r["n_superpoints"] for r in rs])),
                "seconds": float(sum(r["seconds"] for r in rs)),
                "seconds_total": float(sum(r["seconds_total"] for r in rs)),
                **s,
            }
        )
    return out


def nesting_cost(summary: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Nested minus separate runs (micro-averaged OOA / BR / BP points) per method and target."""
    summary = check_records(summary, "summary", SUMMARY_KEYS, "the output of summarize()")
    sep = {(s["method"], s["target"]): s for s in summary}
    out = []
    for s in summary:
        if not s["method"].endswith(NESTED_SUFFIX):
            continue
        base = sep.get((s["method"][: -len(NESTED_SUFFIX)], s["target"]))
        if base is None:
            continue
        out.append(
            {
                "method": base["method"],
                "target": s["target"],
                **{f"d_{k}": s[k] - base[k] for k in ("ooa", "br", "bp")},
                "superpoints_nested": s["mean_superpoints"],
                "superpoints_separate": base["mean_superpoints"],
            }
        )
    return out


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """The lines of a markdown table: the ``header`` cells, the rule, one line per row
    (cells are formatted with ``str``)."""

    def line(cells: Sequence[Any]) -> str:
        return "| " + " | ".join(map(str, cells)) + " |"

    header = as_list(header, "header", "a list of column names")
    rows = as_list(rows, "rows", "a list of rows")
    body = [line(as_list(r, f"rows[{i}]", "a list of cells")) for i, r in enumerate(rows)]
    return [line(header), "|" + "---|" * len(header), *body]


def to_markdown(result: dict[str, Any], *, per_scene: bool = True) -> str:
    """Markdown tables: micro-averaged summary (and per-scene rows)."""
    check_result(result)
    lines = markdown_table(
        ["method", "target", "OOA", "BR", "BP", "mean superpoints", "scenes", "seconds"],
        (
            [s["method"], s["target"], f"{s['ooa']:.2f}", f"{s['br']:.2f}",
             f"{s['bp']:.2f}", f"{s['mean_superpoints']:.0f}", s["scenes"],
             f"{s['seconds']:.1f}"]
            for s in result["summary"]
        ),
    )
    if result.get("nesting_cost"):
        lines.append("")
        lines += markdown_table(
            ["nesting cost: method", "target", "OOA nested - separate", "BR", "BP",
             "superpoints nested / separate"],
            (
                [c["method"], c["target"], f"{c['d_ooa']:+.2f}", f"{c['d_br']:+.2f}",
                 f"{c['d_bp']:+.2f}",
                 f"{c['superpoints_nested']:.0f} / {c['superpoints_separate']:.0f}"]
                for c in result["nesting_cost"]
            ),
        )
    if per_scene:
        lines.append("")
        lines += markdown_table(
            ["scene", "method", "target", "superpoints", "OOA", "BR", "BP", "knob", "seconds"],
            (
                [r["scene"], r["method"], r["target"], r["n_superpoints"],
                 f"{r['ooa']:.2f}", f"{r['br']:.2f}", f"{r['bp']:.2f}",
                 f"{r['knob']}={r['knob_value']:.4g}", f"{r['seconds']:.2f}"]
                for r in result["results"]
            ),
        )
    return "\n".join(lines) + "\n"


def _json_default(o: Any):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def write_json(result: dict[str, Any], path: str) -> None:
    """Write ``result`` (of :func:`overseg.evaluate.evaluate`; ``_`` keys left out) as JSON."""
    check_mapping(result, "result", (), "a result of overseg.evaluate.evaluate()")
    path = as_path(path, "path")
    clean = {k: v for k, v in result.items() if not str(k).startswith("_")}
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(clean, fh, indent=1, default=_json_default, allow_nan=True)
