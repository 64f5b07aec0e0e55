"""Raw points to superpoints: :func:`segment`.

Pipeline (every stage is a native kernel from :mod:`overseg.ops`):

1. ``voxelize`` the points and average coordinates and features per voxel. The voxel edge
   defaults to :func:`choose_voxel_size`: 0.1 to 0.3 m from the point density in geometric
   mode (0.3 m for airborne scans, whose ~0.2 m point spacing makes finer voxels copies of
   the points), the encoder's own grid with a learned model (0.2 m). Coordinates are
   recentred on a float64 origin first, so UTM/Lambert coordinates in float32 or float64
   keep millimetre precision.
2. ``knn`` over voxel centroids: one exact k-NN query gives both the neighbourhoods for the
   per-voxel descriptors and the voxel adjacency graph.
3. Per-voxel descriptors. ``model=None`` (geometric mode): surface normal, linearity,
   planarity, scattering, verticality (``geometric_features``), height above a local ground
   estimate, elevation, plus the per-point ``features`` (intensity, colour), each scaled to a
   comparable range. ``model="default"`` or a path: the learned encoder of
   :mod:`overseg.model` embeds every voxel; when the encoder or its bundled weights are not
   available, a warning names the fallback and the geometric descriptors are used.
4. ``cluster_superpoints`` on the voxel graph with the voxel point counts as weights: every
   superpoint is connected in the voxel graph and the count is within +-10 % of the target.
5. Voxel ids are propagated back to every input point (the voxel inverse): no point is lost.

Measured (geometric mode, 1050 superpoints per file, the 11 labeled ALS files of
../shared/data, 0.05 m evaluation sampling, k=20, tolerance 1, micro-averaged, 2026-12-13
with the current defaults: automatic voxel size (0.3 m on these files), FEATURE_K=12,
coarsen=1.5): OOA 98.11, BR 97.63, BP 13.62; at 4000 superpoints 98.79 / 99.89 / 13.01.
Earlier default (0.1 m voxels, k=16, coarsen=2): 98.13 / 97.61 / 12.78 (regular grid 86.16/94.14/13.09,
VCCS 94.22/85.57/13.11, SPG 97.73/81.66/21.86). ``BOUNDARY_WEIGHT`` trades BR for BP (an
earlier tuning run: 0.003 -> BR 92.0 / BP 17.3, 0.01 -> BR 84.5 / BP 19.9).

Default resolution: without ``n_superpoints`` the target count is the number of occupied
``resolution``-metre cubes (``resolution=2.0``: about one superpoint per 2 m x 2 m of scanned
surface, independent of point density; ~1000 superpoints for a 50 m x 50 m urban ALS tile).
"""

from __future__ import annotations

import math
import numbers
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import ops
from ._validate import (
    as_array,
    as_float_matrix,
    check_positive,
    check_threads,
    describe,
    result_count_note,
    warn_result_count,
)
from .errors import InputError

__all__ = [
    "segment",
    "Segmentation",
    "choose_voxel_size",
    "DEFAULT_VOXEL_SIZE",
    "DEFAULT_RESOLUTION",
    "geometric_descriptors",
]

#: voxel edge for an encoder that does not state its grid (the finest automatic size too)
DEFAULT_VOXEL_SIZE = 0.1
#: voxel_size=None (geometric mode): the largest of these edges (m) whose point-weighted
#: occupancy (points sharing an average point's voxel, itself included) is at most
#: AUTO_OCCUPANCY. A voxel far below the point spacing only copies the points (ALS at
#: 25 pts/m2 has ~1.05 points per 0.1 m voxel), so the graph shrinks where the data is
#: sparse and keeps 0.1 m detail where it is dense. On the 11 ALS files at 1050 superpoints:
#: 0.1 m -> OOA 98.13 / BR 97.61 / BP 12.78, 0.3 m -> 98.05 / 97.68 / 13.67, 0.4 m ->
#: 98.06 / 97.36 / 14.01 (occupancy ~3 there); at 4000 superpoints 0.3 m beats 0.1 m on all three.
AUTO_VOXEL_SIZES = (0.1, 0.12, 0.15, 0.2, 0.25, 0.3)
AUTO_OCCUPANCY = 3.0
#: points sampled to estimate the occupancy (unbiased estimator, fixed seed)
AUTO_SAMPLE = 1 << 17
DEFAULT_RESOLUTION = 2.0
#: neighbours per voxel in the adjacency graph handed to the clustering
DEFAULT_K = 8
#: neighbours per voxel for the covariance (normals, eigen-features); 12 and 16 score the same
#: on the ALS files (OOA/BR/BP 98.11/97.69/13.64 vs 98.05/97.68/13.67 at 1050 superpoints,
#: 98.79/99.89/13.01 vs 98.78/99.94/13.02 at 4000) and 12 is ~15 % cheaper in kNN + features
FEATURE_K = 12
#: cell (m) and window (cells) of the local ground estimate used for "height above ground"
GROUND_CELL = 1.0
GROUND_WINDOW = 25

# Geometric descriptor recipe (tuned on the ALS tiles of ../shared/data at ~1050
# superpoints; see the module docstring). Each group is multiplied by its weight.
WEIGHTS = {
    "xyz": 1.0,  # coordinates / spatial scale (compactness)
    "eigen": 1.0,  # linearity, planarity, scattering, verticality in [0, 1]
    "normal": 0.0,  # |normal| components
    "height": 2.0,  # log1p(height above local ground / HEIGHT_SCALE)
    "features": 0.5,  # robust-standardised per-point attributes (intensity, colour)
}
HEIGHT_SCALE = 4.0
#: weight of the xyz / spatial_scale columns appended to learned embeddings (model mode)
MODEL_XYZ_WEIGHT = 1.0
#: spatial scale of the xyz features = SPATIAL_ALPHA x the expected superpoint side
SPATIAL_ALPHA = 30.0
#: cell (m) used to estimate the scanned surface area (occupied cells x cell^2)
AREA_CELL = 0.5
#: cluster_superpoints knobs (size_exponent 0 keeps the merge keys local, which tiling relies on)
SIZE_EXPONENT = 0.0
BOUNDARY_WEIGHT = 0.0
#: parallel coarsening rounds down to COARSEN x target regions before the exact greedy
#: (9.2M-voxel graph at coarsen=2: 17.7 s instead of 100.8 s CPU, Ward energy +0.8 %; same
#: OOA/BR/BP on the ALS tiles within 0.2 points; 1.5 moves less work into the serial greedy,
#: same scores: 98.05/97.76/13.71 at 1050 superpoints); None = exact greedy from the first merge
COARSEN = 1.5
#: rounds of neighbourhood averaging of the eigen-features / |normal| (denoises them)
SMOOTHING = 1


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
        Wall-clock seconds per stage (voxelize, embed (model mode), knn, descriptors, cluster,
        propagate, total).
    cpu_timings : dict[str, float]
        Process CPU seconds (all threads) per stage, same keys: robust on a loaded machine.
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

    def close(self) -> dict:
        self.timings["total"] = time.perf_counter() - self._t0
        self.cpu_timings["total"] = time.process_time() - self._c0
        if self._bar is not None:
            self._bar.close()
        return self.timings


def _robust_scale(x: np.ndarray) -> np.ndarray:
    """Standardise columns by their median and a robust spread (IQR/1.35, falling back to std)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if len(x) == 0:
        return x.astype(np.float32)
    med = np.median(x, axis=0)
    q75, q25 = np.percentile(x, [75, 25], axis=0)
    spread = (q75 - q25) / 1.349
    std = x.std(axis=0)
    spread = np.where(spread > 1e-9, spread, np.where(std > 1e-9, std, 1.0))
    return ((x - med) / spread).astype(np.float32)


def _height_above_ground(local_xyz: np.ndarray, threads: int) -> np.ndarray:
    """z minus a local ground estimate: the lowest point within GROUND_WINDOW/2 cells (min filter)."""
    from scipy.ndimage import minimum_filter

    if len(local_xyz) == 0:
        return np.zeros(0, dtype=np.float32)
    r = ops.rasterize_bev(local_xyz, GROUND_CELL, threads=threads)
    ch = list(r.channels)
    img = r.image
    min_z = img[..., ch.index("min_z")].astype(np.float64)
    count = img[..., ch.index("count")]
    min_z = np.where(count > 0, min_z, np.inf)
    ground = minimum_filter(min_z, size=GROUND_WINDOW, mode="nearest")
    finite = np.isfinite(ground)
    if not finite.all():
        ground = np.where(finite, ground, float(local_xyz[:, 2].min()))
    pix = r.pixel_index
    g = ground.reshape(-1)[np.where(pix >= 0, pix, 0)]
    return np.maximum(local_xyz[:, 2] - g, 0.0).astype(np.float32)


def geometric_descriptors(
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    features: np.ndarray | None = None,
    *,
    spatial_scale: float,
    threads: int = 0,
) -> np.ndarray:
    """Per-voxel geometric descriptors used by ``segment(model=None)``.

    Columns (each group times its ``WEIGHTS`` entry; groups of weight 0 are left out):
    ``xyz / spatial_scale`` (compactness), linearity, planarity, scattering, verticality
    (``ops.geometric_features`` over the k-NN neighbourhood), |normal|, log-compressed height
    above a local ground estimate, and robust-standardised ``features`` columns (the feature
    group has unit total variance whatever the number of columns).

    Parameters
    ----------
    local_xyz : (M, 3) float32 recentred voxel centroids
    neighbors : (M, k) int32 or int64 k-NN indices (-1 padded, self excluded)
    features : (M, C) per-voxel attributes or None
    spatial_scale : float
        Metres per unit of the coordinate features.
    """
    # each group is written into its columns of one preallocated float32 array (no concat)
    m = len(local_xyz)
    use_feat = features is not None and features.shape[1] and WEIGHTS["features"]
    widths = [
        3 if WEIGHTS["xyz"] else 0,
        4 if WEIGHTS["eigen"] else 0,
        3 if WEIGHTS["normal"] else 0,
        1 if WEIGHTS["height"] else 0,
        features.shape[1] if use_feat else 0,
    ]
    out = np.empty((m, sum(widths)), dtype=np.float32)
    col = np.cumsum([0] + widths)
    if WEIGHTS["xyz"]:
        np.multiply(local_xyz, np.float32(WEIGHTS["xyz"] / spatial_scale), out=out[:, col[0] : col[1]])
    if WEIGHTS["eigen"] or WEIGHTS["normal"]:
        gf = ops.geometric_features(local_xyz, neighbors, threads=threads)
        if WEIGHTS["eigen"]:
            eig = ops.smooth_rows(gf.as_array(), neighbors, SMOOTHING, threads=threads)
            np.multiply(eig, np.float32(WEIGHTS["eigen"]), out=out[:, col[1] : col[2]])
            del eig
        if WEIGHTS["normal"]:
            normals = np.abs(np.asarray(gf.normals, dtype=np.float32))
            normals = ops.smooth_rows(normals, neighbors, SMOOTHING, threads=threads)
            np.multiply(normals, np.float32(WEIGHTS["normal"]), out=out[:, col[2] : col[3]])
        del gf
    if WEIGHTS["height"]:
        h = _height_above_ground(local_xyz, threads)
        out[:, col[3]] = WEIGHTS["height"] * np.log1p(h / np.float32(HEIGHT_SCALE))
    if use_feat:
        out[:, col[4] : col[5]] = WEIGHTS["features"] * _robust_scale(features) / math.sqrt(features.shape[1])
    return out


def surface_area(local_xyz: np.ndarray, *, threads: int = 0) -> float:
    """Scanned surface area estimate (m^2): occupied AREA_CELL cubes x AREA_CELL^2."""
    if len(local_xyz) == 0:
        return 0.0
    return ops.occupied_cells(local_xyz, AREA_CELL, threads=threads)[0] * AREA_CELL**2


def _area_and_default_count(
    local_xyz: np.ndarray, resolution: float, n_superpoints: int | None, threads: int
) -> tuple[float, int]:
    """surface_area() and (n_superpoints or default_n_superpoints()) from one pass over the points.

    When ``resolution`` is a whole multiple of AREA_CELL the AREA_CELL cubes nest in the
    resolution cubes (both grids are aligned on multiples of their size), so one
    ``occupied_cells`` sort counts both.
    """
    ratio = resolution / AREA_CELL
    nested = abs(ratio - round(ratio)) <= 1e-9 and round(ratio) >= 1
    cells, parents = ops.occupied_cells(local_xyz, AREA_CELL, int(round(ratio)) if nested else 1, threads=threads)
    area = cells * AREA_CELL**2
    if n_superpoints is not None:
        return area, n_superpoints
    if not nested:
        return area, default_n_superpoints(local_xyz, resolution, threads=threads)
    return area, max(1, parents)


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


def _load_net(model: Any) -> Any:
    """The encoder of ``model``, or None (with a warning) when the default model is unavailable."""
    try:
        from . import model as model_mod  # imports torch

        return model_mod.load_model(model)
    except (ImportError, FileNotFoundError, AttributeError) as exc:
        if not (isinstance(model, str) and model == "default"):
            raise InputError(f"model: could not load {model!r}: {exc}") from None
        warnings.warn(
            f"overseg.segment: the default learned model is not available ({type(exc).__name__}: {exc}); "
            "falling back to geometric descriptors (model=None)",
            RuntimeWarning,
            stacklevel=3,
        )
        return None


def _embed(
    net: Any, voxel_xyz: np.ndarray, feats: np.ndarray | None, threads: int, progress: bool, extra_cols: int = 0
) -> np.ndarray:
    """Learned per-voxel embeddings of a loaded encoder.

    The result has ``extra_cols`` more (uninitialised) columns for the caller to fill: the
    encoder writes straight into the left block, so no (M, d) copy is made for the
    concatenation (1.2 GB at 10M voxels).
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


def _net_voxel_size(net: Any) -> float:
    v = getattr(net, "voxel_size", None)
    return float(v) if isinstance(v, numbers.Real) and v > 0 else DEFAULT_VOXEL_SIZE


def default_n_superpoints(voxel_xyz: np.ndarray, resolution: float = DEFAULT_RESOLUTION, *, threads: int = 0) -> int:
    """Target count used when ``n_superpoints`` is not given: occupied ``resolution``-m cubes."""
    if len(voxel_xyz) == 0:
        return 0
    return max(1, ops.occupied_cells(voxel_xyz, resolution, threads=threads)[0])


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


def choose_voxel_size(points: Any, *, model: Any = None) -> float:
    """Voxel edge (m) that ``segment(points, voxel_size=None)`` uses.

    Geometric mode (``model=None``): the largest of :data:`AUTO_VOXEL_SIZES` (0.1 ... 0.3 m)
    whose point-weighted occupancy is at most :data:`AUTO_OCCUPANCY` (3 points share the
    voxel of an average point; the smallest size when none is), estimated on a fixed-seed
    sample of :data:`AUTO_SAMPLE` points. Airborne scans (10-40 pts/m2) get 0.3 m, dense mobile or indoor scans 0.1 m.
    With a learned model: the model's own grid (``model.voxel_size``: 0.2 m for the bundled
    encoder, so every graph node is one encoder voxel); geometric mode's choice when the
    default model is not available (the fallback of :func:`segment`).
    """
    model = _check_model(model)
    if model is not None:
        net = _load_net(model)
        if net is not None:
            return _net_voxel_size(net)
    return _auto_voxel_size(_split_points(points)[0])


def _auto_voxel_size(xyz: np.ndarray) -> float:
    """choose_voxel_size of geometric mode on validated (N, 3) coordinates."""
    n = len(xyz)
    if n == 0:
        return AUTO_VOXEL_SIZES[-1]
    if n > AUTO_SAMPLE:
        # sorted, duplicate-free indices: a Bernoulli-like sample read in memory order
        # (np.sort + run starts: np.unique without counts is ~30x slower in numpy 2.4)
        idx = np.sort(np.random.default_rng(0).integers(0, n, AUTO_SAMPLE))
        idx = idx[np.r_[True, idx[1:] != idx[:-1]]]
        sample = xyz[idx].astype(np.float64)
    else:
        sample = xyz.astype(np.float64)
    sample -= sample.min(axis=0)
    p = len(sample) / n
    for size in sorted(AUTO_VOXEL_SIZES, reverse=True)[:-1]:  # sparse scans stop at the first
        if _sample_occupancy(sample, p, size) <= AUTO_OCCUPANCY:
            return size
    return min(AUTO_VOXEL_SIZES)


def segment(
    points: Any,
    n_superpoints: int | None = None,
    *,
    voxel_size: float | None = None,
    model: Any = "default",
    features: Any = None,
    threads: int = 0,
    progress: bool = False,
    return_details: bool = False,
    k: int = DEFAULT_K,
    resolution: float = DEFAULT_RESOLUTION,
    regularization: float | None = None,
) -> np.ndarray | Segmentation:
    """Partition a point cloud into spatially connected superpoints.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array or tensor, float32/float64, or a PointCloud
        Coordinates at any scale (UTM is fine); extra columns are used as features.
    n_superpoints : int, optional
        Target number of superpoints; the result is within +-10 %. By default the number of
        occupied ``resolution``-metre cubes (about one superpoint per 2 m x 2 m of surface).
    voxel_size : float, optional
        Edge of the voxels the graph is built on (metres). Points in one voxel share an id.
        None (default): :func:`choose_voxel_size` - 0.1 to 0.3 m from the point density in
        geometric mode (0.3 m for airborne scans), the encoder's grid with a learned model
        (0.2 m for the bundled one).
    model : "default", None, path or module
        "default": the bundled learned encoder (falls back to geometric descriptors with a
        RuntimeWarning when unavailable); None/"none": geometric descriptors; a checkpoint
        path or an ``nn.Module``: that encoder.
    features : (N,) or (N, C) array, optional
        Per-point attributes (intensity, rgb, ...); standardised per column.
    threads : int
        Worker threads for the kernels, 0 = all cores.
    progress : bool
        Show a tqdm bar over the stages.
    return_details : bool
        Return a :class:`Segmentation` instead of the id array.
    k : int
        Neighbours per voxel in the adjacency graph.
    resolution : float
        Metres per superpoint side for the default count (ignored when ``n_superpoints`` or
        ``regularization`` is given).
    regularization : float, optional
        Fixed clustering regularisation instead of a target count (locality-preserving:
        used by :mod:`overseg.tiles` so that tiles agree with an untiled run).

    Returns
    -------
    (N,) int64 ids 0..S-1, or a :class:`Segmentation`.

    Raises
    ------
    InputError
        Wrong shape/dtype, NaN or inf coordinates, bad parameters.
    """
    xyz, extra = _split_points(points)
    n = len(xyz)
    feats = _as_features(features, n)
    if extra is not None:
        feats = extra if feats is None else np.concatenate([extra, feats], axis=1)
    if voxel_size is not None:
        voxel_size = check_positive(voxel_size, "voxel_size")
    threads = check_threads(threads)
    resolution = check_positive(resolution, "resolution")
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
        raise InputError(f"k: expected a positive integer, got {k!r}")
    if n_superpoints is not None:
        if isinstance(n_superpoints, bool) or not isinstance(n_superpoints, numbers.Integral) or n_superpoints < 1:
            raise InputError(f"n_superpoints: expected a positive integer or None, got {n_superpoints!r}")
        n_superpoints = int(n_superpoints)
    if regularization is not None:
        regularization = check_positive(regularization, "regularization")
    model = _check_model(model)
    if n_superpoints is not None and regularization is not None:
        warn_result_count(result_count_note(n_superpoints, 0, n_points=n, regularization=regularization))

    names = ["voxelize"] + (["embed"] if model is not None else []) + ["knn", "descriptors", "cluster", "propagate"]
    stages = _Stages(names, progress and n > 0)
    # the encoder is loaded first (timed with the voxelize stage): its grid is the default voxel,
    # and a default model that cannot load falls back to geometric mode before any work
    net = _load_net(model) if model is not None else None
    mode = "geometric" if net is None else "model"
    if voxel_size is None:
        voxel_size = _net_voxel_size(net) if net is not None else _auto_voxel_size(xyz)

    # 1. voxelize (float64 origin; voxel means come back in the input frame as float64)
    grid = ops.voxelize(xyz, voxel_size, threads=threads)
    m = grid.n_voxels
    origin = np.asarray(grid.origin, dtype=np.float64).copy()
    vfeat = ops.voxel_mean(feats, grid, threads=threads) if feats is not None and n else None
    if vfeat is not None and vfeat.ndim == 1:
        vfeat = vfeat[:, None]
    local = np.empty((m, 3), dtype=np.float32)  # float64 difference rounded once, no temporary
    np.subtract(grid.means, origin, out=local, casting="same_kind")
    # keep only what the later stages use (order/offsets/coords are ~30 bytes per point)
    inverse, counts, means = grid.inverse, grid.counts, grid.means
    del grid
    if not return_details and m < 2**31:
        inverse = inverse.astype(np.int32)  # only indexes the voxel labels at the end
    stages.done("voxelize")

    if m <= 1:
        vlab = np.zeros(m, dtype=np.int64)
        edges = np.zeros((0, 2), dtype=np.int64)
        for s in names[1:-1]:
            stages.done(s)
    else:
        # learned embeddings first (geometric mode needs the wider feature neighbourhood in
        # the k-NN query below)
        desc = None
        if net is not None:
            desc = _embed(net, means, vfeat, threads, progress, extra_cols=3 if MODEL_XYZ_WEIGHT else 0)
        if model is not None:
            stages.done("embed")
        if not return_details:
            means = None  # float64 voxel means: only the details need them from here on

        # 2. one k-NN query: descriptor neighbourhoods and the adjacency graph (distances
        # are not kept: they would hold N x k floats through the clustering)
        kq = min(k if desc is not None else max(k, FEATURE_K), m - 1)
        neighbors, edges = ops.knn_graph(local, kq, min(k, kq), threads=threads)
        if m < 2**31:
            edges = edges.astype(np.int32)  # read in place by cluster_superpoints: half the memory
        stages.done("knn")

        # 3. descriptors
        target = None
        side = resolution
        if regularization is None:
            area, target = _area_and_default_count(local, resolution, n_superpoints, threads)
            side = math.sqrt(max(area, 1e-6) / target)
        scale = SPATIAL_ALPHA * side
        if desc is None:
            desc = geometric_descriptors(local, neighbors, vfeat, spatial_scale=scale, threads=threads)
        elif MODEL_XYZ_WEIGHT:
            # learned embeddings + xyz / s for compactness (the cluster kernel's recommendation)
            np.multiply(local, np.float32(MODEL_XYZ_WEIGHT / scale), out=desc[:, -3:])
        del neighbors
        weights = counts.astype(np.float64)
        if not return_details:
            local = counts = None  # not needed by the clustering: ~20 bytes per voxel less at peak
        stages.done("descriptors")

        # 4. cluster
        if target is not None and target > m:
            target = m  # one superpoint per voxel at most (reported by the count check below)
        vlab = ops.cluster_superpoints(
            edges,
            desc,
            weights=weights,
            n_superpoints=target,
            regularization=regularization,
            size_exponent=SIZE_EXPONENT,
            boundary_weight=BOUNDARY_WEIGHT,
            coarsen=COARSEN,
            threads=threads,
        )
        vlab = np.asarray(vlab, dtype=np.int64)
        stages.done("cluster")

    # 5. back to points
    labels = vlab[inverse] if n else np.zeros(0, dtype=np.int64)
    stages.done("propagate")
    timings = stages.close()
    if regularization is None:
        got = int(vlab.max()) + 1 if m else 0
        warn_result_count(result_count_note(n_superpoints, got, n_points=n, n_voxels=m, voxel_size=voxel_size))
    if not return_details:
        return labels
    s = int(vlab.max()) + 1 if m else 0
    vc = counts.astype(np.float64)
    sizes = np.bincount(vlab, weights=vc, minlength=s).astype(np.int64) if m else np.zeros(0, dtype=np.int64)
    if m:
        # centroid from the voxel sums (means * counts), relative to origin for precision
        rel = means - origin
        cen = np.stack([np.bincount(vlab, weights=rel[:, c] * vc, minlength=s) for c in range(3)], axis=1)
        centroids = cen / np.maximum(sizes, 1)[:, None] + origin
    else:
        centroids = np.zeros((0, 3), dtype=np.float64)
    return Segmentation(
        labels=labels,
        centroids=centroids,
        sizes=sizes,
        n_superpoints=s,
        voxel_labels=vlab,
        voxel_inverse=inverse,
        voxel_centroids=means,
        voxel_counts=counts,
        edges=edges.astype(np.int64, copy=False),
        voxel_size=voxel_size,
        origin=origin,
        mode=mode,
        timings=timings,
        cpu_timings=stages.cpu_timings,
    )
