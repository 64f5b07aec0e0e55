"""Fair comparison of oversegmentation methods: ``overseg evaluate`` and :func:`evaluate`.

Protocol (:mod:`overseg.protocol`, shared with the demo and the training validation):

1. Each scene is sampled to one point per ``grid`` voxel (0.05 m default, as SPCNet's
   evaluation): the sample is the **voxel mean** of its points' coordinates with the
   **majority label** of its points (:func:`overseg.protocol.sample`; the ``prune`` step of
   the SSP/SPCNet code does the same). Intensity and colour are voxel means.
2. Labels: a raw field (``classification`` by default) mapped by a label map
   (:mod:`overseg.labelmaps`, ``asprs-default`` by default); -1 = ignored.
3. Graph: ``ops.knn`` with k=20 over the samples, DIRECTED edges i->j for each neighbour j
   of i.
4. Every method runs on the sampled cloud. For fairness each method's own knob is bisected
   per scene until its superpoint count is within ``tolerance`` (5 %) of the target (the
   closest count seen is kept when that is impossible); the achieved count is reported.
   ``overseg``/``overseg-geometric`` (``overseg.segment`` with ``model="default"`` /
   ``model=None``) have the requested ``n_superpoints`` as their knob.
5. Metrics (:func:`overseg.protocol.score`: tolerance 1, ignored points excluded): OOA, BR, BP per scene, and micro-averaged over scenes by summing the raw
   counts (correct/total, recalled/GT transitions, correct/predicted transitions).

Scenes: file paths (any format :func:`overseg.io.read` reads), :class:`overseg.io.PointCloud`
objects, or ``synthetic:KIND[:N_POINTS[:SEED]]`` (``overseg.synthetic.generate_scene``; its
``labels`` are used with the ``synthetic`` label map).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import baselines, labelmaps, ops, protocol
from .errors import InputError
from .validation import as_index_array, check_positive, check_threads

__all__ = [
    "METHODS",
    "EvalScene",
    "prepare_scene",
    "evaluate_scene",
    "evaluate_nested",
    "nesting_cost",
    "evaluate",
    "summarize",
    "to_markdown",
    "plot_curves",
    "feature_consistency",
    "block_ids",
    "plot_consistency",
]

#: method names accepted by :func:`evaluate` (knob in parentheses in the docs)
METHODS = ("overseg", "overseg-geometric", "grid", "grid3d", "vccs", "spg")
DEFAULT_METHODS = ("overseg", "overseg-geometric", "grid", "vccs", "spg")


@dataclass
class EvalScene:
    """A sampled, labeled scene ready for evaluation."""

    name: str
    xyz: np.ndarray  # (M, 3) float64, recentred on `origin`
    labels: np.ndarray  # (M,) int64, -1 ignored
    edges: np.ndarray  # (E, 2) int64 directed kNN edges
    origin: np.ndarray  # (3,) float64
    n_raw_points: int
    colors: np.ndarray | None = None  # (M, 3) float64 (raw units)
    intensity: np.ndarray | None = None  # (M,) float64
    class_names: tuple[str, ...] = ()
    grid: float = 0.05
    k: int = 20

    @property
    def n_points(self) -> int:
        return int(len(self.xyz))

    def features(self) -> np.ndarray | None:
        cols = []
        if self.intensity is not None:
            cols.append(self.intensity.reshape(-1, 1))
        if self.colors is not None:
            cols.append(self.colors)
        return np.concatenate(cols, axis=1) if cols else None


# ---------------------------------------------------------------- loading


def _load_cloud(spec: Any):
    """A PointCloud from a path, a 'synthetic:...' spec or a PointCloud."""
    if hasattr(spec, "xyz"):
        return spec, getattr(spec, "meta", {}).get("name", "cloud")
    s = os.fspath(spec)
    if s.startswith("synthetic:"):
        from . import synthetic

        parts = s.split(":")
        kind = parts[1] if len(parts) > 1 and parts[1] else "urban"
        try:
            n = int(float(parts[2])) if len(parts) > 2 and parts[2] else 200_000
            seed = int(parts[3]) if len(parts) > 3 and parts[3] else 0
        except ValueError:
            raise InputError(f"scene: expected synthetic:KIND[:N_POINTS[:SEED]], got {s!r}") from None
        return synthetic.generate_scene(kind, n_points=n, seed=seed), s
    if not os.path.exists(s):
        raise InputError(f"scene: {s}: no such file")
    from . import io

    return io.read(s), os.path.basename(s)


def _raw_labels(cloud: Any, label_field: str | None, name: str) -> np.ndarray:
    n = len(cloud.xyz)
    attrs = getattr(cloud, "attributes", {}) or {}
    if label_field in (None, "labels", "auto"):
        lab = getattr(cloud, "labels", None)
        if lab is not None:
            return np.asarray(lab)
        if label_field in ("labels",):
            raise InputError(f"label_field: scene {name} has no labels")
        if "classification" in attrs:
            return np.asarray(attrs["classification"])
        raise InputError(f"label_field: scene {name} has neither labels nor a classification field")
    if label_field not in attrs:
        if label_field == "classification" and getattr(cloud, "labels", None) is not None:
            return np.asarray(cloud.labels)
        raise InputError(
            f"label_field: scene {name} has no field {label_field!r} (fields: {', '.join(sorted(attrs)) or 'none'})"
        )
    arr = np.asarray(attrs[label_field])
    if len(arr) != n:
        raise InputError(f"label_field: field {label_field!r} of {name} has {len(arr)} values for {n} points")
    return arr


def prepare_scene(
    scene: Any,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    grid: float = 0.05,
    k: int = 20,
    name: str | None = None,
    threads: int = 0,
) -> EvalScene:
    """Load, sample, label and build the k-NN graph of one scene (see the module docstring).

    ``synthetic:...`` scenes and PointClouds that carry ``labels`` with ``label_field`` left
    at "classification" use their ``labels`` with the ``synthetic`` map when the
    label map is "asprs-default" and the cloud is synthetic.
    """
    threads = check_threads(threads)
    grid = check_positive(grid, "grid")
    k = int(check_positive(k, "k", integer=True))
    cloud, default_name = _load_cloud(scene)
    name = name or default_name
    is_synth = (getattr(cloud, "meta", {}) or {}).get("format") == "synthetic" or str(default_name).startswith(
        "synthetic:"
    )
    lmap_spec = label_map
    field_name = label_field
    if is_synth and getattr(cloud, "labels", None) is not None and label_map == "asprs-default" and label_field == "classification":
        lmap_spec, field_name = "synthetic", "labels"
    lmap = labelmaps.resolve(lmap_spec)
    raw = _raw_labels(cloud, field_name, name)
    lab_full = lmap.apply(raw)
    xyz = np.asarray(cloud.xyz, dtype=np.float64)
    if len(xyz) == 0:
        raise InputError(f"scene: {name} has no points")
    smp = protocol.sample(xyz, lab_full, grid=grid, k=k, threads=threads)
    g = smp.voxels
    local, lab, edges, origin = smp.xyz, smp.labels, smp.edges, smp.origin
    attrs = getattr(cloud, "attributes", {}) or {}
    colors = None
    if all(c in attrs for c in ("red", "green", "blue")):
        rgb = np.stack([np.asarray(attrs[c], dtype=np.float64) for c in ("red", "green", "blue")], axis=1)
        colors = ops.voxel_mean(rgb, g, threads=threads)
    intensity = None
    if "intensity" in attrs:
        intensity = ops.voxel_mean(np.asarray(attrs["intensity"], dtype=np.float64), g, threads=threads)
    return EvalScene(name, local, lab, edges, origin, int(len(xyz)), colors, intensity, lmap.class_names, grid, k)


# ---------------------------------------------------------------- methods


def _count(sp: np.ndarray) -> int:
    return int(len(np.unique(sp))) if sp.size else 0


def _run_overseg(sc: EvalScene, target: int, model: Any, tolerance: float, threads: int, max_iter: int,
                 params: dict[str, Any]) -> baselines.BaselineResult:
    from .pipeline import segment

    feats = sc.features()
    t0 = time.perf_counter()
    seg_kwargs = dict(params)
    last: dict[str, float] = {}

    def fn(req: float) -> np.ndarray:
        t = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = segment(sc.xyz, n_superpoints=max(1, int(round(req))), model=model,
                                       features=feats, threads=threads, **seg_kwargs)
        for w in caught:
            msg = str(w.message)
            if msg not in _WARNED:
                _WARNED.add(msg)
                warnings.warn(msg, RuntimeWarning, stacklevel=2)
        ids = np.asarray(getattr(out, "ids", out), dtype=np.int64).reshape(-1)
        # renumber to 0..S-1 so that the count is max + 1
        _, inv = np.unique(ids, return_inverse=True)
        last[float(int(round(req)))] = time.perf_counter() - t
        return inv.reshape(-1).astype(np.int64)

    # the requested count is the knob: start at the target, then correct it multiplicatively
    # (segment hits +-10 % by itself), falling back to bisection if that oscillates
    best = None
    req = float(target)
    tried = set()
    calls = 0
    for _ in range(6):
        key = int(round(req))
        if key in tried or key < 1:
            break
        tried.add(key)
        lab = fn(float(key))
        calls += 1
        c = _count(lab)
        rel = abs(c - target) / target
        if best is None or rel < best[0]:
            best = (rel, float(key), lab, c)
        if rel <= tolerance:
            break
        req = key * target / max(c, 1)
    if best[0] > tolerance:
        res = baselines.bisect_count(fn, target, 0.5 * target, 2.0 * target, decreasing=False,
                                     tolerance=tolerance, max_iter=max_iter)
        if abs(res.count - target) / target < best[0]:
            best = (0.0, res.knob, res.labels, res.count)
        calls += res.iterations
    res = baselines.BisectionResult(best[2], best[1], best[3], calls)
    name = "overseg" if model is not None else "overseg-geometric"
    return baselines.BaselineResult(name, res.labels, "n_superpoints", float(int(round(res.knob))), res.count,
                                    res.iterations, time.perf_counter() - t0, last.get(res.knob, math.nan),
                                    {"model": model if isinstance(model, (str, type(None))) else type(model).__name__})


_WARNED: set = set()


def run_method(sc: EvalScene, method: str, target: int, *, tolerance: float = 0.05, threads: int = 0,
               max_iter: int = 30, params: dict[str, Any] | None = None) -> baselines.BaselineResult:
    """Run one method on a prepared scene with its knob bisected to ``target`` +- tolerance."""
    params = dict(params or {})
    if method == "overseg":
        model = params.pop("model", "default")
        return _run_overseg(sc, target, model, tolerance, threads, max_iter, params)
    if method == "overseg-geometric":
        params.pop("model", None)
        return _run_overseg(sc, target, None, tolerance, threads, max_iter, params)
    if method in baselines.METHODS:
        colors = sc.colors if method in ("vccs", "spg") else None
        return baselines.run(method, sc.xyz, target, colors=colors, tolerance=tolerance, max_iter=max_iter,
                             threads=threads, **params)
    raise InputError(f"methods: expected names from {', '.join(METHODS)}, got {method!r}")


# ---------------------------------------------------------------- metrics


def scene_metrics(sc: EvalScene, superpoints: np.ndarray, *, threads: int = 0) -> dict[str, Any]:
    """OOA/BR/BP and their raw counts for one scene (:func:`overseg.protocol.score`)."""
    sp = as_index_array(superpoints, "superpoints", length=sc.n_points, low=0)
    out = protocol.score(sc.labels, sp, sc.edges, threads=threads)
    out.pop("n_superpoints")
    return out


def evaluate_scene(
    scene: Any,
    method: str,
    n_superpoints: int,
    grid: float = 0.05,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    k: int = 20,
    tolerance: float = 0.05,
    threads: int = 0,
    params: dict[str, Any] | None = None,
    return_superpoints: bool = False,
) -> dict[str, Any]:
    """Evaluate one method on one scene (a path, PointCloud, spec or :class:`EvalScene`)."""
    sc = scene if isinstance(scene, EvalScene) else prepare_scene(
        scene, label_field=label_field, label_map=label_map, grid=grid, k=k, threads=threads)
    target = int(check_positive(n_superpoints, "n_superpoints", integer=True))
    res = run_method(sc, method, target, tolerance=tolerance, threads=threads, params=params)
    row: dict[str, Any] = {
        "scene": sc.name,
        "method": method,
        "target": target,
        "n_superpoints": int(res.count),
        "knob": res.knob_name,
        "knob_value": float(res.knob),
        "bisection_runs": int(res.iterations),
        "seconds": round(float(res.seconds_final), 3),
        "seconds_total": round(float(res.seconds), 3),
        "n_points": sc.n_points,
        "n_raw_points": sc.n_raw_points,
    }
    extra = {k_: v for k_, v in res.params.items() if isinstance(v, (str, int, float, bool, type(None)))}
    if extra:
        row["params"] = extra
    row.update(scene_metrics(sc, res.labels, threads=threads))
    if return_superpoints:
        row["superpoints"] = res.labels
    return row


#: suffix of the rows of a nested run (:func:`evaluate_nested`)
NESTED_SUFFIX = "-nested"


def evaluate_nested(sc: EvalScene, method: str, targets: Sequence[int], *, threads: int = 0,
                    params: dict[str, Any] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """Every level of ONE nested ``overseg.segment(xyz, sorted targets)`` run, one row each.

    ``method``: "overseg" or "overseg-geometric". No per-level bisection (one run gives all
    levels; each count is hit exactly unless the graph has more components). Rows carry the
    method name with :data:`NESTED_SUFFIX`; ``seconds`` is the whole run's time, on the
    finest level's row (0 on the others).
    """
    from .pipeline import segment

    if method not in ("overseg", "overseg-geometric"):
        raise InputError(f"nested: only overseg methods have nested levels, got {method!r}")
    params = dict(params or {})
    model = params.pop("model", "default") if method == "overseg" else None
    params.pop("model", None)
    counts = sorted({int(t) for t in targets}, reverse=True)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        levels = segment(sc.xyz, counts, model=model, features=sc.features(), threads=threads, **params)
    seconds = time.perf_counter() - t0
    rows = []
    for lvl, (target, lab) in enumerate(zip(counts, levels)):
        row: dict[str, Any] = {
            "scene": sc.name,
            "method": method + NESTED_SUFFIX,
            "target": int(target),
            "n_superpoints": _count(lab),
            "knob": "level",
            "knob_value": float(lvl),
            "bisection_runs": 1,
            "seconds": round(seconds if lvl == 0 else 0.0, 3),
            "seconds_total": round(seconds if lvl == 0 else 0.0, 3),
            "n_points": sc.n_points,
            "n_raw_points": sc.n_raw_points,
        }
        row.update(scene_metrics(sc, lab, threads=threads))
        rows.append(row)
    return rows


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Micro-averaged metrics per (method, target): raw counts summed over scenes."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["method"], int(r["target"])), []).append(r)
    out = []
    for (method, target), rs in groups.items():
        c = protocol.combine(rs)
        s = {key: c[key] for key in
             ("ooa_correct", "ooa_total", "gt_transitions", "gt_recalled", "pred_transitions", "pred_correct")}
        out.append({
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
        })
    return out


def evaluate(
    scenes: Sequence[Any],
    methods: Sequence[str] = DEFAULT_METHODS,
    n_superpoints: Any = 1050,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    grid: float = 0.05,
    k: int = 20,
    tolerance: float = 0.05,
    threads: int = 0,
    params: dict[str, dict[str, Any]] | None = None,
    progress: bool = False,
    keep_superpoints: bool = False,
    nested: bool = False,
) -> dict[str, Any]:
    """Evaluate several methods on several scenes at one or several target counts.

    Parameters
    ----------
    scenes : paths, PointClouds, ``synthetic:KIND[:N[:SEED]]`` specs or EvalScenes
    methods : names from :data:`METHODS`
    n_superpoints : int or sequence of ints (targets; several give curves)
    params : per-method keyword arguments, e.g. ``{"spg": {"backend": "cut-pursuit"}}``
    nested : also run every overseg method ONCE per scene with all targets as nested levels
        (:func:`evaluate_nested`): rows ``<method>-nested`` next to the separate runs, and
        the differences in ``nesting_cost``.

    Returns
    -------
    dict with ``protocol``, ``scenes`` (sampled point counts), ``results`` (one row per
    scene x method x target, with raw counts) and ``summary`` (micro-averages).
    """
    threads = check_threads(threads)
    targets = [n_superpoints] if isinstance(n_superpoints, (int, np.integer)) else list(n_superpoints)
    if not targets:
        raise InputError("n_superpoints: expected at least one target")
    targets = [int(check_positive(t, "n_superpoints", integer=True)) for t in targets]
    methods = list(methods)
    for m in methods:
        if m not in METHODS:
            raise InputError(f"methods: expected names from {', '.join(METHODS)}, got {m!r}")
    if not scenes:
        raise InputError("scenes: expected at least one scene")
    params = params or {}
    rows: list[dict[str, Any]] = []
    scene_info = []
    sps: dict[tuple[str, str, int], np.ndarray] = {}
    prepared: list[EvalScene] = []
    for spec in scenes:
        t = time.perf_counter()
        sc = spec if isinstance(spec, EvalScene) else prepare_scene(
            spec, label_field=label_field, label_map=label_map, grid=grid, k=k, threads=threads)
        scene_info.append({"scene": sc.name, "n_raw_points": sc.n_raw_points, "n_points": sc.n_points,
                           "n_labeled": int((sc.labels >= 0).sum()), "edges": int(len(sc.edges)),
                           "seconds_prepare": round(time.perf_counter() - t, 3)})
        prepared.append(sc)
        for target in targets:
            for m in methods:
                row = evaluate_scene(sc, m, target, threads=threads, tolerance=tolerance, params=params.get(m),
                                     return_superpoints=keep_superpoints)
                if keep_superpoints:
                    sps[(sc.name, m, target)] = row.pop("superpoints")
                rows.append(row)
                if progress:
                    print(f"{sc.name} {m} @{target}: {row['n_superpoints']} sp, OOA {row['ooa']:.2f} "
                          f"BR {row['br']:.2f} BP {row['bp']:.2f} ({row['seconds_total']:.1f} s)",
                          file=sys.stderr, flush=True)
        for m in methods if nested else ():
            if not m.startswith("overseg"):
                continue
            for row in evaluate_nested(sc, m, targets, threads=threads, params=params.get(m)):
                rows.append(row)
                if progress:
                    print(f"{sc.name} {row['method']} @{row['target']}: {row['n_superpoints']} sp, OOA {row['ooa']:.2f} "
                          f"BR {row['br']:.2f} BP {row['bp']:.2f}", file=sys.stderr, flush=True)
    out = {
        "protocol": {"grid": grid, "k": k, "edges": "directed kNN i->j", "tolerance_edges": 1,
                     "count_tolerance": tolerance, "label_field": label_field,
                     "label_map": label_map if isinstance(label_map, str) else getattr(label_map, "name", "custom"),
                     "sampling": "voxel mean, majority label", "averaging": "micro (raw counts summed)"},
        "methods": methods,
        "targets": targets,
        "scenes": scene_info,
        "results": rows,
        "summary": summarize(rows),
    }
    if nested:
        out["nesting_cost"] = nesting_cost(out["summary"])
    if keep_superpoints:
        out["_superpoints"] = sps
        out["_scenes"] = prepared
    return out


# ---------------------------------------------------------------- reporting


def nesting_cost(summary: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Nested minus separate runs (micro-averaged OOA / BR / BP points) per method and target."""
    sep = {(s["method"], s["target"]): s for s in summary}
    out = []
    for s in summary:
        if not s["method"].endswith(NESTED_SUFFIX):
            continue
        base = sep.get((s["method"][: -len(NESTED_SUFFIX)], s["target"]))
        if base is None:
            continue
        out.append({"method": base["method"], "target": s["target"],
                    **{f"d_{k}": s[k] - base[k] for k in ("ooa", "br", "bp")},
                    "superpoints_nested": s["mean_superpoints"], "superpoints_separate": base["mean_superpoints"]})  # fmt: skip
    return out


def to_markdown(result: dict[str, Any], *, per_scene: bool = True) -> str:
    """Markdown tables: micro-averaged summary (and per-scene rows)."""
    lines = []
    lines.append("| method | target | OOA | BR | BP | mean superpoints | scenes | seconds |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for s in result["summary"]:
        lines.append(f"| {s['method']} | {s['target']} | {s['ooa']:.2f} | {s['br']:.2f} | {s['bp']:.2f} | "
                     f"{s['mean_superpoints']:.0f} | {s['scenes']} | {s['seconds']:.1f} |")
    if result.get("nesting_cost"):
        lines.append("")
        lines.append("| nesting cost: method | target | OOA nested - separate | BR | BP | superpoints nested / separate |")
        lines.append("|---|---|---|---|---|---|")
        for c in result["nesting_cost"]:
            lines.append(f"| {c['method']} | {c['target']} | {c['d_ooa']:+.2f} | {c['d_br']:+.2f} | {c['d_bp']:+.2f} | "
                         f"{c['superpoints_nested']:.0f} / {c['superpoints_separate']:.0f} |")
    if per_scene:
        lines.append("")
        lines.append("| scene | method | target | superpoints | OOA | BR | BP | knob | seconds |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for r in result["results"]:
            lines.append(f"| {r['scene']} | {r['method']} | {r['target']} | {r['n_superpoints']} | {r['ooa']:.2f} | "
                         f"{r['br']:.2f} | {r['bp']:.2f} | {r['knob']}={r['knob_value']:.4g} | {r['seconds']:.2f} |")
    return "\n".join(lines) + "\n"


_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (127, 127, 127)]


def plot_curves(result: dict[str, Any], path: str, *, metrics: Sequence[str] = ("br", "ooa", "bp")) -> None:
    """Draw metric-vs-count curves (one panel per metric, one line per method) as a PNG (Pillow)."""
    from PIL import Image, ImageDraw, ImageFont

    summary = result["summary"]
    methods = list(dict.fromkeys(s["method"] for s in summary))
    pw, ph, ml, mr, mt, mb = 420, 320, 60, 20, 40, 50
    width = len(metrics) * (pw + ml + mr) + 10
    height = ph + mt + mb + 22 * ((len(methods) + 2) // 3) + 10
    img = Image.new("RGB", (width, height), (255, 255, 255))
    dr = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    counts = [s["mean_superpoints"] for s in summary if s["mean_superpoints"] > 0]
    if not counts:
        raise InputError("plot_curves: no results to draw")
    xlo, xhi = math.log10(min(counts)) - 0.05, math.log10(max(counts)) + 0.05
    names = {"br": "BR (%)", "ooa": "OOA (%)", "bp": "BP (%)"}
    for pi, met in enumerate(metrics):
        x0 = 10 + pi * (pw + ml + mr) + ml
        y0 = mt
        vals = [s[met] for s in summary if not math.isnan(s[met])]
        ylo = math.floor(min(vals) / 5.0) * 5.0 if vals else 0.0
        yhi = min(100.0, math.ceil(max(vals) / 5.0) * 5.0) if vals else 100.0
        if yhi <= ylo:
            yhi = ylo + 5.0

        def px(c: float, x0: float = x0) -> float:
            return x0 + (math.log10(c) - xlo) / (xhi - xlo) * pw

        def py(v: float, y0: float = y0, ylo: float = ylo, yhi: float = yhi) -> float:
            return y0 + ph - (v - ylo) / (yhi - ylo) * ph

        dr.rectangle([x0, y0, x0 + pw, y0 + ph], outline=(0, 0, 0))
        dr.text((x0 + pw / 2 - 20, 10), names.get(met, met), fill=(0, 0, 0), font=font)
        steps = 5
        for i in range(steps + 1):
            v = ylo + (yhi - ylo) * i / steps
            y = py(v)
            dr.line([x0 - 4, y, x0, y], fill=(0, 0, 0))
            dr.line([x0 + 1, y, x0 + pw - 1, y], fill=(230, 230, 230))
            dr.text((x0 - 40, y - 6), f"{v:.0f}", fill=(0, 0, 0), font=font)
        for t in sorted(set(int(s["target"]) for s in summary)):
            x = px(t)
            if x0 <= x <= x0 + pw:
                dr.line([x, y0 + ph, x, y0 + ph + 4], fill=(0, 0, 0))
                dr.text((x - 12, y0 + ph + 8), str(t), fill=(0, 0, 0), font=font)
        dr.text((x0 + pw / 2 - 40, y0 + ph + 24), "superpoints (log)", fill=(0, 0, 0), font=font)
        for mi, m in enumerate(methods):
            col = _PALETTE[mi % len(_PALETTE)]
            pts = sorted((s["mean_superpoints"], s[met]) for s in summary if s["method"] == m and not math.isnan(s[met]))
            xy = [(px(c), py(v)) for c, v in pts]
            if len(xy) > 1:
                dr.line(xy, fill=col, width=2)
            for x, y in xy:
                dr.ellipse([x - 3, y - 3, x + 3, y + 3], fill=col)
    ly = mt + ph + mb
    for mi, m in enumerate(methods):
        col = _PALETTE[mi % len(_PALETTE)]
        lx = 10 + ml + (mi % 3) * 220
        yy = ly + 22 * (mi // 3)
        dr.rectangle([lx, yy + 3, lx + 14, yy + 13], fill=col)
        dr.text((lx + 20, yy + 2), m, fill=(0, 0, 0), font=font)
    img.save(path, format="PNG")


def render_figures(result: dict[str, Any], out_dir: str, *, threads: int = 0) -> list[str]:
    """Figure 3: BEV superpoint picture + error map per scene and method (needs keep_superpoints)."""
    from . import render

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    scenes = {sc.name: sc for sc in result.get("_scenes", [])}
    for (scene, method, target), sp in result.get("_superpoints", {}).items():
        sc = scenes[scene]
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in scene)
        path = os.path.join(out_dir, f"{safe}__{method}__{target}.png")
        render.render_bev(sc.xyz, sp, sc.labels, path=path, threads=threads)
        paths.append(path)
    return paths


def _json_default(o: Any):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def write_json(result: dict[str, Any], path: str) -> None:
    clean = {k: v for k, v in result.items() if not k.startswith("_")}
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(clean, fh, indent=1, default=_json_default, allow_nan=True)


# ---------------------------------------------------------------- Figure 4


def feature_consistency(
    embeddings: Any,
    labels: Any,
    blocks: Any,
    *,
    ks: Sequence[int] = (1, 5, 10),
    queries_per_class: int = 200,
    pool_size: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Semantic consistency of embeddings (the paper's Figure 4).

    For each class, up to ``queries_per_class`` labeled query points are drawn; for each
    query the share of its top-k nearest neighbours (Euclidean distance in embedding space)
    that carry its label is measured, with neighbours drawn from

    * ``same_block``: the other labeled points of the query's block,
    * ``cross_block``: labeled points of the other blocks,
    * ``random``: k labeled points drawn at random from the whole scene (no embedding: the
      chance level set by the class frequencies).

    Each candidate pool is subsampled to ``pool_size`` points (seeded), so that the three
    settings compare pools of equal size. Ignored points (-1) are never queries or
    candidates.

    Returns
    -------
    dict: ``classes`` (ids present), ``ks``, ``per_class[setting][k]`` -> list of shares
    (percent, one per class; NaN when a class has no candidates), ``mean[setting][k]`` (mean
    over classes), ``queries`` per class.
    """
    emb = np.asarray(embeddings, dtype=np.float32)
    lab = as_index_array(labels, "labels", length=len(emb), low=-1)
    blk = as_index_array(blocks, "blocks", length=len(emb))
    if emb.ndim != 2:
        raise InputError(f"embeddings: expected shape (N, d), got {emb.shape}")
    ks = sorted(int(check_positive(k_, "ks", integer=True)) for k_ in ks)
    kmax = ks[-1]
    rng = np.random.default_rng(seed)
    labeled = np.flatnonzero(lab >= 0)
    classes = [int(c) for c in np.unique(lab[labeled])]
    settings = ("same_block", "cross_block", "random")
    per_class: dict[str, dict[int, list[float]]] = {s_: {k_: [] for k_ in ks} for s_ in settings}
    nq = []
    by_block: dict[int, np.ndarray] = {}
    for b in np.unique(blk[labeled]):
        by_block[int(b)] = labeled[blk[labeled] == b]

    def shares(q: int, pool: np.ndarray) -> np.ndarray | None:
        pool = pool[pool != q]
        if len(pool) == 0:
            return None
        if len(pool) > pool_size:
            pool = rng.choice(pool, pool_size, replace=False)
        d = ((emb[pool] - emb[q]) ** 2).sum(axis=1)
        kk = min(kmax, len(pool))
        nn = pool[np.argsort(d, kind="stable")[:kk]]
        same = (lab[nn] == lab[q]).astype(np.float64)
        return np.array([same[: min(k_, kk)].mean() for k_ in ks])

    for c in classes:
        members = labeled[lab[labeled] == c]
        qs = members if len(members) <= queries_per_class else rng.choice(members, queries_per_class, replace=False)
        nq.append(int(len(qs)))
        acc = {s_: [] for s_ in settings}
        for q in qs:
            b = int(blk[q])
            r = shares(int(q), by_block[b])
            if r is not None:
                acc["same_block"].append(r)
            others = labeled[blk[labeled] != b]
            r = shares(int(q), others)
            if r is not None:
                acc["cross_block"].append(r)
            rnd = rng.choice(labeled[labeled != q], min(kmax, len(labeled) - 1), replace=False) if len(labeled) > 1 else []
            if len(rnd):
                same = (lab[rnd] == c).astype(np.float64)
                acc["random"].append(np.array([same[:k_].mean() for k_ in ks]))
        for s_ in settings:
            arr = np.array(acc[s_]) if acc[s_] else None
            for i, k_ in enumerate(ks):
                per_class[s_][k_].append(float(100.0 * arr[:, i].mean()) if arr is not None else float("nan"))
    mean = {s_: {k_: float(np.nanmean(per_class[s_][k_])) if classes else float("nan") for k_ in ks} for s_ in settings}
    return {"classes": classes, "ks": ks, "per_class": per_class, "mean": mean, "queries": nq}


def block_ids(xyz: Any, block_size: float) -> np.ndarray:
    """Square xy blocks of ``block_size`` metres: (N,) int64 block id per point."""
    p = np.asarray(xyz, dtype=np.float64)
    q = np.floor((p[:, :2] - p[:, :2].min(axis=0)) / check_positive(block_size, "block_size")).astype(np.int64)
    _, inv = np.unique(q, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def plot_consistency(fc: dict[str, Any], path: str, class_names: Sequence[str] = ()) -> None:
    """Bar charts (one panel per k) of :func:`feature_consistency` results, as PNG."""
    from PIL import Image, ImageDraw, ImageFont

    settings = ("same_block", "cross_block", "random")
    colors = {"same_block": (31, 119, 180), "cross_block": (255, 127, 14), "random": (160, 160, 160)}
    classes = fc["classes"]
    names = [class_names[c] if c < len(class_names) else str(c) for c in classes] + ["mean"]
    ks = fc["ks"]
    bw, gap, ml, mt, mb, ph = 14, 16, 50, 40, 70, 260
    pw = max(330, len(names) * (3 * bw + gap) + gap)
    width, height = len(ks) * (pw + ml + 20) + 10, mt + ph + mb + 30
    img = Image.new("RGB", (width, height), (255, 255, 255))
    dr = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    for pi, k_ in enumerate(ks):
        x0, y0 = 10 + pi * (pw + ml + 20) + ml, mt
        dr.rectangle([x0, y0, x0 + pw, y0 + ph], outline=(0, 0, 0))
        dr.text((x0 + pw / 2 - 60, 12), f"Top-{k_} semantic consistency (%)", fill=(0, 0, 0), font=font)
        for v in range(0, 101, 20):
            y = y0 + ph - v / 100 * ph
            dr.line([x0 - 4, y, x0, y], fill=(0, 0, 0))
            dr.line([x0 + 1, y, x0 + pw - 1, y], fill=(232, 232, 232))
            dr.text((x0 - 30, y - 6), str(v), fill=(0, 0, 0), font=font)
        for ci, nm in enumerate(names):
            gx = x0 + gap + ci * (3 * bw + gap)
            for si, s_ in enumerate(settings):
                val = fc["mean"][s_][k_] if nm == "mean" and ci == len(classes) else fc["per_class"][s_][k_][ci]
                if val != val:  # NaN
                    continue
                top = y0 + ph - val / 100 * ph
                dr.rectangle([gx + si * bw, top, gx + (si + 1) * bw - 2, y0 + ph], fill=colors[s_])
            dr.text((gx, y0 + ph + 6), nm[:10], fill=(0, 0, 0), font=font)
        ly = y0 + ph + 30
        for si, s_ in enumerate(settings):
            lx = x0 + si * 105
            dr.rectangle([lx, ly, lx + 12, ly + 10], fill=colors[s_])
            dr.text((lx + 16, ly - 1), s_.replace("_", " "), fill=(0, 0, 0), font=font)
    img.save(path, format="PNG")
