"""Classical oversegmentation baselines, each with a count knob.

Three methods, as compared in the paper's Table 2 and in ``overseg evaluate``:

``grid``
    Regular cells: 2D (x, y) columns by default, or 3D voxels (``mode="3d"``). Every point
    takes the id of its cell. Knob: ``cell_size`` (metres); larger = fewer cells. Cells are
    not guaranteed to be connected (a cell may hold a roof edge and the ground below it).
``vccs``
    VCCS supervoxels (Papon et al., CVPR 2013), native (``ops.vccs``): the cloud is voxelised
    at ``voxel_resolution`` (0.2 m default, as in the reference comparison), seeds are laid on
    a ``seed_resolution`` grid and grown breadth-first over the 26-adjacency with the
    spatial/normal(/colour) distance of the paper; every supervoxel is 26-connected over the
    voxels. Knob: ``seed_resolution``; larger = fewer supervoxels.
``spg``
    SPG's geometric partition (Landrieu & Simonovsky, CVPR 2018): voxelise at
    ``voxel_resolution``, per-voxel linearity, planarity, scattering and verticality
    (``ops.geometric_features`` over ``k_features`` neighbours; verticality doubled as in SPG's
    code), a ``k_graph``-NN graph with edge weights ``1 / (edge_weight_threshold + d / mean
    d)``, partitioned by an l0 (Potts) solver. Knob: ``reg_strength``; larger = fewer
    components. Solvers (``backend``):

    * ``"native"`` (default): ``ops.l0_partition``, a greedy bottom-up l0 solver (adjacent
      components merged in increasing order of fidelity increase / shared boundary weight
      while that ratio is below ``reg_strength``). Components are connected over the graph.
    * ``"cut-pursuit"``: the ``cut-pursuit-py`` PyPI package (MIT; Landrieu's l0 cut pursuit).
      Its ``reg_strength`` argument has no effect in version 1.0.12 (measured: identical
      output from 1e-4 to 1e7), so the regularisation is applied by scaling the edge weights,
      which is the same energy.

Every method maps voxel/cell ids back to every input point: no point is left without an id.
:func:`run` bisects a method's knob until the count is within ``tolerance`` (default 5 %) of
the target, the fair-comparison protocol of ``overseg evaluate``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import ops
from .errors import InputError
from .protocol import COUNT_TOLERANCE
from .validation import as_float_matrix, as_points, check_count, check_positive, check_threads

__all__ = [
    "SpgGraph",
    "BaselineResult",
    "BisectionResult",
    "METHODS",
    "bisect_count",
    "grid",
    "vccs",
    "spg",
    "spg_graph",
    "run",
    "cut_pursuit_available",
]


@dataclass
class BisectionResult:
    """Outcome of :func:`bisect_count`."""

    labels: np.ndarray
    knob: float
    count: int
    iterations: int
    history: list = field(default_factory=list)  # [(knob, count), ...]

    @property
    def within(self) -> float:
        """Relative deviation of ``count`` from the target (set by bisect_count)."""
        return float(getattr(self, "_rel", math.nan))


def _count(labels: np.ndarray) -> int:
    return int(labels.max()) + 1 if labels.size else 0


def bisect_count(
    fn: Callable[[float], np.ndarray],
    target: int,
    lo: float,
    hi: float,
    *,
    decreasing: bool = True,
    tolerance: float = COUNT_TOLERANCE,
    max_iter: int = 30,
    expand: int = 8,
) -> BisectionResult:
    """Bisect a positive knob (in log space) until ``fn(knob)`` gives ``target`` +- ``tolerance``.

    Parameters
    ----------
    fn : callable knob -> labels (0..S-1)
    target : int > 0
    lo, hi : float > 0
        Initial bracket; widened geometrically (``expand`` times at most) when the target
        lies outside it.
    decreasing : bool
        True when a larger knob gives fewer superpoints (grid cell size, VCCS seed
        resolution, SPG regularisation).
    tolerance : float
        Accepted relative deviation ``|count - target| / target``.
    max_iter : int
        Calls to ``fn`` at most (bracket widening included).

    Returns
    -------
    BisectionResult
        The closest result seen (in relative deviation) when the tolerance is never met.
    """
    target = check_count(target, "target")
    lo, hi = float(lo), float(hi)
    if not (0 < lo < hi):
        raise InputError(f"bisect_count: expected 0 < lo < hi, got lo={lo}, hi={hi}")
    history: list = []
    best: tuple[float, float, np.ndarray, int] | None = None
    calls = 0

    def evaluate(k: float) -> int:
        nonlocal best, calls
        labels = fn(k)
        calls += 1
        c = _count(labels)
        history.append((k, c))
        rel = abs(c - target) / target
        if best is None or rel < best[0]:
            best = (rel, k, labels, c)
        return c

    def done() -> bool:
        return best is not None and best[0] <= tolerance

    def too_many(c: int) -> bool:  # count above target -> move knob towards "fewer"
        return c > target

    c_lo = evaluate(lo)
    if not done():
        c_hi = evaluate(hi)
    else:
        c_hi = c_lo
    # widen the bracket so that it straddles the target
    for _ in range(expand):
        if done() or calls >= max_iter:
            break
        if decreasing:
            if c_lo < target:  # even the smallest knob gives too few
                hi, c_hi = lo, c_lo
                lo = lo / 4.0
                c_lo = evaluate(lo)
                continue
            if c_hi > target:
                lo, c_lo = hi, c_hi
                hi = hi * 4.0
                c_hi = evaluate(hi)
                continue
        else:
            if c_lo > target:
                hi, c_hi = lo, c_lo
                lo = lo / 4.0
                c_lo = evaluate(lo)
                continue
            if c_hi < target:
                lo, c_lo = hi, c_hi
                hi = hi * 4.0
                c_hi = evaluate(hi)
                continue
        break
    while not done() and calls < max_iter:
        mid = math.sqrt(lo * hi)
        c = evaluate(mid)
        if (too_many(c) and decreasing) or (not too_many(c) and not decreasing):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-6:
            break
    assert best is not None
    res = BisectionResult(best[2], float(best[1]), int(best[3]), calls, history)
    object.__setattr__(res, "_rel", best[0])
    return res


def _recentred(xyz: Any) -> np.ndarray:
    pts = as_points(xyz, "xyz")
    p64 = pts.astype(np.float64, copy=False)
    if len(p64) == 0:
        return p64
    origin = np.floor(p64.min(axis=0))
    return p64 - origin


# ---------------------------------------------------------------- grid


def grid(
    xyz: Any,
    *,
    cell_size: float,
    mode: str = "2d",
    threads: int = 0,
) -> np.ndarray:
    """Regular grid cells: per-point cell id 0..S-1 (cells in lexicographic order).

    ``mode="2d"`` uses (x, y) columns of ``cell_size`` metres, ``"3d"`` cubic voxels.
    """
    p = _recentred(xyz)
    cell_size = check_positive(cell_size, "cell_size")
    threads = check_threads(threads)
    if mode not in ("2d", "3d"):
        raise InputError(f"mode: expected '2d' or '3d', got {mode!r}")
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    if mode == "2d":
        p = p.copy()
        p[:, 2] = 0.0
    g = ops.voxelize(p, cell_size, threads=threads)
    return g.inverse


# ---------------------------------------------------------------- vccs


def vccs(
    xyz: Any,
    *,
    seed_resolution: float,
    voxel_resolution: float = 0.2,
    colors: Any = None,
    spatial_importance: float = 1.0,
    normal_importance: float = 1.0,
    color_importance: float = 0.2,
    refine_iterations: int = 2,
    threads: int = 0,
    _voxels: tuple[Any, np.ndarray, np.ndarray | None] | None = None,
) -> np.ndarray:
    """VCCS supervoxels; per-point id 0..S-1 (see the module docstring).

    ``colors``: optional (N, 3) per-point colour, in [0, 1] or 0..255/0..65535 (rescaled by
    its maximum).
    """
    threads = check_threads(threads)
    if _voxels is None:
        p = _recentred(xyz)
        if len(p) == 0:
            return np.zeros(0, dtype=np.int64)
        voxels = _vccs_voxels(
            p, check_positive(voxel_resolution, "voxel_resolution"), colors, threads
        )
    else:
        voxels = _voxels
    g, centroids, vcol = voxels
    lab = ops.vccs(
        centroids,
        g.coords,
        voxel_resolution=voxel_resolution,
        seed_resolution=seed_resolution,
        colors=vcol,
        spatial_importance=spatial_importance,
        normal_importance=normal_importance,
        color_importance=color_importance,
        refine_iterations=refine_iterations,
        threads=threads,
    )
    return lab[g.inverse]


def _scale_colors(colors: Any, n: int) -> np.ndarray | None:
    if colors is None:
        return None
    c = as_float_matrix(colors, "colors", cols=3).astype(np.float64)
    if len(c) != n:
        raise InputError(f"colors: expected one row per point ({n}), got {len(c)}")
    mx = float(c.max()) if c.size else 1.0
    if mx > 255.0:
        c = c / 65535.0
    elif mx > 1.0:
        c = c / 255.0
    return c


def _vccs_voxels(p: np.ndarray, voxel_resolution: float, colors: Any, threads: int):
    g = ops.voxelize(p, voxel_resolution, threads=threads)
    centroids = g.means
    c = _scale_colors(colors, len(p))
    vcol = ops.voxel_mean(c, g, threads=threads).astype(np.float32) if c is not None else None
    return g, centroids, vcol


# ---------------------------------------------------------------- spg


def cut_pursuit_available() -> bool:
    """Whether the optional ``cut-pursuit-py`` package can be imported."""
    try:
        import cut_pursuit_py  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return True


@dataclass
class SpgGraph:
    """Voxel graph and features of SPG's partition, computed once per cloud."""

    grid: Any
    features: np.ndarray  # (M, D) float32
    edges: np.ndarray  # (E, 2) int64 directed i -> j (k-NN)
    edge_weights: np.ndarray  # (E,) float64


def spg_graph(
    xyz: Any,
    *,
    voxel_resolution: float = 0.2,
    k_features: int = 45,
    k_graph: int = 10,
    edge_weight_threshold: float = 1.0,
    colors: Any = None,
    threads: int = 0,
) -> SpgGraph:
    """SPG's features and weighted k-NN graph over the voxel centroids.

    Features: linearity, planarity, scattering, 2 x verticality (SPG's partition code), plus
    RGB in [0, 1] when ``colors`` is given. Edges: each voxel to its ``k_graph`` nearest
    neighbours, weight ``1 / (edge_weight_threshold + d / mean(d))``.
    """
    p = _recentred(xyz)
    threads = check_threads(threads)
    voxel_resolution = check_positive(voxel_resolution, "voxel_resolution")
    k_features = check_count(k_features, "k_features")
    k_graph = check_count(k_graph, "k_graph")
    g = ops.voxelize(p, voxel_resolution, threads=threads)
    cen = g.means.astype(np.float32)
    m = len(cen)
    kf = min(k_features, max(m - 1, 1))
    nbr_f, _ = ops.knn(cen, kf, threads=threads)
    geo = ops.geometric_features(cen, nbr_f, threads=threads)
    feats = np.stack(
        [geo.linearity, geo.planarity, geo.scattering, 2.0 * geo.verticality], axis=1
    ).astype(np.float32)
    c = _scale_colors(colors, len(p))
    if c is not None:
        feats = np.concatenate(
            [feats, ops.voxel_mean(c, g, threads=threads).astype(np.float32)], axis=1
        )
    kg = min(k_graph, kf)
    nbr = nbr_f[:, :kg]
    # distances of the first kg neighbours (knn is sorted by distance)
    d = np.linalg.norm(cen[np.maximum(nbr, 0)] - cen[:, None, :], axis=2)
    valid = nbr >= 0
    src = np.repeat(np.arange(m, dtype=np.int64), kg).reshape(m, kg)[valid]
    dst = nbr[valid]
    dist = d[valid].astype(np.float64)
    mean_d = float(dist.mean()) if dist.size else 1.0
    w = 1.0 / (edge_weight_threshold + dist / max(mean_d, 1e-12))
    return SpgGraph(g, np.ascontiguousarray(feats), np.stack([src, dst], axis=1), w)


def _spg_partition(graph: SpgGraph, reg_strength: float, backend: str, threads: int) -> np.ndarray:
    if backend == "native":
        return ops.l0_partition(
            graph.features,
            graph.edges,
            reg_strength=reg_strength,
            edge_weights=graph.edge_weights,
            threads=threads,
        )
    if backend == "cut-pursuit":
        import cut_pursuit_py

        e = graph.edges
        comp = cut_pursuit_py.perform_cut_pursuit(
            reg_strength=1.0,
            D=graph.features.shape[1],
            pc_vec=np.ascontiguousarray(graph.features, dtype=np.float32),
            edge_weights=np.ascontiguousarray(graph.edge_weights * reg_strength, dtype=np.float32),
            Eu=np.ascontiguousarray(e[:, 0], dtype=np.uint32),
            Ev=np.ascontiguousarray(e[:, 1], dtype=np.uint32),
            verbose=False,
        )
        comp = np.asarray(comp, dtype=np.int64)
        # renumber by smallest node id (same convention as the native solver)
        _, first, inv = np.unique(comp, return_index=True, return_inverse=True)
        rank = np.empty(len(first), dtype=np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(len(first))
        return rank[inv.reshape(-1)]
    raise InputError(f"backend: expected 'native' or 'cut-pursuit', got {backend!r}")


def _resolve_backend(backend: str) -> str:
    if backend == "auto":
        return "cut-pursuit" if cut_pursuit_available() else "native"
    if backend == "cut-pursuit" and not cut_pursuit_available():
        raise InputError(
            "backend: 'cut-pursuit' needs the optional package cut-pursuit-py "
            "(pip install cut-pursuit-py)"
        )
    if backend not in ("native", "cut-pursuit"):
        raise InputError(f"backend: expected 'native', 'cut-pursuit' or 'auto', got {backend!r}")
    return backend


def spg(
    xyz: Any,
    *,
    reg_strength: float,
    voxel_resolution: float = 0.2,
    k_features: int = 45,
    k_graph: int = 10,
    edge_weight_threshold: float = 1.0,
    colors: Any = None,
    backend: str = "native",
    threads: int = 0,
    _graph: SpgGraph | None = None,
) -> np.ndarray:
    """SPG geometric partition; per-point id 0..S-1 (see the module docstring)."""
    threads = check_threads(threads)
    if (
        isinstance(reg_strength, bool)
        or not isinstance(reg_strength, (int, float))
        or not reg_strength >= 0
    ):
        raise InputError(f"reg_strength: expected a number >= 0, got {reg_strength!r}")
    backend = _resolve_backend(backend)
    graph = _graph
    if graph is None:
        if len(as_points(xyz, "xyz")) == 0:
            return np.zeros(0, dtype=np.int64)
        graph = spg_graph(
            xyz,
            voxel_resolution=voxel_resolution,
            k_features=k_features,
            k_graph=k_graph,
            edge_weight_threshold=edge_weight_threshold,
            colors=colors,
            threads=threads,
        )
    lab = _spg_partition(graph, float(reg_strength), backend, threads)
    return lab[graph.grid.inverse]


# ---------------------------------------------------------------- count-controlled runs


@dataclass
class BaselineResult:
    """A method run at a target count."""

    method: str
    labels: np.ndarray  # (N,) int64 per input point
    knob_name: str
    knob: float
    count: int
    iterations: int
    seconds: float  # total, bisection included
    seconds_final: float  # one run at the final knob (preprocessing included)
    params: dict[str, Any] = field(default_factory=dict)


def _extent_area(p: np.ndarray) -> float:
    span = p.max(axis=0) - p.min(axis=0) if len(p) else np.zeros(3)
    return max(float(span[0] * span[1]), 1e-6)


def run(
    method: str,
    xyz: Any,
    n_superpoints: int,
    *,
    colors: Any = None,
    tolerance: float = COUNT_TOLERANCE,
    max_iter: int = 30,
    threads: int = 0,
    **params: Any,
) -> BaselineResult:
    """Run a baseline with its knob bisected until the count is within ``tolerance``.

    Parameters
    ----------
    method : "grid", "grid3d", "vccs" or "spg"
    xyz : (N, 3) points
    n_superpoints : int
        Target count.
    colors : (N, 3), optional
        Used by vccs and spg.
    params : extra keyword arguments of the method (e.g. ``voxel_resolution``,
        ``backend`` for spg).
    """
    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    n_superpoints = check_count(n_superpoints, "n_superpoints")
    threads = check_threads(threads)
    p = _recentred(xyz)
    if len(p) == 0:
        return BaselineResult(
            method, np.zeros(0, dtype=np.int64), METHODS[method], math.nan, 0, 0, 0.0, 0.0, params
        )
    t0 = time.perf_counter()
    area = _extent_area(p)
    # a starting guess for the knob that gives about n_superpoints cells on a flat scene
    side = math.sqrt(area / n_superpoints)
    if method in ("grid", "grid3d"):
        mode = "2d" if method == "grid" else "3d"
        t_pre = 0.0

        def fn(k: float) -> np.ndarray:
            return grid(p, cell_size=k, mode=mode, threads=threads)

        lo, hi = side / 3.0, side * 3.0
    elif method == "vccs":
        vr = float(params.get("voxel_resolution", 0.2))
        tp = time.perf_counter()
        voxels = _vccs_voxels(p, check_positive(vr, "voxel_resolution"), colors, threads)
        t_pre = time.perf_counter() - tp
        kw = {k: v for k, v in params.items() if k != "voxel_resolution"}

        def fn(k: float) -> np.ndarray:
            return vccs(
                p, seed_resolution=k, voxel_resolution=vr, threads=threads, _voxels=voxels, **kw
            )

        lo, hi = max(side / 3.0, 2.0 * vr), max(side * 3.0, 8.0 * vr)
    else:  # spg
        backend = _resolve_backend(str(params.pop("backend", "native")))
        tp = time.perf_counter()
        graph = spg_graph(p, colors=colors, threads=threads, **params)
        t_pre = time.perf_counter() - tp
        params["backend"] = backend

        def fn(k: float) -> np.ndarray:
            return spg(p, reg_strength=k, backend=backend, threads=threads, _graph=graph)

        lo, hi = 1e-3, 1.0
    times: dict[float, float] = {}

    def timed(k: float) -> np.ndarray:
        t = time.perf_counter()
        out = fn(k)
        times[k] = time.perf_counter() - t
        return out

    res = bisect_count(
        timed, n_superpoints, lo, hi, decreasing=True, tolerance=tolerance, max_iter=max_iter
    )
    total = time.perf_counter() - t0
    return BaselineResult(
        method,
        res.labels,
        METHODS[method],
        res.knob,
        res.count,
        res.iterations,
        total,
        t_pre + times.get(res.knob, 0.0),
        dict(params),
    )


#: method name -> name of its count knob
METHODS: dict[str, str] = {
    "grid": "cell_size",
    "grid3d": "cell_size",
    "vccs": "seed_resolution",
    "spg": "reg_strength",
}
