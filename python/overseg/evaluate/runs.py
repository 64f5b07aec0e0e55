"""Method runs of the evaluation protocol: each method's knob brought to a target count on a
prepared scene, scored per scene, nested overseg runs, and the :func:`evaluate` driver."""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import baselines, protocol
from ..errors import InputError
from ..validation import as_index_array, as_list, check_count, check_mapping, check_threads
from .scenes import EvalScene, check_scene, prepare_scene
from .tables import NESTED_SUFFIX, nesting_cost, summarize

__all__ = [
    "METHODS",
    "DEFAULT_METHODS",
    "COUNT_TOLERANCE",
    "count_superpoints",
    "run_method",
    "scene_metrics",
    "evaluate_scene",
    "evaluate_nested",
    "evaluate",
]

#: method names accepted by :func:`evaluate` (knob in parentheses in the docs)
METHODS = ("overseg", "overseg-geometric", "grid", "grid3d", "vccs", "spg")
DEFAULT_METHODS = ("overseg", "overseg-geometric", "grid", "vccs", "spg")
#: accepted relative deviation of a method's superpoint count from the target (the protocol's)
COUNT_TOLERANCE = protocol.COUNT_TOLERANCE


def count_superpoints(sp: np.ndarray) -> int:
    """Distinct ids of a partition."""
    sp = as_index_array(sp, "sp")
    return int(len(np.unique(sp))) if sp.size else 0


def _run_overseg(
    sc: EvalScene,
    target: int,
    model: Any,
    tolerance: float,
    threads: int,
    max_iter: int,
    params: dict[str, Any],
) -> baselines.BaselineResult:
    from ..pipeline import segment

    feats = sc.features()
    t0 = time.perf_counter()
    seg_kwargs = dict(params)
    last: dict[str, float] = {}

    def fn(req: float) -> np.ndarray:
        t = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = segment(
                sc.xyz,
                n_superpoints=max(1, int(round(req))),
                model=model,
                features=feats,
                threads=threads,
                **seg_kwargs,
            )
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
        c = count_superpoints(lab)
        rel = abs(c - target) / target
        if best is None or rel < best[0]:
            best = (rel, float(key), lab, c)
        if rel <= tolerance:
            break
        req = key * target / max(c, 1)
    if best[0] > tolerance:
        res = baselines.bisect_count(
            fn,
            target,
            0.5 * target,
            2.0 * target,
            decreasing=False,
            tolerance=tolerance,
            max_iter=max_iter,
        )
        if abs(res.count - target) / target < best[0]:
            best = (0.0, res.knob, res.labels, res.count)
        calls += res.iterations
    res = baselines.BisectionResult(best[2], best[1], best[3], calls)
    name = "overseg" if model is not None else "overseg-geometric"
    return baselines.BaselineResult(
        name,
        res.labels,
        "n_superpoints",
        float(int(round(res.knob))),
        res.count,
        res.iterations,
        time.perf_counter() - t0,
        last.get(res.knob, math.nan),
        {"model": model if isinstance(model, (str, type(None))) else type(model).__name__},
    )


_WARNED: set = set()


def run_method(
    sc: EvalScene,
    method: str,
    target: int,
    *,
    tolerance: float = COUNT_TOLERANCE,
    threads: int = 0,
    max_iter: int = 30,
    params: dict[str, Any] | None = None,
) -> baselines.BaselineResult:
    """Run one method on a prepared scene with its knob bisected to ``target`` +- tolerance."""
    check_scene(sc)
    check_method(method)
    target = check_count(target, "target")
    params = dict(check_params(params))
    if method == "overseg":
        model = params.pop("model", "default")
        return _run_overseg(sc, target, model, tolerance, threads, max_iter, params)
    if method == "overseg-geometric":
        params.pop("model", None)
        return _run_overseg(sc, target, None, tolerance, threads, max_iter, params)
    # the rest of METHODS are the baselines (check_method refused anything else)
    colors = sc.colors if method in ("vccs", "spg") else None
    return baselines.run(
        method,
        sc.xyz,
        target,
        colors=colors,
        tolerance=tolerance,
        max_iter=max_iter,
        threads=threads,
        **params,
    )


def check_method(method: Any, name: str = "methods") -> str:
    """``method`` when it is one of :data:`METHODS`; InputError naming them otherwise."""
    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"{name}: expected names from {', '.join(METHODS)}, got {method!r:.80}")
    return method


def check_params(params: Any, name: str = "params") -> dict:
    """``params`` (keyword arguments of a method; None: none) as a dict."""
    if params is None:
        return {}
    return dict(check_mapping(params, name, (), "a dict of keyword arguments or None"))


def scene_metrics(sc: EvalScene, superpoints: np.ndarray, *, threads: int = 0) -> dict[str, Any]:
    """OOA/BR/BP and their raw counts for one scene (:func:`overseg.protocol.score`)."""
    check_scene(sc)
    sp = as_index_array(superpoints, "superpoints", length=sc.n_points, low=0)
    out = protocol.score(sc.labels, sp, sc.edges, threads=threads)
    out.pop("n_superpoints")
    return out


def evaluate_scene(
    scene: Any,
    method: str,
    n_superpoints: int,
    grid: float = protocol.DEFAULT_GRID,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    k: int = protocol.DEFAULT_K,
    tolerance: float = COUNT_TOLERANCE,
    threads: int = 0,
    params: dict[str, Any] | None = None,
    return_superpoints: bool = False,
) -> dict[str, Any]:
    """Evaluate one method on one scene (a path, PointCloud, spec or :class:`EvalScene`)."""
    sc = prepare_scene(
        scene, label_field=label_field, label_map=label_map, grid=grid, k=k, threads=threads
    )
    target = check_count(n_superpoints, "n_superpoints")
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
    extra = {
        k_: v for k_, v in res.params.items() if isinstance(v, (str, int, float, bool, type(None)))
    }
    if extra:
        row["params"] = extra
    row.update(scene_metrics(sc, res.labels, threads=threads))
    if return_superpoints:
        row["superpoints"] = res.labels
    return row


def evaluate_nested(
    sc: EvalScene,
    method: str,
    targets: Sequence[int],
    *,
    threads: int = 0,
    params: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Every level of ONE nested ``overseg.segment(xyz, sorted targets)`` run, one row each.

    ``method``: "overseg" or "overseg-geometric". No per-level bisection (one run gives all
    levels; each count is hit exactly unless the graph has more components). Rows carry the
    method name with :data:`NESTED_SUFFIX`; ``seconds`` is the whole run's time, on the
    finest level's row (0 on the others).
    """
    from ..pipeline import segment

    check_scene(sc)
    if not isinstance(method, str) or method not in ("overseg", "overseg-geometric"):
        raise InputError(f"nested: only overseg methods have nested levels, got {method!r:.80}")
    targets = [check_count(t, "targets") for t in as_list(targets, "targets", "a list of counts")]
    params = dict(check_params(params))
    model = params.pop("model", "default") if method == "overseg" else None
    params.pop("model", None)
    counts = sorted({int(t) for t in targets}, reverse=True)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        levels = segment(
            sc.xyz, counts, model=model, features=sc.features(), threads=threads, **params
        )
    seconds = time.perf_counter() - t0
    rows = []
    for lvl, (target, lab) in enumerate(zip(counts, levels)):
        row: dict[str, Any] = {
            "scene": sc.name,
            "method": method + NESTED_SUFFIX,
            "target": int(target),
            "n_superpoints": count_superpoints(lab),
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


def evaluate(
    scenes: Sequence[Any],
    methods: Sequence[str] = DEFAULT_METHODS,
    n_superpoints: Any = 1050,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    grid: float = protocol.DEFAULT_GRID,
    k: int = protocol.DEFAULT_K,
    tolerance: float = COUNT_TOLERANCE,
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
    targets = (
        [n_superpoints]
        if isinstance(n_superpoints, (int, np.integer))
        else as_list(n_superpoints, "n_superpoints", "a count or a list of counts")
    )
    if not targets:
        raise InputError("n_superpoints: expected at least one target")
    targets = [check_count(t, "n_superpoints") for t in targets]
    methods = [check_method(m) for m in as_list(methods, "methods", "a list of method names")]
    scenes = as_list(scenes, "scenes", "a list of scenes")
    if not scenes:
        raise InputError("scenes: expected at least one scene")
    params = params or {}
    rows: list[dict[str, Any]] = []
    scene_info = []
    sps: dict[tuple[str, str, int], np.ndarray] = {}
    prepared: list[EvalScene] = []
    for spec in scenes:
        t = time.perf_counter()
        sc = prepare_scene(
            spec, label_field=label_field, label_map=label_map, grid=grid, k=k, threads=threads
        )
        scene_info.append(
            {
                "scene": sc.name,
                "n_raw_points": sc.n_raw_points,
                "n_points": sc.n_points,
                "n_labeled": int((sc.labels >= 0).sum()),
                "edges": int(len(sc.edges)),
                "seconds_prepare": round(time.perf_counter() - t, 3),
            }
        )
        prepared.append(sc)
        for target in targets:
            for m in methods:
                row = evaluate_scene(
                    sc,
                    m,
                    target,
                    threads=threads,
                    tolerance=tolerance,
                    params=params.get(m),
                    return_superpoints=keep_superpoints,
                )
                if keep_superpoints:
                    sps[(sc.name, m, target)] = row.pop("superpoints")
                rows.append(row)
                if progress:
                    print(
                        f"{sc.name} {m} @{target}: {row['n_superpoints']} sp, OOA {row['ooa']:.2f} "
                        f"BR {row['br']:.2f} BP {row['bp']:.2f} ({row['seconds_total']:.1f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
        for m in methods if nested else ():
            if not m.startswith("overseg"):
                continue
            for row in evaluate_nested(sc, m, targets, threads=threads, params=params.get(m)):
                rows.append(row)
                if progress:
                    print(
                        f"{sc.name} {row['method']} @{row['target']}: {row['n_superpoints']} sp, "
                        f"OOA {row['ooa']:.2f} BR {row['br']:.2f} BP {row['bp']:.2f}",
                        file=sys.stderr,
                        flush=True,
                    )
    out = {
        "protocol": {
            "grid": grid,
            "k": k,
            "edges": "directed kNN i->j",
            "tolerance_edges": 1,
            "count_tolerance": tolerance,
            "label_field": label_field,
            "label_map": label_map
            if isinstance(label_map, str)
            else getattr(label_map, "name", "custom"),
            "sampling": "voxel mean, majority label",
            "averaging": "micro (raw counts summed)",
        },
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
