"""A validation that discriminates (issue 21 item 4): held-back whole files scored at several
fixed superpoint counts **and** at a fixed superpoint size.

A fixed count alone saturates on small dense tiles: 1050 superpoints on a 50 m x 50 m tile
are ~2.4 m^2 each and every mode scores near 100. So each file is scored

* at the fixed counts :data:`HELDOUT_COUNTS` (250, 1050 and 4000 superpoints per file), and
* at a fixed superpoint size, one superpoint per :data:`HELDOUT_AREAS` (25 m^2 and 100 m^2)
  of **occupied ground area**: :func:`occupied_ground_area` counts the 1 m x 1 m ground
  cells (xy cells aligned on multiples of ``ground_cell``) that hold at least one evaluation
  sample, times the cell area; the count is :func:`superpoints_for_area` = that area / 25
  (or / 100), rounded half up, at least 1. A large sparse file and a small dense one then get
  superpoints of the same size.

Everything else is the protocol of :mod:`overseg.protocol` (0.05 m voxel sampling, k = 20
directed graph, tolerance 1) and of :func:`overseg.evaluate.evaluate_scene` (each mode's
count brought within 5 % of the target). Scores are per file and micro-averaged over the files
(raw counts summed, :func:`overseg.protocol.combine`), per mode and setting.

A *mode* is a name and a ``model`` argument of :func:`overseg.segment`: ``None`` (geometric
mode), ``"default"`` or a checkpoint path, segmented with the scene's intensity and colour
(per-sample means of the raw values, ``EvalScene.features``). A mode can instead be a
dict ``{"model": ..., "attributes": SPEC}``: its columns are then
:func:`overseg.pipeline.inputs.attribute_columns` of the file's PointCloud (the rule of
``segment(PointCloud)`` and of the CLI: ``"none"`` = xyz only, ``"auto"`` = every attribute
the scan has, normalised per scan and per flight line), computed per point and averaged per
evaluation sample. Nothing here chooses a model: choose on the validation files, then run
the test files once (``benchmarks/bench_validation.py``, ``benchmarks/bench_attributes.py``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import io, ops, protocol
from ..errors import InputError
from ..pipeline.inputs import attribute_columns
from ..validation import (
    as_list,
    as_points,
    check_count,
    check_nonnegative,
    check_positive,
    check_threads,
)
from .runs import COUNT_TOLERANCE, evaluate_scene
from .scenes import EvalScene, prepare_scene
from .tables import RAW_COUNTS, check_result, markdown_table

__all__ = [
    "HELDOUT_COUNTS",
    "HELDOUT_AREAS",
    "GROUND_CELL",
    "occupied_ground_area",
    "superpoints_for_area",
    "heldout_settings",
    "evaluate_heldout",
    "heldout_markdown",
    "rule_summary",
]

#: fixed superpoint counts per file
HELDOUT_COUNTS = (250, 1050, 4000)
#: fixed superpoint sizes: square metres of occupied ground area per superpoint
HELDOUT_AREAS = (25.0, 100.0)
#: edge (m) of the ground cells whose occupied area sets the fixed-size counts
GROUND_CELL = 1.0


def occupied_ground_area(xyz: Any, cell: float = GROUND_CELL, *, threads: int = 0) -> float:
    """Occupied ground area of a cloud in square metres: the number of ``cell`` x ``cell``
    xy cells (aligned on multiples of ``cell``: cell ``floor(x / cell), floor(y / cell)``)
    that hold at least one point, times ``cell ** 2``. Heights do not matter: a wall or a
    tree occupies the ground cells under it, once.
    """
    pts = as_points(xyz, "xyz")
    cell = check_positive(cell, "cell")
    threads = check_threads(threads)
    if len(pts) == 0:
        return 0.0
    flat = np.zeros((len(pts), 3), dtype=np.float64)
    flat[:, :2] = pts[:, :2]
    cells, _ = ops.occupied_cells(flat, cell, threads=threads)
    return float(cells) * cell * cell


def superpoints_for_area(area_m2: float, m2_per_superpoint: float) -> int:
    """Superpoint count of the fixed-size setting: ``area_m2 / m2_per_superpoint`` rounded
    half up, at least 1."""
    area_m2 = check_nonnegative(area_m2, "area_m2")
    size = check_positive(m2_per_superpoint, "m2_per_superpoint")
    return max(1, int(math.floor(area_m2 / size + 0.5)))


def heldout_settings(
    area_m2: float,
    counts: Sequence[int] = HELDOUT_COUNTS,
    areas: Sequence[float] = HELDOUT_AREAS,
) -> list[tuple[str, int]]:
    """(setting name, target count) of one file: ``"count=250"`` ... then ``"area=25m2"``
    ... (the area settings' counts from :func:`superpoints_for_area`)."""
    out = [(f"count={check_count(c, 'counts')}", int(c)) for c in counts]
    for a in areas:
        a = check_positive(a, "areas")
        out.append((f"area={a:g}m2", superpoints_for_area(area_m2, a)))
    if not out:
        raise InputError("counts/areas: expected at least one setting")
    return out


def _check_modes(modes: Any) -> dict[str, Any]:
    if modes is None:
        return {"geometric": None}
    if not isinstance(modes, Mapping) or not modes:
        raise InputError(
            f"modes: expected a mapping of names to model arguments, e.g. "
            f"{{'geometric': None, 'learned': 'default'}}, got {modes!r}"
        )
    for name, value in modes.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"modes: expected non-empty string names, got {name!r}")
        if isinstance(value, Mapping) and (
            set(value) - {"model", "attributes"} or "attributes" not in value
        ):
            raise InputError(
                f"modes[{name!r}]: expected a model argument or a dict with the keys 'model' "
                f"and 'attributes', got {value!r}"
            )
    return dict(modes)


def _mode(value: Any) -> tuple[Any, Any, bool]:
    """(model, attribute spec, whether the spec replaces the scene's intensity and colour)."""
    if isinstance(value, Mapping):
        return value.get("model"), value["attributes"], True
    return value, None, False


@dataclasses.dataclass
class _ColumnsScene(EvalScene):
    """An EvalScene whose segmentation columns are given (per sample), not its raw
    intensity and colour."""

    columns: np.ndarray | None = None

    def features(self) -> np.ndarray | None:
        return self.columns


def _with_columns(sc: EvalScene, cloud: Any, spec: Any, threads: int):
    """``sc`` segmented with the attribute columns of ``spec`` (per-sample means of the
    per-point columns of :func:`attribute_columns`) and their names."""
    cols = attribute_columns(cloud, spec)
    values, names = None, ()
    if cols is not None and cols.features is not None:
        pts = np.asarray(cloud.xyz, dtype=np.float64)
        grid = ops.voxelize(pts, sc.grid, threads=threads)  # the samples of prepare_scene
        values = np.ascontiguousarray(ops.voxel_mean(cols.values, grid, threads=threads))
        values = values.reshape(len(values), -1)
        names = cols.names
    fields = {f.name: getattr(sc, f.name) for f in dataclasses.fields(EvalScene)}
    return _ColumnsScene(**fields, columns=values), names


def _cloud_of(spec: Any) -> Any:
    """The PointCloud of a scene spec for the attribute modes (a path or a PointCloud)."""
    if hasattr(spec, "xyz") and hasattr(spec, "attributes"):
        return spec
    if isinstance(spec, (str, os.PathLike)) and not os.fspath(spec).startswith("synthetic:"):
        if not os.path.exists(spec):
            raise InputError(f"scene: {spec}: no such file")
        return io.read(spec)
    raise InputError(
        f"modes: a mode with 'attributes' needs the scene's per-point fields: give files or "
        f"PointClouds as scenes, got {type(spec).__name__} {str(spec)[:60]!r}"
    )


def evaluate_heldout(
    scenes: Sequence[Any],
    modes: Mapping[str, Any] | None = None,
    *,
    counts: Sequence[int] = HELDOUT_COUNTS,
    areas: Sequence[float] = HELDOUT_AREAS,
    ground_cell: float = GROUND_CELL,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    grid: float = protocol.DEFAULT_GRID,
    k: int = protocol.DEFAULT_K,
    tolerance: float = COUNT_TOLERANCE,
    threads: int = 0,
    params: Mapping[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Score each mode on each held-back file at every setting of :func:`heldout_settings`.

    Parameters
    ----------
    scenes : paths, PointClouds, ``synthetic:`` specs or :class:`EvalScene` objects
    modes : ``{name: model}``; ``model`` as in :func:`overseg.segment` (None = geometric
        mode). Default ``{"geometric": None}``.
    counts, areas : the fixed counts and the m^2 per superpoint of the fixed-size settings
    ground_cell : edge (m) of the ground cells of :func:`occupied_ground_area`
    params : extra keyword arguments of :func:`overseg.segment` for every mode

    Returns
    -------
    dict with ``protocol``, ``scenes`` (name, samples, occupied ground area), ``results``
    (one row per file x mode x setting: ``scene``, ``mode``, ``setting``, ``target``,
    ``n_superpoints``, ``ooa``/``br``/``bp`` and raw counts, ``m2_per_superpoint``) and
    ``summary`` (micro-averages per mode and setting, in the order of the settings).
    """
    threads = check_threads(threads)
    modes = _check_modes(modes)
    ground_cell = check_positive(ground_cell, "ground_cell")
    counts = [check_count(c, "counts") for c in as_list(counts, "counts", "a list of counts")]
    areas = [check_positive(a, "areas") for a in as_list(areas, "areas", "a list of areas")]
    if not counts and not areas:
        raise InputError("counts/areas: expected at least one setting")
    scenes = as_list(scenes, "scenes", "a list of scenes")
    if not scenes:
        raise InputError("scenes: expected at least one scene")
    extra = dict(params or {})
    extra.pop("model", None)
    rows: list[dict[str, Any]] = []
    info = []
    with_attributes = any(_mode(v)[2] for v in modes.values())
    for spec in scenes:
        cloud = _cloud_of(spec) if with_attributes else None
        name = os.path.basename(os.fspath(spec)) if isinstance(spec, (str, os.PathLike)) else None
        sc = prepare_scene(
            spec if cloud is None else cloud, label_field=label_field, label_map=label_map,
            grid=grid, k=k, threads=threads, name=name if cloud is not None else None,
        )  # fmt: skip
        area = occupied_ground_area(sc.xyz, ground_cell, threads=threads)
        info.append({"scene": sc.name, "n_points": sc.n_points, "ground_area_m2": area})
        settings = heldout_settings(area, counts, areas)
        for mode, value in modes.items():
            model, attr_spec, own_columns = _mode(value)
            used = None
            msc = sc
            if own_columns:
                msc, used = _with_columns(sc, cloud, attr_spec, threads)
            method = "overseg-geometric" if model is None else "overseg"
            for setting, target in settings:
                t = time.perf_counter()
                target = min(target, max(1, sc.n_points))
                r = evaluate_scene(
                    msc,
                    method,
                    target,
                    tolerance=tolerance,
                    threads=threads,
                    params={**extra, "model": model},
                )
                r.update(
                    mode=mode,
                    setting=setting,
                    ground_area_m2=area,
                    m2_per_superpoint=area / max(1, r["n_superpoints"]),
                )
                if used is not None:
                    r["attributes"] = list(used)
                rows.append(r)
                if progress:
                    print(
                        f"{sc.name} {mode} {setting} ({target}): {r['n_superpoints']} sp, "
                        f"OOA {r['ooa']:.2f} BR {r['br']:.2f} BP {r['bp']:.2f} "
                        f"({time.perf_counter() - t:.1f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
    return {
        "protocol": {
            "grid": grid,
            "k": k,
            "tolerance_edges": 1,
            "count_tolerance": tolerance,
            "counts": counts,
            "m2_per_superpoint": areas,
            "ground_cell": ground_cell,
            "averaging": "micro (raw counts summed over files)",
        },
        "modes": {m: _mode_info(v) for m, v in modes.items()},
        "scenes": info,
        "results": rows,
        "summary": _summarize(rows),
    }


def _mode_info(value: Any) -> Any:
    model, spec, own = _mode(value)
    shown = model if isinstance(model, (str, type(None))) else type(model).__name__
    if not own:
        return shown
    return {"model": shown, "attributes": spec if isinstance(spec, (str, type(None)))
            else list(spec)}  # fmt: skip


def rule_summary(result: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """The micro-averages of :func:`evaluate_heldout` keyed ``(mode, setting)`` with the
    settings named as in ``overseg.train.boundary.DEFAULT_RULE`` (``"1050"``, ``"25m2"``,
    ``"100m2"``), the form its ``meets_default_rule`` reads."""
    out = {}
    for s in check_result(result, ("summary",), "evaluate_heldout()")["summary"]:
        name = s["setting"].split("=", 1)[-1]
        out[(s["mode"], name)] = s
    return out


def _summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["mode"], r["setting"]), []).append(r)
    out = []
    for (mode, setting), rs in groups.items():
        c = protocol.combine(rs)
        area = float(sum(r["ground_area_m2"] for r in rs))
        n_sp = int(sum(r["n_superpoints"] for r in rs))
        out.append(
            {
                "mode": mode,
                "setting": setting,
                "files": len(rs),
                "ooa": c["ooa"],
                "br": c["br"],
                "bp": c["bp"],
                "superpoints": n_sp,
                "m2_per_superpoint": area / max(1, n_sp),
                **{key: c[key] for key in RAW_COUNTS},
            }
        )
    return out


def _scores(s: Mapping[str, Any] | None) -> str:
    """One cell of the summary table: OOA / BR / BP, or "-" for a setting a mode lacks."""
    return "-" if s is None else f"{s['ooa']:.2f} / {s['br']:.2f} / {s['bp']:.2f}"


def heldout_markdown(result: dict[str, Any], *, per_file: bool = True) -> str:
    """Markdown: micro-averaged OOA / BR / BP per mode (rows) and setting (columns), then
    the per-file rows."""
    summary = check_result(result, who="evaluate_heldout()")["summary"]
    settings = list(dict.fromkeys(s["setting"] for s in summary))
    modes = list(dict.fromkeys(s["mode"] for s in summary))
    by = {(s["mode"], s["setting"]): s for s in summary}
    n_files = len(result.get("scenes", ()))
    lines = [f"Micro-averaged over {n_files} file(s), OOA / BR / BP:", ""]
    lines += markdown_table(
        ["mode", *settings],
        ([m, *(_scores(by.get((m, st))) for st in settings)] for m in modes),
    )
    if per_file:
        lines.append("")
        lines += markdown_table(
            ["file", "ground area (m2)", "mode", "setting", "target", "superpoints",
             "m2 per superpoint", "OOA", "BR", "BP"],
            (
                [r["scene"], f"{r['ground_area_m2']:.0f}", r["mode"], r["setting"],
                 r["target"], r["n_superpoints"], f"{r['m2_per_superpoint']:.1f}",
                 f"{r['ooa']:.2f}", f"{r['br']:.2f}", f"{r['bp']:.2f}"]
                for r in result["results"]
            ),
        )
    return "\n".join(lines) + "\n"
