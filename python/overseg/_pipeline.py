"""Raw points to superpoints: :func:`segment`.

Pipeline (every stage is a native kernel from :mod:`overseg.ops`):

1. ``voxelize`` the points and average coordinates and features per voxel. The voxel edge
   defaults to :func:`choose_voxel_size`: 0.1 to 0.3 m from the point density in geometric
   mode (coarse for sparse airborne scans, whose point spacing makes finer voxels copies of
   the points), the encoder's own grid with a learned model. Coordinates are
   recentred on a float64 origin first, so UTM/Lambert coordinates in float32 or float64
   keep millimetre precision.
2. ``knn`` over voxel centroids: one exact k-NN query gives both the neighbourhoods for the
   per-voxel descriptors and the voxel adjacency graph.
3. Per-voxel descriptors. ``model=None`` (geometric mode): surface normal, linearity,
   planarity, scattering, verticality (``geometric_features``), height above a local ground
   estimate (:func:`overseg.spatial.height_above_ground`), plus the per-point ``features`` (intensity, colour), each scaled to a
   comparable range. ``model="default"``: the bundled hybrid encoder
   (:mod:`overseg.model.hybrid`) appends a learned embedding of those same per-voxel inputs
   to the geometric columns (stage "embed", after "descriptors"); a PTv3-family checkpoint
   embeds every voxel of its own grid before the k-NN query instead. When the encoder or its
   bundled weights are not available, a warning names the fallback and the geometric
   descriptors are used.
4. ``cluster_superpoints`` on the voxel graph with the voxel point counts as weights: every
   superpoint is connected in the voxel graph and the count is within +-10 % of the target.
   With a list of counts (or regularizations), the coarser levels continue the greedy on the
   contracted graph of the finest level (:mod:`overseg.hierarchy`): nested, connected levels.
5. Voxel ids are propagated back to every input point (the voxel inverse): no point is lost.

Every knob comes from a frozen :class:`overseg.config.SegmentConfig` (``config=``); the
measurements behind the defaults are in ``benchmarks/RESULTS.md``.

Default resolution: without ``n_superpoints`` the target count is the number of occupied
``resolution``-metre cubes (``resolution=2.0``: about one superpoint per 2 m x 2 m of scanned
surface, independent of point density).
"""

from __future__ import annotations

import math
import numbers
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from . import ops
from .config import DEFAULT_CONFIG, SegmentConfig
from .errors import InputError
from .hierarchy import Hierarchy, check_counts, check_regularizations, nest_voxels
from .spatial import height_above_ground
from .validation import (
    as_array,
    as_float_matrix,
    check_positive,
    check_threads,
    describe,
    result_count_note,
    warn_result_count,
)

__all__ = [
    "segment",
    "Segmentation",
    "choose_voxel_size",
    "default_n_superpoints",
    "geometric_descriptors",
    "surface_area",
    "resolve_model",
    "voxel_descriptors",
    "VoxelDescriptors",
    "DEFAULT_MODEL",
]

#: what ``segment(points)`` (and the CLI's ``--model``) use when no model is named: None =
#: geometric descriptors, "default" = the bundled learned encoder. Chosen by the held-back
#: comparison of the model card (``overseg/weights/README.md``).
DEFAULT_MODEL: Optional[str] = None


@dataclass
class Segmentation:
    """Detailed result of :func:`segment` (``return_details=True``).

    Attributes
    ----------
    labels : (N,) int64
        Superpoint id of every input point, 0..S-1.
    centroids : (S, 3) float64
        Mean input coordinate of each superpoint's points (input frame).
    sizes : (S,) int64
        Points per superpoint.
    n_superpoints : int
        S.
    voxel_labels : (M,) int64
        Superpoint id of every voxel.
    voxel_inverse : (N,) int64
        Voxel id of every input point.
    voxel_centroids : (M, 3) float64
        Mean coordinate of each voxel (input frame).
    voxel_counts : (M,) int64
        Points per voxel.
    edges : (E, 2) int64
        Voxel adjacency graph the clustering ran on (voxel ids).
    voxel_size : float
    origin : (3,) float64
        Float64 origin the coordinates were recentred on before float32 work.
    mode : str
        "geometric" or "model".
    timings : dict[str, float]
        Wall-clock seconds per stage (load model and embed (model mode), voxelize, knn,
        descriptors, cluster, levels (several counts), propagate, total).
    cpu_timings : dict[str, float]
        Process CPU seconds (all threads) per stage, same keys: robust on a loaded machine.
    config : SegmentConfig
        The configuration the run used.
    """

    labels: np.ndarray
    centroids: np.ndarray
    sizes: np.ndarray
    n_superpoints: int
    voxel_labels: np.ndarray
    voxel_inverse: np.ndarray
    voxel_centroids: np.ndarray
    voxel_counts: np.ndarray
    edges: np.ndarray
    voxel_size: float
    origin: np.ndarray
    mode: str
    timings: dict = field(default_factory=dict)
    cpu_timings: dict = field(default_factory=dict)
    config: SegmentConfig = DEFAULT_CONFIG

    def __len__(self) -> int:
        return int(len(self.labels))


class _Stages:
    """Per-stage timings plus an optional tqdm bar (one step per stage)."""

    def __init__(self, names: list[str], progress: bool):
        self.timings: dict[str, float] = {}
        self.cpu_timings: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._last = self._t0
        self._c0 = self._clast = time.process_time()
        self._bar = None
        if progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=len(names), desc="segment", unit="stage", leave=False)
            self._bar.set_postfix_str(names[0])
        self._names = names
        self._i = 0

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self._last
        self._last = now
        cnow = time.process_time()
        self.cpu_timings[name] = self.cpu_timings.get(name, 0.0) + cnow - self._clast
        self._clast = cnow
        if self._bar is not None:
            self._i += 1
            self._bar.update(1)
            if self._i < len(self._names):
                self._bar.set_postfix_str(self._names[self._i])

    def reorder(self, names: list[str]) -> None:
        """New stage order (same stages) for the progress bar."""
        self._names = names

    def close(self) -> dict:
        self.timings["total"] = time.perf_counter() - self._t0
        self.cpu_timings["total"] = time.process_time() - self._c0
        if self._bar is not None:
            self._bar.close()
        return self.timings


# ------------------------------------------------------------------ inputs


def _check_config(config: Any) -> SegmentConfig:
    if config is None:
        return DEFAULT_CONFIG
    if not isinstance(config, SegmentConfig):
        raise InputError(f"config: expected an overseg.SegmentConfig, got {type(config).__name__}")
    return config


def _split_points(points: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """(N,3) coordinates and (N,C) extra columns (or None) from an array, tensor or PointCloud."""
    if hasattr(points, "xyz") and hasattr(points, "attributes"):
        return _split_points(points.xyz)[0], None
    arr = as_array(points, "points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3) or (N, 3 + C), got {describe(arr)}")
    arr = as_float_matrix(arr, "points")
    if arr.shape[1] == 3:
        return arr, None
    return np.ascontiguousarray(arr[:, :3]), np.ascontiguousarray(arr[:, 3:])


def _as_features(features: Any, n: int) -> np.ndarray | None:
    if features is None:
        return None
    arr = as_array(features, "features")
    if arr.ndim == 1:
        arr = arr[:, None]
    arr = as_float_matrix(arr, "features")
    if len(arr) != n:
        raise InputError(f"features: expected one row per point ({n}), got {describe(arr)}")
    return arr


def _is_level_list(value: Any) -> bool:
    """A list/tuple/array of per-level values (several nested levels)."""
    return isinstance(value, (list, tuple, np.ndarray))


def _check_count(value: Any, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError(f"{name}: expected a positive integer or None, got {value!r}")
    return int(value)


def _check_model(model: Any) -> Any:
    if model is None:
        return None
    if isinstance(model, os.PathLike):
        model = os.fspath(model)
    if isinstance(model, str):
        if model.lower() in ("none", "geometric", ""):
            return None
        if model != "default" and not os.path.exists(model):
            raise InputError(f"model: expected 'default', None or an existing checkpoint path, got {model!r} (file not found)")
    return model


def resolve_model(model: Any, *, caller: str = "overseg.segment", stacklevel: int = 3) -> Any:
    """The encoder ``model`` names (loaded), or None for geometric mode.

    ``model="default"`` that cannot be loaded (torch missing, weights missing) warns once
    with a ``RuntimeWarning`` naming the reason and falls back to geometric mode (None);
    any other model that cannot be loaded raises :class:`InputError`.
    """
    model = _check_model(model)
    if model is None:
        return None
    try:
        from . import model as model_mod  # imports torch

        return model_mod.load_model(model)
    except (ImportError, FileNotFoundError, AttributeError) as exc:
        if not (isinstance(model, str) and model == "default"):
            raise InputError(f"model: could not load {model!r}: {exc}") from None
        warnings.warn(
            f"{caller}: the bundled learned model is not available ({type(exc).__name__}: {exc}); "
            "falling back to geometric descriptors (model=None)",
            RuntimeWarning,
            stacklevel=stacklevel,
        )
        return None


def _net_voxel_size(net: Any, cfg: SegmentConfig) -> float:
    v = getattr(net, "voxel_size", None)
    return float(v) if isinstance(v, numbers.Real) and v > 0 else cfg.model_voxel_size


# ------------------------------------------------------------------ voxel size


def _sample_occupancy(sample: np.ndarray, p: float, size: float) -> float:
    """Point-weighted voxel occupancy sum(c^2)/N of the full cloud, from a Bernoulli(p) sample.

    E[sum c_s^2] = p^2 sum c^2 + p (1 - p) N, so (sum c_s^2 - (1 - p) m) / (p m) is unbiased
    (m = p N sampled points).
    """
    cells = np.floor(sample / size).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, c = np.unique(key, return_counts=True)
    m = len(sample)
    return max(1.0, (float((c.astype(np.float64) ** 2).sum()) - (1.0 - p) * m) / (p * m))


def _auto_voxel_size(xyz: np.ndarray, cfg: SegmentConfig = DEFAULT_CONFIG) -> float:
    """choose_voxel_size of geometric mode on validated (N, 3) coordinates."""
    sizes = cfg.auto_voxel_sizes
    n = len(xyz)
    if n == 0:
        return sizes[-1]
    if n > cfg.auto_sample:
        # sorted, duplicate-free indices: a Bernoulli-like sample read in memory order
        # (np.sort + run starts: np.unique without counts is much slower)
        idx = np.sort(np.random.default_rng(0).integers(0, n, cfg.auto_sample))
        idx = idx[np.r_[True, idx[1:] != idx[:-1]]]
        sample = xyz[idx].astype(np.float64)
    else:
        sample = xyz.astype(np.float64)
    sample -= sample.min(axis=0)
    p = len(sample) / n
    for size in sorted(sizes, reverse=True)[:-1]:  # sparse scans stop at the first
        if _sample_occupancy(sample, p, size) <= cfg.auto_occupancy:
            return size
    return sizes[0]


def choose_voxel_size(points: Any, *, model: Any = None, config: Optional[SegmentConfig] = None) -> float:
    """Voxel edge (m) that ``segment(points, voxel_size=None)`` uses.

    Geometric mode (``model=None``): the largest of ``config.auto_voxel_sizes`` (0.1 ... 0.3
    m by default) whose point-weighted occupancy is at most ``config.auto_occupancy`` (the
    number of points sharing the voxel of an average point; the smallest size when none
    qualifies), estimated on a fixed-seed sample of ``config.auto_sample`` points: sparse
    airborne scans get coarse voxels, dense mobile or indoor scans fine ones. With a
    learned model: the model's own grid (``model.voxel_size``), so every graph node is one
    encoder voxel; geometric mode's choice for the hybrid encoder (it works on geometric
    mode's grid) and when the default model is not available (the fallback of
    :func:`segment`).
    """
    cfg = _check_config(config)
    net = resolve_model(model, caller="overseg.choose_voxel_size")
    if net is not None and not _is_hybrid(net):
        return _net_voxel_size(net, cfg)
    return _auto_voxel_size(_split_points(points)[0], cfg)


# ------------------------------------------------------------------ descriptors


def _robust_center_spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column: median and a robust spread (IQR/1.35, falling back to std, then 1)."""
    med = np.median(x, axis=0)
    q75, q25 = np.percentile(x, [75, 25], axis=0)
    spread = (q75 - q25) / 1.349
    std = x.std(axis=0)
    return med, np.where(spread > 1e-9, spread, np.where(std > 1e-9, std, 1.0))


def _robust_scale(x: np.ndarray) -> np.ndarray:
    """Standardise columns by their median and a robust spread (:func:`_robust_center_spread`)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if len(x) == 0:
        return x.astype(np.float32)
    med, spread = _robust_center_spread(x)
    return ((x - med) / spread).astype(np.float32)


def geometric_descriptors(
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    features: np.ndarray | None = None,
    *,
    spatial_scale: float,
    origin: Any = None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
    extra_cols: int = 0,
    parts: Optional[dict] = None,
) -> np.ndarray:
    """Per-voxel geometric descriptors used by ``segment(model=None)``.

    Columns (each group times its ``config.weights`` entry; groups of weight 0 are left out):
    ``xyz / spatial_scale`` (compactness), linearity, planarity, scattering, verticality
    (``ops.geometric_features`` over the k-NN neighbourhood, averaged ``config.smoothing``
    times over the neighbours), |normal|, log-compressed height above the local ground
    (:func:`overseg.spatial.height_above_ground`), and robust-standardised ``features``
    columns (the feature group has unit total variance whatever the number of columns).

    Parameters
    ----------
    local_xyz : (M, 3) float32 recentred voxel centroids
    neighbors : (M, k) int32 or int64 k-NN indices (-1 padded, self excluded)
    features : (M, C) per-voxel attributes or None
    spatial_scale : float
        Metres per unit of the coordinate features.
    origin : (3,) float64 offset of ``local_xyz`` (aligns the ground cells); default 0
    config : SegmentConfig, optional
    extra_cols : uninitialised columns appended on the right for the caller (the hybrid
        encoder's embedding), so no (M, D) concatenation copy is made
    parts : optional dict that receives the unsmoothed ``"eigen"`` (M, 4) block and the
        ``"height"`` above ground (M,) (computed when absent from the weights), for reuse
    """
    cfg = _check_config(config)
    w = cfg.weights
    # each group is written into its columns of one preallocated float32 array (no concat)
    m = len(local_xyz)
    use_feat = features is not None and features.shape[1] and w.features
    col = _descriptor_offsets(cfg, features.shape[1] if use_feat else 0)
    out = np.empty((m, int(col[-1]) + int(extra_cols)), dtype=np.float32)
    if w.xyz:
        np.multiply(local_xyz, np.float32(w.xyz / spatial_scale), out=out[:, col[0] : col[1]])
    if w.eigen or w.normal or parts is not None:
        gf = ops.geometric_features(local_xyz, neighbors, threads=threads)
        if parts is not None:
            parts["eigen"] = gf.as_array()
        if w.eigen:
            eig = ops.smooth_rows(gf.as_array(), neighbors, cfg.smoothing, threads=threads)
            np.multiply(eig, np.float32(w.eigen), out=out[:, col[1] : col[2]])
            del eig
        if w.normal:
            normals = np.abs(np.asarray(gf.normals, dtype=np.float32))
            normals = ops.smooth_rows(normals, neighbors, cfg.smoothing, threads=threads)
            np.multiply(normals, np.float32(w.normal), out=out[:, col[2] : col[3]])
        del gf
    if w.height or parts is not None:
        h = height_above_ground(local_xyz, cell=cfg.ground_cell, window=cfg.ground_window, origin=origin, threads=threads)
        if parts is not None:
            parts["height"] = h
        if w.height:
            out[:, col[3]] = w.height * np.log1p(h / np.float32(cfg.height_scale))
    if use_feat:
        out[:, col[4] : col[5]] = w.features * _robust_scale(features) / math.sqrt(features.shape[1])
    return out


def _descriptor_offsets(cfg: SegmentConfig, n_feats: int) -> np.ndarray:
    """Column offsets of the groups of :func:`geometric_descriptors`: xyz, eigen, normal,
    height, features (a group of weight 0 has width 0)."""
    w = cfg.weights
    widths = [3 if w.xyz else 0, 4 if w.eigen else 0, 3 if w.normal else 0, 1 if w.height else 0,
              n_feats if w.features else 0]  # fmt: skip
    return np.cumsum([0] + widths)


def _xyz_columns(net: Any, cfg: SegmentConfig) -> tuple[slice | None, float]:
    """The descriptor columns holding ``xyz * weight / spatial_scale`` and that weight.

    Geometric mode and the hybrid encoder (geometric columns first, embedding appended):
    the first three; another encoder: the three appended to its embedding.
    """
    if net is not None and not _is_hybrid(net):
        return (slice(-3, None) if cfg.model_xyz_weight else None), float(cfg.model_xyz_weight)
    return (slice(0, 3) if cfg.weights.xyz else None), float(cfg.weights.xyz)


def _embed(
    net: Any, voxel_xyz: np.ndarray, feats: np.ndarray | None, threads: int, progress: bool, extra_cols: int = 0
) -> np.ndarray:
    """Learned per-voxel embeddings of a loaded encoder.

    The result has ``extra_cols`` more (uninitialised) columns for the caller to fill: the
    encoder writes straight into the left block, so no (M, d) copy is made for the
    concatenation.
    """
    from . import model as model_mod

    f32 = None if feats is None else feats.astype(np.float32)
    d = getattr(net, "out_dim", None)
    if isinstance(d, numbers.Integral) and d > 0:
        buf = np.empty((len(voxel_xyz), int(d) + extra_cols), dtype=np.float32)
        model_mod.embed(net, voxel_xyz, f32, threads=threads, progress=progress, out=buf[:, : int(d)])
        return buf
    emb = model_mod.embed(net, voxel_xyz, f32, threads=threads, progress=progress)
    emb = np.ascontiguousarray(as_array(emb, "embeddings"), dtype=np.float32)
    if emb.ndim != 2 or len(emb) != len(voxel_xyz):
        raise InputError(f"model: embed returned {describe(emb)}, expected ({len(voxel_xyz)}, d)")
    if extra_cols:
        emb = np.concatenate([emb, np.empty((len(emb), extra_cols), dtype=np.float32)], axis=1)
    return emb


def _is_hybrid(net: Any) -> bool:
    from .model.hybrid import is_hybrid

    return is_hybrid(net)


def _hybrid_descriptors(net, vox: _Voxels, neighbors, scale: float, voxel_size: float, cfg: SegmentConfig,
                        threads: int, stages: _Stages) -> np.ndarray:
    """Geometric descriptors with the hybrid encoder's embedding x ``embed_weight`` on the right.

    The encoder's inputs reuse the covariance features and the ground estimate of the
    geometric columns (stage "descriptors"); its MLP is stage "embed".
    """
    from .model.hybrid import hybrid_embed, hybrid_inputs

    parts: dict = {}
    d = int(net.out_dim)
    desc = geometric_descriptors(vox.local, neighbors, vox.features, spatial_scale=scale, origin=vox.origin,
                                 config=cfg, threads=threads, extra_cols=d, parts=parts)
    x = hybrid_inputs(vox.local, neighbors, vox.counts, parts.pop("height"), voxel_size=voxel_size,
                      eigen=parts.pop("eigen"), threads=threads)
    stages.done("descriptors")
    hybrid_embed(net, x, threads=threads, out=desc[:, desc.shape[1] - d :], scale=net.embed_weight)
    stages.done("embed")
    return desc


# ------------------------------------------------------------------ counts


def surface_area(local_xyz: np.ndarray, *, config: Optional[SegmentConfig] = None, threads: int = 0) -> float:
    """Scanned surface area estimate (m^2): occupied ``config.area_cell`` cubes x area_cell^2."""
    cell = _check_config(config).area_cell
    if len(local_xyz) == 0:
        return 0.0
    return ops.occupied_cells(local_xyz, cell, threads=threads)[0] * cell**2


def default_n_superpoints(voxel_xyz: np.ndarray, resolution: float = DEFAULT_CONFIG.resolution, *, threads: int = 0) -> int:
    """Target count used when ``n_superpoints`` is not given: occupied ``resolution``-m cubes."""
    if len(voxel_xyz) == 0:
        return 0
    return max(1, ops.occupied_cells(voxel_xyz, resolution, threads=threads)[0])


def _area_and_default_count(
    local_xyz: np.ndarray, resolution: float, n_superpoints: int | None, cfg: SegmentConfig, threads: int
) -> tuple[float, int]:
    """surface_area() and (n_superpoints or default_n_superpoints()) from one pass over the points.

    When ``resolution`` is a whole multiple of the area cell the area cubes nest in the
    resolution cubes (both grids are aligned on multiples of their size), so one
    ``occupied_cells`` sort counts both.
    """
    cell = cfg.area_cell
    ratio = resolution / cell
    nested = abs(ratio - round(ratio)) <= 1e-9 and round(ratio) >= 1
    cells, parents = ops.occupied_cells(local_xyz, cell, int(round(ratio)) if nested else 1, threads=threads)
    area = cells * cell**2
    if n_superpoints is not None:
        return area, n_superpoints
    if not nested:
        return area, default_n_superpoints(local_xyz, resolution, threads=threads)
    return area, max(1, parents)


# ------------------------------------------------------------------ stages


@dataclass
class _Voxels:
    """What the voxelize stage hands on (arrays are dropped as soon as no stage needs them)."""

    local: Optional[np.ndarray]  # (M, 3) float32 centroids relative to origin
    means: Optional[np.ndarray]  # (M, 3) float64 centroids, input frame
    counts: Optional[np.ndarray]  # (M,) int64
    inverse: np.ndarray  # (N,) voxel of every point
    features: Optional[np.ndarray]  # (M, C) voxel means of the point features
    origin: np.ndarray
    n_voxels: int


def _voxelize_stage(xyz: np.ndarray, feats: np.ndarray | None, voxel_size: float, compact: bool, threads: int) -> _Voxels:
    grid = ops.voxelize(xyz, voxel_size, threads=threads)
    m = grid.n_voxels
    origin = np.asarray(grid.origin, dtype=np.float64).copy()
    vfeat = ops.voxel_mean(feats, grid, threads=threads) if feats is not None and len(xyz) else None
    if vfeat is not None and vfeat.ndim == 1:
        vfeat = vfeat[:, None]
    local = np.empty((m, 3), dtype=np.float32)  # float64 difference rounded once, no temporary
    np.subtract(grid.means, origin, out=local, casting="same_kind")
    inverse = grid.inverse
    if compact and m < 2**31:
        inverse = inverse.astype(np.int32)  # only indexes the voxel labels at the end
    return _Voxels(local, grid.means, grid.counts, inverse, vfeat, origin, m)


def _graph_stage(local: np.ndarray, k: int, feature_k: int, learned: bool, threads: int) -> tuple[np.ndarray, np.ndarray]:
    """One k-NN query: the descriptor neighbourhoods and the symmetric adjacency graph.

    Distances are not kept (they would hold N x k floats through the clustering); int32
    edges are read in place by the clustering.
    """
    m = len(local)
    kq = min(k if learned else max(k, feature_k), m - 1)
    neighbors, edges = ops.knn_graph(local, kq, min(k, kq), threads=threads)
    if m < 2**31:
        edges = edges.astype(np.int32)
    return neighbors, edges


def _target_and_scale(
    local: np.ndarray, n_superpoints: int | None, regularization: float | None, resolution: float, cfg: SegmentConfig,
    threads: int,
) -> tuple[int | None, float]:
    """Cluster target (None with a regularization) and the spatial scale of the xyz columns."""
    if regularization is None:
        area, target = _area_and_default_count(local, resolution, n_superpoints, cfg, threads)
        return target, spatial_scale(area, target, cfg)
    return None, cfg.spatial_alpha * resolution


def spatial_scale(area: float, target: int, config: SegmentConfig | None = None) -> float:
    """Metres per unit of the xyz descriptor columns: ``spatial_alpha`` x the expected
    superpoint side ``sqrt(area / target)`` (area: :func:`surface_area`)."""
    return _check_config(config).spatial_alpha * math.sqrt(max(area, 1e-6) / target)


def _cluster_stage(
    edges: np.ndarray, desc: np.ndarray, weights: np.ndarray, target: int | None, regularization: float | None,
    voxel_size: float, cfg: SegmentConfig, threads: int,
) -> np.ndarray:
    m = len(desc)
    if target is not None and target > m:
        target = m  # one superpoint per voxel at most (segment() reports the count it returns)
    vlab = ops.cluster_superpoints(
        edges,
        desc,
        weights=weights,
        n_superpoints=target,
        regularization=regularization,
        size_exponent=cfg.size_exponent,
        boundary_weight=cfg.boundary_weight,
        coarsen=cfg.coarsen,
        threads=threads,
    )
    return np.asarray(vlab, dtype=np.int64)


def _details(labels, vlab, vox: _Voxels, edges, voxel_size, mode, stages, cfg) -> Segmentation:
    m = vox.n_voxels
    s = int(vlab.max()) + 1 if m else 0
    vc = vox.counts.astype(np.float64)
    sizes = np.bincount(vlab, weights=vc, minlength=s).astype(np.int64) if m else np.zeros(0, dtype=np.int64)
    if m:
        # centroid from the voxel sums (means * counts), relative to origin for precision
        rel = vox.means - vox.origin
        cen = np.stack([np.bincount(vlab, weights=rel[:, c] * vc, minlength=s) for c in range(3)], axis=1)
        centroids = cen / np.maximum(sizes, 1)[:, None] + vox.origin
    else:
        centroids = np.zeros((0, 3), dtype=np.float64)
    return Segmentation(
        labels=labels,
        centroids=centroids,
        sizes=sizes,
        n_superpoints=s,
        voxel_labels=vlab,
        voxel_inverse=vox.inverse,
        voxel_centroids=vox.means,
        voxel_counts=vox.counts,
        edges=edges.astype(np.int64, copy=False),
        voxel_size=voxel_size,
        origin=vox.origin,
        mode=mode,
        timings=stages.timings,
        cpu_timings=stages.cpu_timings,
        config=cfg,
    )


# ------------------------------------------------------------------ descriptors without clustering


@dataclass
class VoxelDescriptors:
    """The voxel graph and per-voxel descriptors :func:`segment` clusters (see
    :func:`voxel_descriptors`).

    ``xyz_columns`` hold ``(centroid - origin) * xyz_weight / spatial_scale``;
    ``feature_columns`` hold ``feature_weight * (f - median) / spread / sqrt(C)`` of the voxel
    feature means ``features`` (the robust standardisation of the cloud given). A caller
    that combines several clouds (tiles) replaces both with values in one common frame:
    they are affine in the voxel centroids and feature means.
    """

    inverse: np.ndarray  # (N,) voxel of every point
    means: np.ndarray  # (M, 3) float64 voxel centroids, input frame
    counts: np.ndarray  # (M,) int64 points per voxel
    edges: np.ndarray  # (E, 2) int64 voxel k-NN graph, unique i < j
    descriptors: np.ndarray  # (M, D) float32
    features: np.ndarray | None  # (M, C) float64 voxel means of the point features
    xyz_columns: slice | None
    xyz_weight: float
    feature_columns: slice | None
    feature_weight: float


def voxel_descriptors(
    xyz: np.ndarray,
    features: np.ndarray | None,
    *,
    voxel_size: float,
    model: Any = None,
    k: int | None = None,
    spatial_scale: float = 1.0,
    config: SegmentConfig | None = None,
    threads: int = 0,
) -> VoxelDescriptors:
    """Voxelize, k-NN graph and descriptors exactly as :func:`segment` does before it
    clusters, for callers that cluster elsewhere (the global levels of a tiled run).

    ``xyz``: (N, 3) coordinates; ``features``: (N, C) or None; ``model``: as for
    :func:`segment` (resolved here; "default" falls back to geometric mode with a warning);
    ``spatial_scale``: metres per unit of the xyz columns.
    """
    cfg = _check_config(config)
    pts, _ = _split_points(xyz)
    feats = _as_features(features, len(pts))
    voxel_size = check_positive(voxel_size, "voxel_size")
    threads = check_threads(threads)
    k = cfg.k if k is None else k
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
        raise InputError(f"k: expected a positive integer, got {k!r}")
    net = resolve_model(_check_model(model), caller="overseg.voxel_descriptors")
    hybrid = net is not None and _is_hybrid(net)
    vox = _voxelize_stage(pts, feats, voxel_size, False, threads)
    m = vox.n_voxels
    xyz_cols, xyz_w = _xyz_columns(net, cfg)
    n_feats = 0 if vox.features is None or net is not None and not hybrid else vox.features.shape[1]
    col = _descriptor_offsets(cfg, n_feats)
    feat_cols = slice(int(col[4]), int(col[5])) if col[5] > col[4] else None
    if m <= 1:
        if net is None or hybrid:  # one voxel, no graph: only the width of the descriptors matters
            d = int(col[-1]) + (int(net.out_dim) if hybrid else 0)
        else:
            d = _embed_dim(net) + (3 if xyz_cols is not None else 0)
        return VoxelDescriptors(vox.inverse.astype(np.int64), vox.means, vox.counts, np.zeros((0, 2), np.int64),
                                np.zeros((m, d), np.float32), vox.features, xyz_cols, xyz_w, feat_cols,
                                float(cfg.weights.features))  # fmt: skip
    stages = _Stages(["voxelize"], False)
    desc = None
    if net is not None and not hybrid:
        desc = _embed(net, vox.means, vox.features, threads, False, extra_cols=3 if cfg.model_xyz_weight else 0)
    neighbors, edges = _graph_stage(vox.local, k, cfg.feature_k, desc is not None, threads)
    desc = _finish_descriptors(net, hybrid, vox, neighbors, desc, spatial_scale, voxel_size, cfg, threads, stages)
    return VoxelDescriptors(vox.inverse.astype(np.int64), vox.means, vox.counts, edges.astype(np.int64), desc,
                            vox.features, xyz_cols, xyz_w, feat_cols, float(cfg.weights.features))  # fmt: skip


def _finish_descriptors(net, hybrid: bool, vox: _Voxels, neighbors, desc, scale: float, voxel_size: float,
                        cfg: SegmentConfig, threads: int, stages: _Stages) -> np.ndarray:
    """The per-voxel descriptors once the k-NN table exists: the hybrid encoder's (geometric
    columns + embedding), geometric mode's, or a learned embedding ``desc`` (from
    :func:`_embed`) with its xyz / scale columns filled in for compactness."""
    if hybrid:
        return _hybrid_descriptors(net, vox, neighbors, scale, voxel_size, cfg, threads, stages)
    if desc is None:
        return geometric_descriptors(vox.local, neighbors, vox.features, spatial_scale=scale, origin=vox.origin,
                                     config=cfg, threads=threads)  # fmt: skip
    if cfg.model_xyz_weight:
        np.multiply(vox.local, np.float32(cfg.model_xyz_weight / scale), out=desc[:, -3:])
    return desc


def _embed_dim(net: Any) -> int:
    d = getattr(net, "out_dim", None)
    return int(d) if isinstance(d, numbers.Integral) and d > 0 else 0


# ------------------------------------------------------------------ segment


def segment(
    points: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    voxel_size: float | None = None,
    model: Any = DEFAULT_MODEL,
    features: Any = None,
    threads: int = 0,
    progress: bool = False,
    return_details: bool = False,
    k: int | None = None,
    resolution: float | None = None,
    regularization: float | Sequence[float] | None = None,
    config: SegmentConfig | None = None,
) -> np.ndarray | list[np.ndarray] | Segmentation | Hierarchy:
    """Partition a point cloud into spatially connected superpoints.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array or tensor, float32/float64, or a PointCloud
        Coordinates at any scale (UTM is fine); extra columns are used as features.
    n_superpoints : int or sequence of ints, optional
        Target number of superpoints; the result is within +-10 %. By default the number of
        occupied ``resolution``-metre cubes (about one superpoint per 2 m x 2 m of surface).
        A strictly decreasing list (finest first, e.g. ``[20000, 4000, 1000]``) gives nested
        levels from one clustering pass (:mod:`overseg.hierarchy`): level ``l + 1`` is a
        union of level-``l`` superpoints, every superpoint is connected, every count is hit
        unless the voxel graph has more connected components. An unsorted list is refused
        (InputError), not reordered.
    voxel_size : float, optional
        Edge of the voxels the graph is built on (metres). Points in one voxel share an id.
        None (default): :func:`choose_voxel_size` -- chosen from the point density in
        geometric mode, the encoder's grid with a learned model.
    model : None (the default), "default", path or module
        None/"none": geometric descriptors (the default: on held-back scans the bundled
        encoder does not beat them, see the model card); "default": the bundled learned
        encoder (falls back to geometric descriptors with a RuntimeWarning when
        unavailable); a checkpoint path or an ``nn.Module``: that encoder.
    features : (N,) or (N, C) array, optional
        Per-point attributes (intensity, rgb, ...); standardised per column.
    threads : int
        Worker threads for the kernels, 0 = all cores.
    progress : bool
        Show a tqdm bar over the stages.
    return_details : bool
        Return a :class:`Segmentation` instead of the id array (with several levels a
        :class:`overseg.hierarchy.Hierarchy`: per level labels, centroids, sizes, parents).
    k : int, optional
        Neighbours per voxel in the adjacency graph (default ``config.k``).
    resolution : float, optional
        Metres per superpoint side for the default count (default ``config.resolution``;
        ignored when ``n_superpoints`` or ``regularization`` is given).
    regularization : float or sequence of floats, optional
        Fixed clustering regularisation instead of a target count (locality-preserving:
        used by :mod:`overseg.tiles` so that tiles agree with an untiled run). A strictly
        increasing list gives nested levels, as a list of counts does.
    config : SegmentConfig, optional
        Every other knob (:mod:`overseg.config`); default :data:`overseg.config.DEFAULT_CONFIG`.

    Returns
    -------
    (N,) int64 ids 0..S-1, or a :class:`Segmentation`; with several levels a list of
    (N,) int64 arrays (finest first) or a :class:`overseg.hierarchy.Hierarchy`.

    Raises
    ------
    InputError
        Wrong shape/dtype, NaN or inf coordinates, bad parameters.
    """
    cfg = _check_config(config)
    xyz, extra = _split_points(points)
    n = len(xyz)
    feats = _as_features(features, n)
    if extra is not None:
        feats = extra if feats is None else np.concatenate([extra, feats], axis=1)
    if voxel_size is not None:
        voxel_size = check_positive(voxel_size, "voxel_size")
    threads = check_threads(threads)
    resolution = cfg.resolution if resolution is None else check_positive(resolution, "resolution")
    k = cfg.k if k is None else k
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
        raise InputError(f"k: expected a positive integer, got {k!r}")
    level_counts = level_regs = None
    if _is_level_list(n_superpoints):
        level_counts = check_counts(n_superpoints, "n_superpoints")
        n_superpoints = level_counts[0]
    if _is_level_list(regularization):
        level_regs = check_regularizations(regularization, "regularization")
        regularization = level_regs[0]
        if not regularization > 0:
            raise InputError(f"regularization: expected positive values, got {level_regs!r}")
    if (level_counts is not None or level_regs is not None) and (n_superpoints is not None) == (regularization is not None):
        raise InputError("n_superpoints/regularization: give the levels as a list in one of them and leave the other out")
    n_superpoints = _check_count(n_superpoints, "n_superpoints")
    if regularization is not None:
        regularization = check_positive(regularization, "regularization")
    model = _check_model(model)
    if n_superpoints is not None and regularization is not None:
        warn_result_count(result_count_note(n_superpoints, 0, n_points=n, regularization=regularization))

    multi = level_counts is not None or level_regs is not None
    load = ["load model"] if model is not None else []
    names = (
        load + ["voxelize"] + (["embed"] if model is not None else []) + ["knn", "descriptors", "cluster"]
        + (["levels"] if multi else []) + ["propagate"]
    )  # fmt: skip
    stages = _Stages(names, progress and n > 0)
    # the encoder loads first (its own stage): its grid is the default voxel, and a
    # default model that cannot load falls back to geometric mode before any work
    net = resolve_model(model) if model is not None else None
    if model is not None:
        stages.done("load model")
    mode = "geometric" if net is None else "model"
    # the hybrid encoder works on geometric mode's grid and neighbourhoods (embedded after them)
    hybrid = net is not None and _is_hybrid(net)
    if hybrid:
        names = load + ["voxelize", "knn", "descriptors", "embed", "cluster"] + (["levels"] if multi else []) + ["propagate"]
        stages.reorder(names)
    if voxel_size is None:
        voxel_size = _net_voxel_size(net, cfg) if net is not None and not hybrid else _auto_voxel_size(xyz, cfg)

    vox = _voxelize_stage(xyz, feats, voxel_size, not return_details, threads)
    m = vox.n_voxels
    stages.done("voxelize")

    if m <= 1:
        vlab = np.zeros(m, dtype=np.int64)
        n_lv = len(level_counts or level_regs or [0])
        vlabs, parents = [vlab] * n_lv, [np.zeros(m, dtype=np.int64)] * (n_lv - 1)
        edges = np.zeros((0, 2), dtype=np.int64)
        for s in names[names.index("voxelize") + 1 : -1]:
            stages.done(s)
    else:
        desc = None
        if net is not None and not hybrid:
            desc = _embed(net, vox.means, vox.features, threads, progress, extra_cols=3 if cfg.model_xyz_weight else 0)
        if model is not None and not hybrid:
            stages.done("embed")
        if not return_details:
            vox.means = None  # float64 voxel means: only the details need them from here on

        neighbors, edges = _graph_stage(vox.local, k, cfg.feature_k, desc is not None, threads)
        stages.done("knn")

        target, scale = _target_and_scale(vox.local, n_superpoints, regularization, resolution, cfg, threads)
        desc = _finish_descriptors(net, hybrid, vox, neighbors, desc, scale, voxel_size, cfg, threads, stages)
        del neighbors
        weights = vox.counts.astype(np.float64)
        if not return_details:
            vox.local = vox.counts = None  # not needed by the clustering
        vox.features = None
        if not hybrid:
            stages.done("descriptors")

        vlab = _cluster_stage(edges, desc, weights, target, regularization, voxel_size, cfg, threads)
        stages.done("cluster")
        if multi:
            # the coarser levels continue the greedy on the contracted graph of the finest
            xyz_cols = _xyz_columns(net, cfg)[0]
            counts = None if level_counts is None else [target] + level_counts[1:]
            vlabs, parents = nest_voxels(edges, desc, weights, vlab, counts, level_regs, xyz_columns=xyz_cols,
                                         size_exponent=cfg.size_exponent, boundary_weight=cfg.boundary_weight,
                                         threads=threads)  # fmt: skip
            stages.done("levels")
        del desc, weights

    if multi:
        labels_per_level = [v[vox.inverse] if n else np.zeros(0, dtype=np.int64) for v in vlabs]
        stages.done("propagate")
        stages.close()
        if not return_details:
            return labels_per_level
        edges = edges.astype(np.int64, copy=False)  # one copy shared by the levels
        segs = [_details(lab, v, vox, edges, voxel_size, mode, stages, cfg) for lab, v in zip(labels_per_level, vlabs)]
        n_lv = len(vlabs)
        return Hierarchy.from_segmentations(segs, parents, level_counts or [None] * n_lv, level_regs or [None] * n_lv)
    labels = vlab[vox.inverse] if n else np.zeros(0, dtype=np.int64)
    stages.done("propagate")
    stages.close()
    if regularization is None:
        got = int(vlab.max()) + 1 if len(vlab) else 0
        warn_result_count(result_count_note(n_superpoints, got, n_points=n, n_voxels=len(vlab), voxel_size=voxel_size))
    if not return_details:
        return labels
    return _details(labels, vlab, vox, edges, voxel_size, mode, stages, cfg)
