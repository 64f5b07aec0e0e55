"""Validated wrappers of every native kernel.

This is the only module that imports :mod:`overseg._core`. Each function accepts numpy
arrays or torch tensors (moved to the CPU), checks shapes, dtypes, finiteness and index
ranges, and raises :class:`overseg.errors.InputError` with a message that names the
argument, what was expected and what was given. Results are numpy arrays or small
dataclasses of numpy arrays. Every function takes ``threads`` (0 = all cores) and gives
the same result for any thread count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from . import _core
from .errors import InputError
from .validation import (
    as_array,
    as_edges,
    as_float_matrix,
    as_index_array,
    as_points,
    check_positive,
    check_threads,
    describe,
)

__all__ = [
    "VoxelGrid",
    "voxelize",
    "occupied_cells",
    "voxel_mean",
    "voxel_majority",
    "hardware_threads",
]


def hardware_threads() -> int:
    """Number of threads ``threads=0`` resolves to."""
    return int(_core.hardware_threads())


def _call(fn, *args):
    """Run a kernel, turning its std::invalid_argument (ValueError) into InputError."""
    try:
        return fn(*args)
    except InputError:
        raise
    except (ValueError, IndexError) as exc:
        raise InputError(str(exc)) from None


# ---------------------------------------------------------------- voxel


@dataclass(frozen=True)
class VoxelGrid:
    """Result of :func:`voxelize`.

    Attributes
    ----------
    inverse : (N,) int64
        Voxel id of each input point, 0..M-1.
    coords : (M, 3) int32
        Integer voxel coordinates relative to ``origin``; voxel ``(i, j, k)`` covers
        ``origin + [i, i+1) * size`` and so on. Sorted lexicographically (x, y, z).
    counts : (M,) int64
        Points per voxel.
    means : (M, 3) float64
        Mean coordinate of each voxel's points, in the input frame.
    order : (N,) int64
        Point ids grouped by voxel: the points of voxel v are
        ``order[offsets[v]:offsets[v + 1]]`` (ascending point id within a voxel).
    offsets : (M + 1,) int64
        CSR offsets into ``order``.
    origin : (3,) float64
        Corner of voxel (0, 0, 0).
    size : float
        Edge length of a voxel.
    """

    inverse: np.ndarray
    coords: np.ndarray
    counts: np.ndarray
    means: np.ndarray
    order: np.ndarray
    offsets: np.ndarray
    origin: np.ndarray
    size: float

    @property
    def n_voxels(self) -> int:
        return int(len(self.counts))

    @property
    def n_points(self) -> int:
        return int(len(self.inverse))


def voxelize(xyz: Any, size: float, origin: Optional[Sequence[float]] = None, *, threads: int = 0) -> VoxelGrid:
    """Group points into cubic voxels.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
        Coordinates; any scale (UTM coordinates are handled in float64 internally).
    size : float
        Voxel edge length, > 0.
    origin : 3 floats, optional
        Corner of voxel (0, 0, 0). By default the grid-aligned floor of the minimum
        (a multiple of ``size``), so coordinates start at 0 and grids of different
        tiles line up.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    VoxelGrid
        Voxels in lexicographic order of their integer coordinates (as ``np.unique(...,
        axis=0)``), the point-to-voxel map and per-voxel counts and means.
    """
    pts = as_points(xyz, "xyz")
    size = check_positive(size, "size")
    threads = check_threads(threads)
    org = None
    if origin is not None:
        o = as_array(origin, "origin").astype(np.float64).reshape(-1)
        if o.shape != (3,) or not np.isfinite(o).all():
            raise InputError(f"origin: expected 3 finite values, got {describe(as_array(origin, 'origin'))}")
        org = [float(v) for v in o]
    fn = _core.voxelize_f32 if pts.dtype == np.float32 else _core.voxelize_f64
    inv, coords, counts, means, order, offsets, origin_out = _call(fn, pts, float(size), org, threads)
    return VoxelGrid(inv, coords, counts, means, order, offsets, origin_out, float(size))


def _check_grid(grid: Any) -> VoxelGrid:
    if not isinstance(grid, VoxelGrid):
        raise InputError(f"grid: expected a VoxelGrid from ops.voxelize, got {type(grid).__name__}")
    return grid


def occupied_cells(xyz: Any, size: float, factor: int = 1, *, threads: int = 0) -> tuple[int, int]:
    """Count the occupied cubes of edge ``size`` and of edge ``factor * size``.

    Cubes are aligned on multiples of their edge (cell ``floor(x / size)``, as
    :func:`voxelize` with its default origin, and parent ``floor(cell / factor)``), so the
    first count equals ``voxelize(xyz, size).n_voxels`` and, for an integer ``factor``, the
    second ``voxelize(xyz, factor * size).n_voxels`` up to floating-point rounding at cube
    faces. Keys only (one radix sort): about a third of the time of :func:`voxelize`.

    Returns
    -------
    (cells, parent_cells) : tuple of int
    """
    import numbers

    pts = as_points(xyz, "xyz")
    size = check_positive(size, "size")
    if isinstance(factor, bool) or not isinstance(factor, numbers.Integral) or not 1 <= int(factor) <= 2**20:
        raise InputError(f"factor: expected an integer in [1, 2^20], got {factor!r}")
    threads = check_threads(threads)
    fn = _core.occupied_cells_f32 if pts.dtype == np.float32 else _core.occupied_cells_f64
    cells, parents = _call(fn, pts, float(size), int(factor), threads)
    return int(cells), int(parents)


def voxel_mean(values: Any, grid: VoxelGrid, *, threads: int = 0) -> np.ndarray:
    """Average any per-point attribute over the voxels of ``grid``.

    Parameters
    ----------
    values : (N,) or (N, C) numeric array
        One row per point of the voxelized cloud.
    grid : VoxelGrid
    threads : int

    Returns
    -------
    (M,) or (M, C) float64
    """
    grid = _check_grid(grid)
    arr = as_array(values, "values")
    one_d = arr.ndim == 1
    arr2 = as_float_matrix(arr.reshape(len(arr), -1) if arr.ndim >= 1 else arr, "values")
    if len(arr2) != grid.n_points:
        raise InputError(f"values: expected one row per point ({grid.n_points}), got {len(arr2)}")
    threads = check_threads(threads)
    fn = _core.voxel_mean_f32 if arr2.dtype == np.float32 else _core.voxel_mean_f64
    out = _call(fn, arr2, grid.order, grid.offsets, threads)
    return out[:, 0] if one_d else out


def voxel_majority(labels: Any, grid: VoxelGrid, *, threads: int = 0) -> np.ndarray:
    """Most frequent non-negative label per voxel (-1 where a voxel has none; ties -> smallest).

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    grid : VoxelGrid

    Returns
    -------
    (M,) int64
    """
    grid = _check_grid(grid)
    lab = as_index_array(labels, "labels", length=grid.n_points)
    threads = check_threads(threads)
    return _call(_core.voxel_majority, lab, grid.order, grid.offsets, threads)


# ---------------------------------------------------------------- neighbors

__all__ += ["knn", "knn_query", "knn_edges", "knn_graph", "symmetric_edges"]


def _check_k(k: Any) -> int:
    import numbers

    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or int(k) <= 0:
        raise InputError(f"k: expected a positive integer, got {k!r}")
    return int(k)


def _check_radius(max_radius: Any) -> float:
    import numbers

    if isinstance(max_radius, bool) or not isinstance(max_radius, numbers.Real):
        raise InputError(f"max_radius: expected a number >= 0 (inf = no limit), got {max_radius!r}")
    r = float(max_radius)
    if not (r >= 0):
        raise InputError(f"max_radius: expected a number >= 0 (inf = no limit), got {max_radius!r}")
    return r


def _knn_origin(pts: np.ndarray) -> Optional[list]:
    """Frame the kNN kernels work in: float64 input is recentred (in float64) on the
    whole-metre centre of its bounding box; float32 input is used as is (differences of
    float32 values are exact in float64)."""
    if pts.dtype != np.float64 or len(pts) == 0:
        return None
    centre = np.floor((pts.min(axis=0) + pts.max(axis=0)) / 2.0)
    return [float(v) for v in centre]


_KNN_ALGORITHMS = {"auto": 0, "kdtree": 1, "grid": 2}


def _check_index_dtype(index_dtype: Any) -> bool:
    """True for int32 output, False for int64."""
    try:
        dt = np.dtype(index_dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.int64), np.dtype(np.int32)):
        raise InputError(f"index_dtype: expected numpy.int64 or numpy.int32, got {index_dtype!r}")
    return dt == np.dtype(np.int32)


def knn(
    xyz: Any,
    k: int,
    *,
    max_radius: float = float("inf"),
    threads: int = 0,
    return_distances: bool = True,
    index_dtype: Any = np.int64,
    algorithm: str = "auto",
) -> tuple[np.ndarray, np.ndarray] | np.ndarray:
    """Exact k nearest neighbours of every point among the other points.

    The result is the exact top-k under the order (squared distance, index): ties are
    broken by the smaller index, so the output is deterministic and identical for any
    thread count and any ``algorithm``. A point never lists itself; duplicates of it
    (distance 0) are neighbours.

    Search (``algorithm="auto"``, 64 points or more): the points are bucketed into cubic
    cells sized so that a point's cell holds about max(4, k/2) points (estimated on a
    subsample); the queries of one cell share the candidates of its 3x3x3 block, and a
    query is final once its k-th candidate is strictly nearer than anything outside the
    searched block, else the block grows ring by ring (the rare queries still open after
    16 rings finish on the kd-tree). ``"kdtree"``: a bucket kd-tree with tight node boxes
    searched from each point's own leaf. Both give the same answer.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
        Coordinates. Squared distances are computed in float64 from the input values
        (float64 input is first recentred in float64 on its bounding-box centre, so UTM
        coordinates lose nothing).
    k : int
        Neighbours per point, > 0. Rows are padded when fewer exist.
    max_radius : float, optional
        Only neighbours with ``distance <= max_radius`` are returned (>= 0; inf = no limit).
    threads : int
        Worker threads, 0 = all cores.
    return_distances : bool
        False: return the index table only (saves N x k float32 and their square roots).
    index_dtype : numpy.int64 or numpy.int32
        int32 halves the table (N < 2^31); :func:`symmetric_edges`,
        :func:`geometric_features` and :func:`smooth_rows` take it without a copy.
    algorithm : "auto", "grid" or "kdtree"
        Search structure (same result; for benchmarks and tests).

    Returns
    -------
    indices : (N, k) int64 (or int32)
        Neighbour ids sorted by increasing distance (then id); -1 padding.
    distances : (N, k) float32, only with ``return_distances=True``
        Euclidean distances (float64 computation rounded to float32); +inf padding.
    """
    pts = as_points(xyz, "xyz")
    k = _check_k(k)
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    int32 = _check_index_dtype(index_dtype)
    if algorithm not in _KNN_ALGORITHMS:
        raise InputError(f"algorithm: expected one of {sorted(_KNN_ALGORITHMS)}, got {algorithm!r}")
    fn = _core.knn_f32 if pts.dtype == np.float32 else _core.knn_f64
    idx, dist = _call(
        fn, pts, k, r, _knn_origin(pts), threads, bool(return_distances), int32, _KNN_ALGORITHMS[algorithm], 0.0
    )
    return (idx, dist) if return_distances else idx


def knn_query(
    ref_xyz: Any, query_xyz: Any, k: int, *, max_radius: float = float("inf"), threads: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Exact k nearest reference points of each query point (e.g. for label transfer).

    Same search and tie rule as :func:`knn`, but nothing is excluded: a query point that
    coincides with a reference point gets it at distance 0.

    Parameters
    ----------
    ref_xyz : (M, 3) float32 or float64
        Reference points (the tree is built on them).
    query_xyz : (Q, 3) float32 or float64
        Query points. When either array is float64 both are used in float64, recentred
        on the reference cloud's bounding-box centre.
    k, max_radius, threads
        As in :func:`knn`.

    Returns
    -------
    indices : (Q, k) int64 into ``ref_xyz`` (-1 padding)
    distances : (Q, k) float32 (+inf padding)
    """
    ref = as_points(ref_xyz, "ref_xyz")
    qry = as_points(query_xyz, "query_xyz")
    k = _check_k(k)
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    if ref.dtype != qry.dtype:
        ref = ref.astype(np.float64)
        qry = qry.astype(np.float64)
    fn = _core.knn_query_f32 if ref.dtype == np.float32 else _core.knn_query_f64
    return _call(fn, ref, qry, k, r, _knn_origin(ref), threads)


def _index_table(x: Any, name: str, n_rows: int | None, high: int) -> np.ndarray:
    """(N, k) C-contiguous int32 (kept when given as int32) or int64 table in [-1, high)."""
    arr = as_array(x, name)
    if arr.ndim != 2:
        raise InputError(f"{name}: expected shape (N, k), got {describe(arr)}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise InputError(f"{name}: expected one row per point ({n_rows}), got {arr.shape[0]} rows")
    dtype = np.int32 if arr.dtype == np.int32 else np.int64
    return as_index_array(arr, name, ndim=2, low=-1, high=max(high, 0), dtype=dtype)


def symmetric_edges(indices: Any, *, threads: int = 0) -> np.ndarray:
    """Unique undirected edges of a neighbour table.

    The partners j > i of node i are row i's entries above i (sorted per row) merged with
    the rows j > i that list i while row i does not list j (found from row j, radix-sorted
    pairs): O(N k^2) time for the row searches (k small), scratch only for the one-way
    pairs besides the result.

    Parameters
    ----------
    indices : (N, k) integer array (int32 is used without a copy)
        Row i lists neighbours of node i; -1 entries (padding) and entries equal to i
        are ignored.
    threads : int

    Returns
    -------
    (E, 2) int64
        Pairs ``(i, j)`` with ``i < j``, each once, sorted lexicographically.
    """
    arr = as_array(indices, "indices")
    idx = _index_table(arr, "indices", None, len(arr) if arr.ndim == 2 else 0)
    threads = check_threads(threads)
    fn = _core.knn_edges_i32 if idx.dtype == np.int32 else _core.knn_edges
    return _call(fn, idx, threads)


def knn_edges(xyz: Any, k: int, *, max_radius: float = float("inf"), threads: int = 0) -> np.ndarray:
    """Symmetric k-NN graph: the union of ``i -> knn(i)`` edges made undirected.

    Parameters
    ----------
    xyz, k, max_radius, threads
        As in :func:`knn`.

    Returns
    -------
    (E, 2) int64
        Unique pairs ``(i, j)``, ``i < j``, sorted lexicographically (``{i, j}`` is an
        edge when j is among the k nearest of i or i among the k nearest of j).
    """
    pts = as_points(xyz, "xyz")
    int32 = len(pts) < 2**31 - 1
    indices = knn(pts, k, max_radius=max_radius, threads=threads, return_distances=False,
                  index_dtype=np.int32 if int32 else np.int64)
    threads = check_threads(threads)
    return _call(_core.knn_edges_i32 if int32 else _core.knn_edges, indices, threads)


def knn_graph(
    xyz: Any,
    k: int,
    k_graph: int,
    *,
    max_radius: float = float("inf"),
    threads: int = 0,
    index_dtype: Any = np.int32,
    features: bool = False,
) -> tuple:
    """One :func:`knn` pass giving both the neighbour table and a symmetric graph.

    Equivalent to ``nb = knn(xyz, k, return_distances=False, index_dtype=index_dtype)``
    followed by ``symmetric_edges(nb[:, :k_graph])``, without the sliced copy, the
    distances or a second validation pass. With ``features=True`` also
    ``geometric_features(xyz, nb)``, bit-identical, computed in the same pass: each row's
    covariance is formed as soon as its neighbours are final, from the coordinates of the
    candidates just scanned (still in cache) instead of N x k random reads afterwards.

    Parameters
    ----------
    xyz, k, max_radius, threads
        As in :func:`knn`.
    k_graph : int
        Columns of the table (nearest first) that make the graph, 0 <= k_graph <= k.
    index_dtype : numpy.int32 (default) or numpy.int64
        Dtype of the returned table (int32 needs N < 2^31).
    features : bool
        Also return the :class:`GeometricFeatures` of the table.

    Returns
    -------
    neighbors : (N, k) int32 (or int64), -1 padding
    edges : (E, 2) int64
        Unique pairs ``(i, j)``, ``i < j``, sorted lexicographically.
    geometric : GeometricFeatures, only with ``features=True``
        Equal to ``geometric_features(xyz, neighbors)``.
    """
    import numbers

    pts = as_points(xyz, "xyz")
    k = _check_k(k)
    if isinstance(k_graph, bool) or not isinstance(k_graph, numbers.Integral) or not 0 <= int(k_graph) <= k:
        raise InputError(f"k_graph: expected an integer in [0, k={k}], got {k_graph!r}")
    r = _check_radius(max_radius)
    threads = check_threads(threads)
    int32 = _check_index_dtype(index_dtype)
    if not isinstance(features, (bool, np.bool_)):
        raise InputError(f"features: expected a bool, got {features!r}")
    fn = _core.knn_graph_f32 if pts.dtype == np.float32 else _core.knn_graph_f64
    out = _call(fn, pts, k, int(k_graph), r, _knn_origin(pts), threads, int32, bool(features))
    if not features:
        return out
    return out[0], out[1], GeometricFeatures(*out[2:])


# ---------------------------------------------------------------- bev

__all__ += ["BevRaster", "rasterize_bev", "bev_to_uint8", "lift_masks", "BEV_MODES"]

BEV_MODES = ("hillshade", "color", "auto")
_MAX_BEV_PIXELS = 1 << 28
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"))


@dataclass(frozen=True)
class BevRaster:
    """Result of :func:`rasterize_bev`.

    Attributes
    ----------
    image : (H, W, C) float32
        Channels named by ``channels``: ``max_z``, ``min_z``, ``count``, then the mean of
        each attribute column. Empty pixels have count 0 and NaN in every other channel.
    pixel_index : (N,) int64
        ``row * W + col`` of each point, -1 for points outside ``bounds``.
    channels : tuple of str
    bounds : (xmin, ymin, xmax, ymax) float
        The rasterised footprint. Pixel (row, col) covers x in ``[xmin + col * s, xmin +
        (col + 1) * s)`` and y in ``(ymax - (row + 1) * s, ymax - row * s]``: row 0 is the
        max-y (north) edge. The last row/column may reach past ``ymin``/``xmax`` when the
        span is not a multiple of the pixel size.
    pixel_size : float
    """

    image: np.ndarray
    pixel_index: np.ndarray
    channels: tuple
    bounds: tuple
    pixel_size: float

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return (int(self.image.shape[0]), int(self.image.shape[1]))

    def channel(self, name: str) -> np.ndarray:
        """(H, W) view of one channel."""
        if name not in self.channels:
            raise InputError(f"name: expected one of {self.channels}, got {name!r}")
        return self.image[..., self.channels.index(name)]


def _bev_cells(span: float, pixel_size: float) -> int:
    # same rule as overseg::bev_cells: a span that is a multiple of the pixel up to
    # rounding does not get an extra column
    return max(1, int(np.ceil(span / pixel_size - 1e-9)))


def _default_attr_names(c: int) -> tuple:
    if c == 1:
        return ("intensity",)
    if c == 3:
        return ("red", "green", "blue")
    if c == 4:
        return ("intensity", "red", "green", "blue")
    return tuple(f"attr{i}" for i in range(c))


def rasterize_bev(
    xyz: Any,
    pixel_size: float,
    bounds: Optional[Sequence[float]] = None,
    attrs: Any = None,
    *,
    attr_names: Optional[Sequence[str]] = None,
    threads: int = 0,
) -> BevRaster:
    """Bird's-eye-view raster of a cloud (projection pi(x, y, z) = (x, y), paper Eq. 1).

    Parameters
    ----------
    xyz : (N, 3) float32/float64 array or tensor
        Any frame; pixel positions are computed in float64, so UTM coordinates are exact
        to well below a pixel.
    pixel_size : float
        Pixel edge length, > 0.
    bounds : (xmin, ymin, xmax, ymax), optional
        Footprint; points outside the closed rectangle get pixel -1. Default: the xy
        bounding box of the points. ``W = max(1, ceil((xmax - xmin) / pixel_size))``,
        ``H`` likewise from the y span.
    attrs : (N,) or (N, C) float array, optional
        Per-point attributes averaged per pixel (float64 sums, ascending point order).
    attr_names : C strings, optional
        Channel names of ``attrs``. Default by column count: 1 -> ``intensity``,
        3 -> ``red, green, blue``, 4 -> ``intensity, red, green, blue``, otherwise
        ``attr0..``. :func:`bev_to_uint8` looks for these names.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    BevRaster
        Identical for any thread count (points are radix-sorted by pixel and reduced in
        a fixed order).
    """
    pts = as_points(xyz, "xyz")
    ps = check_positive(pixel_size, "pixel_size")
    threads = check_threads(threads)
    n = len(pts)
    if attrs is None:
        att = np.zeros((0, 0), dtype=pts.dtype)
        c = 0
    else:
        a = as_array(attrs, "attrs")
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        att = as_float_matrix(a, "attrs")
        if len(att) != n:
            raise InputError(f"attrs: expected one row per point ({n}), got {len(att)}")
        c = att.shape[1]
        if c == 0:
            att = np.zeros((0, 0), dtype=pts.dtype)
    if attr_names is None:
        names = _default_attr_names(c)
    else:
        names = tuple(str(s) for s in attr_names)
        if len(names) != c:
            raise InputError(f"attr_names: expected {c} names (one per attrs column), got {len(names)}")
    channels = ("max_z", "min_z", "count") + names
    if len(set(channels)) != len(channels):
        raise InputError(f"attr_names: expected names distinct from each other and from max_z/min_z/count, got {names}")
    if bounds is None:
        if n == 0:
            return BevRaster(
                np.zeros((0, 0, 3 + c), np.float32), np.zeros(0, np.int64), channels, (0.0, 0.0, 0.0, 0.0), ps
            )
        # per-column reductions (a strided (N, 2) reduction over axis 0 is ~20x slower)
        b = (float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max()))
    else:
        barr = as_array(bounds, "bounds").astype(np.float64, copy=False).reshape(-1)
        if barr.shape != (4,) or not np.isfinite(barr).all() or barr[2] < barr[0] or barr[3] < barr[1]:
            raise InputError(
                f"bounds: expected 4 finite values (xmin, ymin, xmax, ymax) with xmax >= xmin and ymax >= ymin, "
                f"got {list(barr) if barr.size <= 8 else describe(barr)}"
            )
        b = tuple(float(v) for v in barr)
    w = _bev_cells(b[2] - b[0], ps)
    h = _bev_cells(b[3] - b[1], ps)
    if h * w > _MAX_BEV_PIXELS:
        raise InputError(
            f"pixel_size: {ps} gives a {h} x {w} raster (over 2**28 pixels) for bounds {b}; choose a larger pixel_size"
        )
    suffix = ("f32" if pts.dtype == np.float32 else "f64") + "_" + ("f32" if att.dtype == np.float32 else "f64")
    fn = getattr(_core, "rasterize_bev_" + suffix)
    image, pix = _call(fn, pts, att, b[0], b[1], b[2], b[3], ps, threads)
    return BevRaster(image, pix, channels, b, ps)


def bev_to_uint8(
    raster: BevRaster,
    *,
    mode: str = "hillshade",
    fill_holes: bool = True,
    max_hole_area: int = 64,
    azimuth: float = 315.0,
    altitude: float = 45.0,
    range_scale: float = 3.0,
    threads: int = 0,
) -> np.ndarray:
    """8-bit RGB picture of a BEV raster for a 2D segmenter (SAM or a graph-based one).

    ``mode="hillshade"`` (default) stacks three cues that separate objects seen from above:

    - R: hillshade of the max-z surface (light from ``azimuth`` 315 deg = north-west,
      ``altitude`` 45 deg; a flat pixel is ``round(255 * sin(45 deg)) = 180``), so roof
      planes, ridges and walls show as edges;
    - G: max-z stretched between its 2nd and 98th percentile over the occupied pixels
      (robust to outliers; 128 when the block is flat);
    - B: mean ``intensity`` stretched the same way when the raster has that channel, else
      the height range ``max_z - min_z`` per pixel, ``range_scale`` metres = 255 (large
      in vegetation and at walls, near 0 on roofs and ground).

    ``mode="color"`` returns the mean ``red/green/blue`` (or ``r/g/b``) channels scaled
    by 255, or by 65535 when any value exceeds 255 (16-bit LAS colour): the closest to
    the natural images SAM was trained on. ``mode="auto"`` picks "color" when the raster
    has colour channels, else "hillshade".

    Parameters
    ----------
    raster : BevRaster
    mode : {"hillshade", "color", "auto"}
    fill_holes : bool
        Fill empty regions (4-connected) of at most ``max_hole_area`` pixels from their
        neighbours (mean of the occupied 8-neighbours, from the rim inwards) before
        shading; larger empty areas stay black (0, 0, 0).
    max_hole_area : int
        Largest hole, in pixels, that is filled.
    azimuth, altitude : float
        Light direction of the hillshade, degrees (azimuth clockwise from north).
    range_scale : float
        Height range (metres) shown at full blue.
    threads : int

    Returns
    -------
    (H, W, 3) uint8
    """
    if not isinstance(raster, BevRaster):
        raise InputError(f"raster: expected a BevRaster from ops.rasterize_bev, got {type(raster).__name__}")
    if mode not in BEV_MODES:
        raise InputError(f"mode: expected one of {BEV_MODES}, got {mode!r}")
    if isinstance(max_hole_area, bool) or not isinstance(max_hole_area, (int, np.integer)) or max_hole_area < 0:
        raise InputError(f"max_hole_area: expected an integer >= 0, got {max_hole_area!r}")
    for nm, v in (("azimuth", azimuth), ("altitude", altitude)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
            raise InputError(f"{nm}: expected a finite number of degrees, got {v!r}")
    range_scale = check_positive(range_scale, "range_scale")
    threads = check_threads(threads)
    ch = tuple(raster.channels)
    img = np.asarray(raster.image)
    if img.ndim != 3 or img.shape[2] != len(ch):
        raise InputError(f"raster.image: expected shape (H, W, {len(ch)}), got {describe(img)}")
    for need in ("max_z", "min_z", "count"):
        if need not in ch:
            raise InputError(f"raster.channels: expected a {need!r} channel, got {ch}")
    h, w = img.shape[:2]
    if h == 0 or w == 0:
        return np.zeros((h, w, 3), np.uint8)
    colors = next((names for names in _COLOR_NAMES if all(nm in ch for nm in names)), None)
    if mode == "auto":
        mode = "color" if colors is not None else "hillshade"
    if mode == "color" and colors is None:
        raise InputError(f"mode: 'color' needs red/green/blue (or r/g/b) channels, the raster has {ch}")
    idx = [ch.index("max_z"), ch.index("min_z"), ch.index("count"), ch.index("intensity") if "intensity" in ch else -1]
    idx += [ch.index(c) for c in colors] if colors is not None else [-1, -1, -1]
    image = np.ascontiguousarray(img, dtype=np.float32)
    return _call(
        _core.bev_render, image, idx, 1 if mode == "color" else 0, bool(fill_holes), int(max_hole_area),
        float(raster.pixel_size), float(azimuth), float(altitude), float(range_scale), threads,
    )


def lift_masks(label_image: Any, pixel_index: Any, *, threads: int = 0) -> np.ndarray:
    """Per-point region id from a 2D label image (paper Eq. 2: S_j = {p | pi(p) in M_j}).

    Parameters
    ----------
    label_image : (H, W) integer array
        Region id per pixel, -1 = no region (e.g. a teacher's mask image).
    pixel_index : (N,) integer array
        Pixel ``row * W + col`` of each point (``BevRaster.pixel_index``), -1 = none.
    threads : int

    Returns
    -------
    (N,) int64
        ``label_image.flat[pixel_index]``, -1 where the pixel index or the label is -1.
    """
    lab = as_array(label_image, "label_image")
    if lab.ndim != 2:
        raise InputError(f"label_image: expected a 2-D (H, W) integer array, got {describe(lab)}")
    dtype = np.int32 if lab.dtype == np.int32 else np.int64
    lab = as_index_array(lab, "label_image", ndim=2, low=-1, dtype=dtype)
    pix = as_index_array(pixel_index, "pixel_index", low=-1, high=max(lab.size, 0) or 0)
    threads = check_threads(threads)
    fn = _core.lift_masks_i32 if lab.dtype == np.int32 else _core.lift_masks_i64
    return _call(fn, lab, pix, threads)


# ---------------------------------------------------------------- regions

__all__ += ["split_components", "merge_small"]


def _region_inputs(edges: Any, region: Any, label: Any):
    reg = as_index_array(region, "region", low=-1)
    n = len(reg)
    lab = as_index_array(label, "label", length=n)
    e = as_edges(edges, "edges", n_nodes=n)
    return e, reg, lab


def split_components(edges: Any, region: Any, label: Any, *, threads: int = 0) -> np.ndarray:
    """Split regions into connected pieces of constant label.

    Two nodes end up in the same output region when a path of edges joins them whose
    every node has their region and their label. Union-find, O(E + N).

    Parameters
    ----------
    edges : (E, 2) integer array
        Undirected graph edges (node ids in [0, N)); direction, duplicates and self-loops
        do not matter.
    region : (N,) integer array
        Input region id per node (any non-negative values), -1 = no region.
    label : (N,) integer array
        Semantic label per node; -1 is treated as a label value of its own.
    threads : int
        Worker threads, 0 = all cores (same result for any value).

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 numbered in order of each region's smallest node id; -1 where
        ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    threads = check_threads(threads)
    return _call(_core.split_components, e, reg, lab, threads)


def merge_small(edges: Any, region: Any, label: Any, min_size: int, *, threads: int = 0) -> np.ndarray:
    """Merge regions of fewer than ``min_size`` nodes into an adjacent region of the same label.

    Rule (deterministic): regions are first numbered by smallest member node; a region's
    label is the most frequent label of its nodes (ties -> smallest; -1 counts as a value).
    Two regions are adjacent when edges join them, and their connection is the number of
    such edges (duplicates count). Small regions are taken in ascending (size, id) order;
    each merges into the same-label adjacent region with the most connecting edges (ties:
    the larger region, then the smaller id), which keeps its id and grows, and is taken
    again later while still small. A small region with no same-label neighbour is kept.
    Runs until no small region can merge. O(E log E).

    Parameters
    ----------
    edges : (E, 2) integer array
        Graph edges, node ids in [0, N).
    region : (N,) integer array
        Region id per node (any non-negative values), -1 = none (never merged, stays -1).
    label : (N,) integer array
        Label per node.
    min_size : int
        Regions with fewer nodes than this are merged (>= 1; 1 changes nothing but the
        numbering).
    threads : int

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 in order of smallest member node id; -1 where ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    min_size = check_positive(min_size, "min_size", integer=True)
    threads = check_threads(threads)
    return _call(_core.merge_small, e, reg, lab, int(min_size), threads)



# ---------------------------------------------------------------- cluster

__all__ += ["cluster_superpoints", "cluster_grid"]

_EMPTY_F64 = np.zeros(0, dtype=np.float64)


def _cluster_stop(n_superpoints: Any, regularization: Any, count_name: str) -> tuple[int, float]:
    if n_superpoints is None and regularization is None:
        raise InputError(f"{count_name}/regularization: expected at least one of them, got neither")
    target = 0
    if n_superpoints is not None:
        target = int(check_positive(n_superpoints, count_name, integer=True))
    reg = np.inf
    if regularization is not None:
        if isinstance(regularization, bool) or not isinstance(regularization, (int, float, np.integer, np.floating)):
            raise InputError(f"regularization: expected a finite number >= 0, got {regularization!r}")
        reg = float(regularization)
        if not (np.isfinite(reg) and reg >= 0):
            raise InputError(f"regularization: expected a finite number >= 0, got {regularization!r}")
    return target, reg


def _cluster_knobs(size_exponent: Any, boundary_weight: Any, boundary_exponent: Any) -> tuple[float, float, float]:
    out = []
    for name, v in (
        ("size_exponent", size_exponent),
        ("boundary_weight", boundary_weight),
        ("boundary_exponent", boundary_exponent),
    ):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
            raise InputError(f"{name}: expected a finite number, got {v!r}")
        out.append(float(v))
    if out[1] < 0:
        raise InputError(f"boundary_weight: expected a number >= 0, got {boundary_weight!r}")
    if out[2] < 0:
        raise InputError(f"boundary_exponent: expected a number >= 0, got {boundary_exponent!r}")
    return out[0], out[1], out[2]


def _cluster_coarsen(coarsen: Any) -> float:
    if coarsen is None:
        return 0.0
    if isinstance(coarsen, bool) or not isinstance(coarsen, (int, float, np.integer, np.floating)):
        raise InputError(f"coarsen: expected None, 0 or a number >= 1, got {coarsen!r}")
    v = float(coarsen)
    if not (v == 0.0 or (np.isfinite(v) and v >= 1.0)):
        raise InputError(f"coarsen: expected None, 0 or a finite number >= 1, got {coarsen!r}")
    return v


def _cluster_edges(edges: Any, n: int) -> np.ndarray:
    """(E, 2) int32 edges as given (C-contiguous, ids checked in the kernel) when every id
    fits, else the int64 array of ``as_edges``."""
    if (
        isinstance(edges, np.ndarray)
        and edges.dtype == np.int32
        and edges.ndim == 2
        and edges.shape[1] == 2
        and edges.flags.c_contiguous
        and n < 2**31
    ):
        return edges
    return as_edges(edges, "edges", n_nodes=n)


def cluster_superpoints(
    edges: Any,
    features: Any,
    *,
    weights: Any = None,
    n_superpoints: int | None = None,
    regularization: float | None = None,
    edge_weights: Any = None,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    boundary_exponent: float = 0.0,
    coarsen: float | None = None,
    threads: int = 0,
) -> np.ndarray:
    """Partition a graph into connected superpoints of homogeneous features.

    Greedy agglomeration of a piecewise-constant (Ward / Mumford-Shah-like) energy: every
    node starts as its own region; the adjacent pair (a, b) with the smallest key

        key = w_a w_b / (w_a + w_b) * ||mu_a - mu_b||^2
              * ((w_a + w_b) / w_ref)^size_exponent / s_ab^boundary_exponent
              - boundary_weight * s_ab

    is merged, over and over (w: summed node weights, mu: weighted mean feature, s_ab:
    summed weight of the edges joining a and b, w_ref: total weight / n_superpoints, or
    / N without a target). The first factor is the rise of the within-region squared error
    (Ward's criterion, the dH of EZ-SP). Ties go to the pair with the smaller (min id, max
    id); the merged region keeps the smaller id. Only graph neighbours merge, so every
    superpoint is connected. Exact global greedy order through a best-partner heap:
    O(E log E + sum of merged-region degrees), sequential merging (identical output for
    any ``threads``).

    Knobs (measured in ``benchmarks/RESULTS.md``): plain Ward (all knobs 0) gives the
    highest boundary recall;
    ``boundary_exponent=1`` is the SPG-like "cost per unit of removed boundary" order
    (higher BP, much lower BR, many tiny leftovers); ``size_exponent > 0`` evens sizes
    (BR up, BP down); the additive ``boundary_weight`` lowered BR without raising BP.

    Point-cloud recipe (what ``segment(model=None)`` uses, all knobs 0): per node
    ``xyz / s`` (compactness; a larger spatial weight trades BR for regularity),
    linearity, planarity, scattering, verticality of the k-NN neighbourhood averaged
    over the neighbours, and a compressed height above the local ground. Learned
    embeddings can be used directly (append ``xyz / s`` for compactness).

    Parameters
    ----------
    edges : (E, 2) integer array
        Graph edges (node ids in [0, N)); direction, duplicates and self-loops are allowed
        (duplicates add up in ``s_ab``). A C-contiguous int32 array is used in place (no
        int64 copy: half the memory, same result); other integer types become int64.
    features : (N, C) float32/float64 array or tensor
        Per-node feature vectors (finite). float32 keeps region means in float32.
    weights : (N,) positive floats, optional
        Node masses (e.g. points per voxel); default 1.
    n_superpoints : int, optional
        Stop when this many regions remain (exact unless the graph has more connected
        components, which are never merged: then every component is returned).
    regularization : float, optional
        Stop when the cheapest key exceeds this value. With ``n_superpoints`` as well, the
        first of the two stops.
    edge_weights : (E,) non-negative floats, optional
        Per-edge weights for the boundary term (default 1).
    size_exponent : float
        Exponent of the size factor (0 = plain Ward; > 0 favours even sizes).
    boundary_weight : float
        Reward per unit of removed boundary (>= 0; 0 = none).
    boundary_exponent : float
        Divide the key by ``s_ab`` to this power (>= 0; 0 = none, 1 = SPG-like ratio order
        that favours compact regions with short boundaries).
    coarsen : float, optional
        None or 0 (default): the exact global greedy from the first merge. ``>= 1``: a fast
        parallel pre-phase first: synchronous rounds in which every region finds its best
        partner (same key and tie-break) and mutual-best pairs merge (only pairs with
        key <= ``regularization``), contracting the graph, until at most
        ``coarsen * n_superpoints`` regions remain or a round merges < 1 % of them; then the
        exact greedy finishes. Only pairs below the ``(m - n_superpoints) / m`` quantile of
        the regions' best keys merge in a round (the global order matters), and while
        ``>= 16 * n_superpoints`` regions remain, unmatched regions also join the pair
        their best partner belongs to. Same stopping guarantees (count, connectivity);
        identical output for any ``threads``; the partition differs slightly from the exact
        greedy's (a slightly higher Ward energy; the speed and quality trade-off is measured
        in ``benchmarks/RESULTS.md``).
    threads : int

    Returns
    -------
    (N,) int64
        Superpoint id per node, 0..S-1 numbered by smallest member node.
    """
    feats = as_float_matrix(features, "features")
    n = len(feats)
    e = _cluster_edges(edges, n)
    target, reg = _cluster_stop(n_superpoints, regularization, "n_superpoints")
    se, bw, be = _cluster_knobs(size_exponent, boundary_weight, boundary_exponent)
    co = _cluster_coarsen(coarsen)
    threads = check_threads(threads)
    w = _EMPTY_F64
    if weights is not None:
        w = np.ascontiguousarray(as_array(weights, "weights"), dtype=np.float64)
        if w.shape != (n,):
            raise InputError(f"weights: expected shape ({n},) (one per node), got {describe(as_array(weights, 'weights'))}")
        if n and not (np.isfinite(w).all() and (w > 0).all()):
            raise InputError("weights: expected finite values > 0")
    ew = _EMPTY_F64
    if edge_weights is not None:
        ew = np.ascontiguousarray(as_array(edge_weights, "edge_weights"), dtype=np.float64)
        if ew.shape != (len(e),):
            raise InputError(
                f"edge_weights: expected shape ({len(e)},) (one per edge), got {describe(as_array(edge_weights, 'edge_weights'))}"
            )
        if len(ew) and not (np.isfinite(ew).all() and (ew >= 0).all()):
            raise InputError("edge_weights: expected finite values >= 0")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    fn = _core.cluster_superpoints_f32 if feats.dtype == np.float32 else _core.cluster_superpoints_f64
    return _call(fn, e, feats, w, ew, target, reg, se, bw, be, co, threads)


def cluster_grid(
    image: Any,
    *,
    n_segments: int | None = None,
    regularization: float | None = None,
    mask: Any = None,
    size_exponent: float = 0.0,
    boundary_weight: float = 0.0,
    boundary_exponent: float = 0.0,
    threads: int = 0,
) -> np.ndarray:
    """2-D superpixels: :func:`cluster_superpoints` on the 4-connected pixel grid.

    Parameters
    ----------
    image : (H, W, C) or (H, W) float array
        Per-pixel features (e.g. colour scaled to [0, 1] plus ``row / s, col / s`` for
        compactness); finite inside the mask.
    n_segments, regularization : stopping rules as in :func:`cluster_superpoints`.
    mask : (H, W) bool, optional
        Pixels to segment (default all); only masked pixels are joined.
    size_exponent, boundary_weight, boundary_exponent : as in :func:`cluster_superpoints`
        (each pixel weighs 1, each grid edge 1).
    threads : int

    Returns
    -------
    (H, W) int64
        Segment id per pixel, 0..S-1 numbered in raster order of first pixel; -1 outside
        the mask.
    """
    img = as_array(image, "image")
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise InputError(f"image: expected shape (H, W, C) or (H, W), got {describe(as_array(image, 'image'))}")
    h, w, c = img.shape
    flat = as_float_matrix(img.reshape(h * w, c), "image", finite=False)
    m = None
    if mask is not None:
        m = as_array(mask, "mask")
        if m.shape != (h, w):
            raise InputError(f"mask: expected shape ({h}, {w}), got {describe(m)}")
        m = np.ascontiguousarray(m.astype(bool))
    inside = flat if m is None else flat[m.reshape(-1)]
    if inside.size and not np.isfinite(inside).all():
        raise InputError("image: expected finite values inside the mask, found NaN or inf")
    target, reg = _cluster_stop(n_segments, regularization, "n_segments")
    se, bw, be = _cluster_knobs(size_exponent, boundary_weight, boundary_exponent)
    threads = check_threads(threads)
    if h * w == 0:
        return np.zeros((h, w), dtype=np.int64)
    img3 = np.ascontiguousarray(flat.reshape(h, w, c))
    mk = np.zeros((0, 0), np.uint8) if m is None else m.view(np.uint8)
    fn = _core.cluster_grid_f32 if img3.dtype == np.float32 else _core.cluster_grid_f64
    return _call(fn, img3, mk, target, reg, se, bw, be, threads)



# ---------------------------------------------------------------- serialize

__all__ += ["SERIALIZE_ORDERS", "serialize"]

SERIALIZE_ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")
_MAX_DEPTH = 21


def _as_grid_coords(x: Any, name: str = "grid_coords") -> np.ndarray:
    """(N, 3) C-contiguous int64 grid coordinates (any integer dtype, numpy or torch)."""
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected an integer array of shape (N, 3), got {describe(arr)}")
    return as_index_array(arr, name, ndim=2)


def _as_batch(batch: Any, n: int) -> Optional[np.ndarray]:
    if batch is None:
        return None
    return as_index_array(batch, "batch", length=n, low=0)


def serialize(
    grid_coords: Any,
    order: str = "z",
    *,
    batch: Any = None,
    depth: Optional[int] = None,
    threads: int = 0,
) -> np.ndarray:
    """Space-filling-curve codes of integer grid cells (PointTransformerV3 serialization).

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
        Non-negative cell coordinates (e.g. ``VoxelGrid.coords``), each ``< 2**depth``.
    order : {"z", "z-trans", "hilbert", "hilbert-trans"}
        ``"z"``: Morton code, bits of (x, y, z) interleaved with x most significant in each
        3-bit group. ``"hilbert"``: 3-D Hilbert index (Skilling's transpose algorithm), so
        consecutive codes are face-adjacent cells. The ``-trans`` variants encode the
        permuted cell (y, x, z), as PTv3 does, giving a second, differently oriented curve.
    batch : (N,) integer array, optional
        Sample index >= 0 of each cell, stored in the bits above the ``3 * depth`` curve
        bits, so sorting the codes groups cells by sample first.
    depth : int, optional
        Bits per axis, 1..21. Default: the smallest depth with ``max(grid_coords) <
        2**depth`` (PTv3 computes it the same way from the batch's largest coordinate). The
        code uses ``3 * depth`` bits plus the bits of the largest batch index, at most 63.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    (N,) int64
        Codes in ``[0, 2**63)``: distinct for distinct cells of the same batch, so
        ``np.argsort(codes)`` is the serialization order and its inverse the
        deserialization.
    """
    if order not in SERIALIZE_ORDERS:
        raise InputError(f"order: expected one of {SERIALIZE_ORDERS}, got {order!r}")
    coords = _as_grid_coords(grid_coords)
    n = len(coords)
    bat = _as_batch(batch, n)
    threads = check_threads(threads)
    if n and coords.min() < 0:
        raise InputError(f"grid_coords: expected values >= 0, found {int(coords.min())}")
    cmax = int(coords.max()) if n else 0
    if depth is None:
        depth = max(1, cmax.bit_length())
        if depth > _MAX_DEPTH:
            raise InputError(
                f"grid_coords: expected values < 2**{_MAX_DEPTH} (63-bit codes), found {cmax}"
            )
    else:
        if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or not 1 <= depth <= _MAX_DEPTH:
            raise InputError(f"depth: expected an integer in 1..{_MAX_DEPTH}, got {depth!r}")
        depth = int(depth)
        if cmax >= (1 << depth):
            raise InputError(f"grid_coords: expected values < 2**depth = {1 << depth}, found {cmax}")
    if bat is not None and n:
        bits = int(bat.max()).bit_length()
        if 3 * depth + bits > 63:
            raise InputError(
                f"batch: largest index {int(bat.max())} needs {bits} bits, but depth {depth} leaves "
                f"{63 - 3 * depth} of the 63 code bits"
            )
    return _call(_core.serialize, coords, bat, SERIALIZE_ORDERS.index(order), depth, threads)


# ---------------------------------------------------------------- sparse

__all__ += ["kernel_map", "kernel_offsets", "downsample_map"]


def kernel_offsets(kernel_size: int = 3, dilation: int = 1) -> np.ndarray:
    """(kernel_size**3, 3) int64 offsets in the column order of :func:`kernel_map`.

    Lexicographic in (dx, dy, dz), each in ``-r..r`` (``r = kernel_size // 2``) times
    ``dilation``; the centre (self) offset is column ``kernel_size**3 // 2``.
    """
    k = int(check_positive(kernel_size, "kernel_size", integer=True))
    d = int(check_positive(dilation, "dilation", integer=True))
    r = k // 2
    g = np.arange(-r, r + 1, dtype=np.int64) * d
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def kernel_map(
    grid_coords: Any,
    *,
    batch: Any = None,
    kernel_size: int = 3,
    dilation: int = 1,
    threads: int = 0,
) -> np.ndarray:
    """Submanifold sparse-convolution neighbour map of occupied grid cells.

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
        Occupied cells (any sign). Cells should be unique per batch; a duplicated cell
        maps to its smallest row index.
    batch : (N,) integer array >= 0, optional
        Sample index; cells of different samples are never neighbours.
    kernel_size : int
        Odd, 1..15. ``kernel_size**3`` offsets.
    dilation : int
        Spacing of the kernel taps, >= 1.
    threads : int
        Worker threads, 0 = all cores.

    Returns
    -------
    (N, kernel_size**3) int64
        Column ``k`` holds the row index of the cell at ``grid_coords[i] +
        kernel_offsets(kernel_size, dilation)[k]`` (same batch), -1 where no cell is there.
        Built with a parallel open-addressing hash table; identical for any thread count.
    """
    coords = _as_grid_coords(grid_coords)
    bat = _as_batch(batch, len(coords))
    k = check_positive(kernel_size, "kernel_size", integer=True)
    if k % 2 == 0 or k > 15:
        raise InputError(f"kernel_size: expected an odd integer in 1..15, got {kernel_size!r}")
    d = check_positive(dilation, "dilation", integer=True)
    threads = check_threads(threads)
    return _call(_core.kernel_map, coords, bat, int(k), int(d), threads)


def downsample_map(
    grid_coords: Any,
    stride: int = 2,
    *,
    batch: Any = None,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parent cells for strided pooling: ``floor(grid_coords / stride)``.

    Parameters
    ----------
    grid_coords : (N, 3) integer array or tensor
    stride : int
        Pooling factor, >= 1.
    batch : (N,) integer array >= 0, optional
    threads : int

    Returns
    -------
    parent : (N,) int64
        Parent id of each cell, 0..P-1.
    parent_coords : (P, 3) int64
        Unique parent cells (floor division, so negative coordinates pool correctly),
        sorted lexicographically by (batch, x, y, z).
    parent_batch : (P,) int64
        Batch index of each parent (zeros without ``batch``).
    """
    coords = _as_grid_coords(grid_coords)
    bat = _as_batch(batch, len(coords))
    s = check_positive(stride, "stride", integer=True)
    threads = check_threads(threads)
    if len(coords) >= 2**32 - 1:
        raise InputError(f"grid_coords: at most 2**32 - 2 cells supported, got {len(coords)}")
    return tuple(_call(_core.downsample_map, coords, bat, int(s), threads))


__all__ += ["submconv"]


def submconv(features: Any, kernel_map: Any, weight: Any, *, threads: int = 0) -> np.ndarray:
    """Submanifold sparse convolution on a neighbour map, gathering only present neighbours.

    ``out[i] = sum_k features[kernel_map[i, k]] @ weight[k]`` over the columns ``k`` whose
    entry is in ``[0, N)``; any other entry (the -1 of :func:`kernel_map`, or N as a
    padding row) is an absent neighbour and contributes nothing.

    Parameters
    ----------
    features : (N, C_in) float32 array or CPU tensor
    kernel_map : (M, K) integer array or CPU tensor (e.g. :func:`kernel_map`, M = N)
    weight : (K, C_in, C_out) float32 array or CPU tensor
    threads : int
        Worker threads, 0 = all cores. The result is identical for any thread count.

    Returns
    -------
    (M, C_out) float32
        Sums in float32, per row over the offsets in column order, then the input
        channels (no gathered copy; cost O(present pairs * C_in * C_out)).
    """
    x = np.ascontiguousarray(as_array(features, "features"), dtype=np.float32)
    km = np.ascontiguousarray(as_array(kernel_map, "kernel_map"), dtype=np.int64)
    w = np.ascontiguousarray(as_array(weight, "weight"), dtype=np.float32)
    if x.ndim != 2 or km.ndim != 2 or w.ndim != 3:
        raise InputError(
            f"submconv: expected features (N, C_in), kernel_map (M, K), weight (K, C_in, C_out); "
            f"got shapes {x.shape}, {km.shape}, {w.shape}"
        )
    if w.shape[0] != km.shape[1] or w.shape[1] != x.shape[1]:
        raise InputError(
            f"submconv: weight shape {w.shape} does not match kernel_map columns {km.shape[1]} "
            f"and feature channels {x.shape[1]}"
        )
    return _call(_core.submconv_f32, x, km, w, check_threads(threads))


# ---------------------------------------------------------------- features

__all__ += ["GeometricFeatures", "geometric_features", "smooth_rows", "FEATURE_NAMES"]

FEATURE_NAMES = ("linearity", "planarity", "scattering", "verticality")


@dataclass(frozen=True)
class GeometricFeatures:
    """Result of :func:`geometric_features` (all float32).

    Attributes
    ----------
    linearity, planarity, scattering : (N,)
        ``(s1 - s2) / s1``, ``(s2 - s3) / s1``, ``s3 / s1`` with ``s_i = sqrt(l_i)`` the
        square roots of the covariance eigenvalues ``l1 >= l2 >= l3`` (as in SPG); they
        sum to 1.
    verticality : (N,)
        ``|u_z| / |u|`` with ``u = l1 |v1| + l2 |v2| + l3 |v3|`` (eigenvectors v_i,
        component-wise absolute values), as in SPG: near 1 for poles, ~0.7 for walls,
        near 0 for horizontal surfaces.
    normals : (N, 3)
        Unit eigenvector of the smallest eigenvalue, oriented so that ``n_z >= 0``.
    eigenvalues : (N, 3)
        ``l1, l2, l3`` of the population covariance (divided by the point count).
    """

    linearity: np.ndarray
    planarity: np.ndarray
    scattering: np.ndarray
    verticality: np.ndarray
    normals: np.ndarray
    eigenvalues: np.ndarray

    def as_array(self) -> np.ndarray:
        """(N, 4) float32 columns ``[linearity, planarity, scattering, verticality]``."""
        return np.stack([self.linearity, self.planarity, self.scattering, self.verticality], axis=1)

    def __len__(self) -> int:
        return int(len(self.linearity))


def geometric_features(xyz: Any, neighbors: Any, *, threads: int = 0) -> GeometricFeatures:
    """Covariance (eigenvalue) features of each point's neighbourhood.

    The neighbourhood of point i is i itself plus every valid entry of ``neighbors[i]``
    (-1 padding and entries equal to i are ignored; repeated entries count repeatedly).
    Offsets from the point are taken in float64, the population covariance is
    decomposed with Eigen's ``SelfAdjointEigenSolver<Matrix3d>``; negative round-off
    eigenvalues are clamped to 0.

    A neighbourhood without extent (no valid neighbour, or all its points identical)
    gets ``linearity = planarity = 0``, ``scattering = 1``, ``verticality = 0``,
    ``normal = (0, 0, 1)`` and zero eigenvalues, never NaN. Collinear neighbourhoods
    give linearity 1 and a normal perpendicular to the line (which one is arbitrary).

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
    neighbors : (N, k) integer array (int32 or int64), values in [-1, N)
        E.g. the indices returned by :func:`knn`.
    threads : int

    Returns
    -------
    GeometricFeatures
    """
    pts = as_points(xyz, "xyz")
    idx = _index_table(neighbors, "neighbors", len(pts), len(pts))
    threads = check_threads(threads)
    if idx.dtype == np.int32:
        fn = _core.geometric_features_f32_i32 if pts.dtype == np.float32 else _core.geometric_features_f64_i32
    else:
        fn = _core.geometric_features_f32 if pts.dtype == np.float32 else _core.geometric_features_f64
    lin, plan, scat, vert, normals, eig = _call(fn, pts, idx, threads)
    return GeometricFeatures(lin, plan, scat, vert, normals, eig)


def smooth_rows(values: Any, neighbors: Any, rounds: int = 1, *, threads: int = 0) -> np.ndarray:
    """``rounds`` passes of averaging each row with its neighbours' rows.

    One pass: ``out[i] = (values[i] + sum(values[j] for valid j in neighbors[i])) / (valid + 1)``
    (-1 entries ignored), summed in float32 in column order, then the row itself, then one
    division: for C >= 2 columns bit-identical to the numpy expression
    ``((values[nb] * valid[..., None]).sum(1) + values) / (valid.sum(1) + 1)`` (for C == 1
    numpy sums pairwise, so the two agree to float32 rounding).
    Each pass reads the previous pass's rows (Jacobi style).

    Parameters
    ----------
    values : (N,) or (N, C) float array (computed in float32)
    neighbors : (N, k) integer array, values in [-1, N) (int32 is used without a copy)
    rounds : int >= 0 (0 returns a float32 copy)
    threads : int

    Returns
    -------
    (N, C) float32 (or (N,) for 1-D input)
    """
    import numbers

    arr = as_array(values, "values")
    if arr.ndim not in (1, 2):
        raise InputError(f"values: expected shape (N,) or (N, C), got {describe(arr)}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"values: expected a numeric array, got {describe(arr)}")
    v = np.ascontiguousarray(arr if arr.ndim == 2 else arr[:, None], dtype=np.float32)
    if isinstance(rounds, bool) or not isinstance(rounds, numbers.Integral) or rounds < 0:
        raise InputError(f"rounds: expected an integer >= 0, got {rounds!r}")
    idx = _index_table(neighbors, "neighbors", len(v), len(v))
    threads = check_threads(threads)
    fn = _core.smooth_rows_i32 if idx.dtype == np.int32 else _core.smooth_rows
    out = _call(fn, v, idx, int(rounds), threads)
    return out[:, 0] if arr.ndim == 1 else out


# ---------------------------------------------------------------- metrics

__all__ += ["BoundaryMetrics", "OracleAccuracy", "boundary_metrics", "oracle_accuracy"]


def _percent(num: int, den: int) -> float:
    # An empty denominator is vacuously perfect (nothing to find / nothing predicted);
    # the raw counts keep the information for micro-averaging.
    return 100.0 * num / den if den else 100.0


@dataclass(frozen=True)
class BoundaryMetrics:
    """Boundary recall/precision of an oversegmentation (see :func:`boundary_metrics`).

    ``a + b`` micro-averages: counts are summed and the percentages recomputed (both
    must use the same tolerance). ``sum(list_of_metrics)`` works too.
    """

    recall: float
    precision: float
    gt_transitions: int
    gt_recalled: int
    pred_transitions: int
    pred_correct: int
    tolerance: int = 1

    @classmethod
    def from_counts(cls, gt_transitions: int, gt_recalled: int, pred_transitions: int, pred_correct: int,
                    tolerance: int = 1) -> "BoundaryMetrics":
        return cls(
            _percent(gt_recalled, gt_transitions),
            _percent(pred_correct, pred_transitions),
            int(gt_transitions),
            int(gt_recalled),
            int(pred_transitions),
            int(pred_correct),
            int(tolerance),
        )

    def __add__(self, other: "BoundaryMetrics") -> "BoundaryMetrics":
        if not isinstance(other, BoundaryMetrics):
            return NotImplemented
        if other.tolerance != self.tolerance:
            raise InputError(f"other: expected BoundaryMetrics with tolerance {self.tolerance}, got {other.tolerance}")
        return BoundaryMetrics.from_counts(
            self.gt_transitions + other.gt_transitions,
            self.gt_recalled + other.gt_recalled,
            self.pred_transitions + other.pred_transitions,
            self.pred_correct + other.pred_correct,
            self.tolerance,
        )

    def __radd__(self, other: Any) -> "BoundaryMetrics":
        if isinstance(other, (int, float)) and other == 0:
            return self
        return NotImplemented


@dataclass(frozen=True)
class OracleAccuracy:
    """Oracle overall accuracy (see :func:`oracle_accuracy`); ``+`` micro-averages.

    ``n_superpoints`` is the number of distinct superpoint ids (summed by ``+``: the
    total over scenes).
    """

    ooa: float
    correct: int
    total: int
    n_superpoints: int = 0

    @classmethod
    def from_counts(cls, correct: int, total: int, n_superpoints: int = 0) -> "OracleAccuracy":
        return cls(_percent(correct, total), int(correct), int(total), int(n_superpoints))

    def __add__(self, other: "OracleAccuracy") -> "OracleAccuracy":
        if not isinstance(other, OracleAccuracy):
            return NotImplemented
        return OracleAccuracy.from_counts(
            self.correct + other.correct, self.total + other.total, self.n_superpoints + other.n_superpoints
        )

    def __radd__(self, other: Any) -> "OracleAccuracy":
        if isinstance(other, (int, float)) and other == 0:
            return self
        return NotImplemented


def _labels_and_superpoints(labels: Any, superpoints: Any) -> tuple[np.ndarray, np.ndarray]:
    sp = as_index_array(superpoints, "superpoints", low=0)
    lab = as_index_array(labels, "labels", length=len(sp), low=-1, high=np.iinfo(np.int64).max)
    return lab, sp


def boundary_metrics(
    labels: Any,
    superpoints: Any,
    edges: Any,
    *,
    tolerance: int = 1,
    threads: int = 0,
) -> BoundaryMetrics:
    """Boundary recall (BR) and precision (BP) of superpoints against semantic labels.

    Definitions (SSP, Landrieu & Boussaha 2019; SPCNet, Lu et al. 2025), on the edges of
    the evaluation graph (:mod:`overseg.protocol`: k-NN with k = 20, directed i -> j for each neighbour
    j of i, used exactly as given, so a mutual pair counts twice):

    - Edges touching an unlabeled point (label -1) are dropped from everything: from
      the ground truth, from the prediction and from the dilation graph. The metric is
      the one of the subgraph of labeled points.
    - GT transition: the endpoints' labels differ. Pred transition: the endpoints'
      superpoints differ.
    - ``dilate(T)``: the edges with an endpoint that is an endpoint of an edge of T;
      with ``tolerance`` t > 1 the endpoint set grows t - 1 more times by one hop over
      the (labeled) edges; t = 0 means no dilation.
    - ``BR = |GT ∩ dilate(Pred)| / |GT|``, ``BP = |Pred ∩ dilate(GT)| / |Pred|``, in
      percent; 100 when the denominator is 0 (nothing to find / nothing predicted).

    The numpy edge relaxation in SSP's published code has an indexing bug, so numbers
    computed with it differ slightly; this implements the exact set semantics above,
    natively with node bitmaps and integer counts (same result for any thread count).

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    superpoints : (N,) integer array >= 0
    edges : (E, 2) integer array of point ids
    tolerance : int >= 0
    threads : int

    Returns
    -------
    BoundaryMetrics
        ``recall``, ``precision`` and the raw counts ``gt_transitions``, ``gt_recalled``,
        ``pred_transitions``, ``pred_correct`` (sum them to micro-average: ``a + b``).
    """
    lab, sp = _labels_and_superpoints(labels, superpoints)
    e = as_edges(edges, "edges", n_nodes=len(sp))
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, np.integer)) or tolerance < 0:
        raise InputError(f"tolerance: expected an integer >= 0, got {tolerance!r}")
    threads = check_threads(threads)
    counts = _call(_core.boundary_counts, lab, sp, e, int(tolerance), threads)
    return BoundaryMetrics.from_counts(*counts, tolerance=int(tolerance))


def oracle_accuracy(labels: Any, superpoints: Any, *, threads: int = 0) -> OracleAccuracy:
    """Oracle overall accuracy (OOA): the accuracy of labelling each superpoint with its
    majority label.

    Each superpoint takes the most frequent label among its labeled points (ties go to
    the smaller label); ``OOA = correct / total`` in percent, where ``total`` counts the
    labeled points (label >= 0; unlabeled points are ignored) and ``correct`` those whose
    label is their superpoint's majority. 100 when no point is labeled.

    Parameters
    ----------
    labels : (N,) integer array, -1 = unlabeled
    superpoints : (N,) integer array >= 0 (any ids, need not be consecutive)
    threads : int

    Returns
    -------
    OracleAccuracy
        ``ooa``, ``correct``, ``total`` and ``n_superpoints`` (distinct ids).
    """
    lab, sp = _labels_and_superpoints(labels, superpoints)
    threads = check_threads(threads)
    return OracleAccuracy.from_counts(*_call(_core.oracle_counts, lab, sp, threads))


# ---------------------------------------------------------------- baselines

import numbers as _numbers  # noqa: E402

__all__ += ["vccs", "voxel_adjacency", "l0_partition"]


def _as_voxel_coords(coords: Any, name: str = "coords") -> np.ndarray:
    arr = as_array(coords, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected integer voxel coordinates of shape (M, 3), got {describe(arr)}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name}: expected an integer array, got {describe(arr)}")
    if arr.size and (arr.min() < -(2**31) or arr.max() >= 2**31):
        raise InputError(f"{name}: voxel coordinates must fit int32")
    return np.ascontiguousarray(arr, dtype=np.int32)


def _optional_rows(x: Any, name: str, m: int, cols: int) -> Optional[np.ndarray]:
    if x is None:
        return None
    arr = as_float_matrix(x, name, cols=cols)
    if len(arr) != m:
        raise InputError(f"{name}: expected one row per voxel ({m}), got {len(arr)}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def voxel_adjacency(coords: Any, *, threads: int = 0) -> np.ndarray:
    """26-neighbourhood adjacency of integer voxel coordinates.

    Parameters
    ----------
    coords : (M, 3) integer array, unique rows (e.g. ``VoxelGrid.coords``)

    Returns
    -------
    (E, 2) int64 undirected edges i < j, sorted lexicographically.
    """
    c = _as_voxel_coords(coords)
    threads = check_threads(threads)
    if len(c) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return _call(_core.voxel_adjacency, c, threads)


def vccs(
    centroids: Any,
    coords: Any,
    *,
    voxel_resolution: float,
    seed_resolution: float,
    normals: Any = None,
    colors: Any = None,
    spatial_importance: float = 1.0,
    normal_importance: float = 1.0,
    color_importance: float = 0.2,
    refine_iterations: int = 2,
    threads: int = 0,
) -> np.ndarray:
    """VCCS supervoxels (Papon et al., CVPR 2013) over an already voxelised cloud.

    Seeds on a ``seed_resolution`` grid (occupancy-filtered), flow-constrained breadth-first
    growth over the 26-adjacency with the distance
    ``D = sqrt(wc Dc^2 + ws Ds^2 / (3 R_seed^2) + wn Dn^2)``, ``refine_iterations`` reseeding
    rounds, then unreached voxels attached by adjacency BFS and every supervoxel made
    26-connected (see ``cpp/include/overseg/baselines.hpp``).

    Parameters
    ----------
    centroids : (M, 3) float array
        Voxel centroids (recentred coordinates recommended; float64 internally).
    coords : (M, 3) integer array
        Unique integer voxel coordinates at ``voxel_resolution`` (``VoxelGrid.coords``).
    voxel_resolution, seed_resolution : float > 0
        Voxel pitch and seed-grid pitch (metres). ``seed_resolution`` is the count knob:
        larger gives fewer supervoxels.
    normals : (M, 3) float, optional
        Per-voxel unit normals; computed by PCA of the 5x5x5 voxel block when omitted.
    colors : (M, 3) float in [0, 1], optional
        Per-voxel colour; the colour term is absent without it.
    spatial_importance, normal_importance, color_importance : float >= 0
        ws, wn, wc of the distance.
    refine_iterations : int >= 0

    Returns
    -------
    (M,) int64 supervoxel id 0..S-1 per voxel, numbered by smallest voxel id; each
    supervoxel is connected in the 26-adjacency.
    """
    cen = as_float_matrix(centroids, "centroids", cols=3)
    m = len(cen)
    c = _as_voxel_coords(coords)
    if len(c) != m:
        raise InputError(f"coords: expected one row per centroid ({m}), got {len(c)}")
    nrm = _optional_rows(normals, "normals", m, 3)
    col = _optional_rows(colors, "colors", m, 3)
    vr = check_positive(voxel_resolution, "voxel_resolution")
    sr = check_positive(seed_resolution, "seed_resolution")
    imp = []
    for name, v in (("spatial_importance", spatial_importance), ("normal_importance", normal_importance),
                    ("color_importance", color_importance)):
        if isinstance(v, bool) or not isinstance(v, _numbers.Real) or not np.isfinite(v) or v < 0:
            raise InputError(f"{name}: expected a finite number >= 0, got {v!r}")
        imp.append(float(v))
    if isinstance(refine_iterations, bool) or not isinstance(refine_iterations, _numbers.Integral) or refine_iterations < 0:
        raise InputError(f"refine_iterations: expected an integer >= 0, got {refine_iterations!r}")
    threads = check_threads(threads)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    cen = np.ascontiguousarray(cen, dtype=np.float64)
    return _call(_core.vccs, cen, c, nrm, col, vr, sr, imp[0], imp[1], imp[2], int(refine_iterations), threads)


def l0_partition(
    features: Any,
    edges: Any,
    *,
    reg_strength: float,
    edge_weights: Any = None,
    node_weights: Any = None,
    min_components: int = 1,
    threads: int = 0,
) -> np.ndarray:
    """Greedy l0 (Potts) partition of a graph signal, SPG's partition energy.

    Approximately minimises ``sum_i w_i ||f_i - mean_{P(i)}||^2 + reg_strength *
    sum_{cut (i,j)} w_ij`` by merging adjacent components in increasing order of
    ``dF / W_AB`` (fidelity increase over shared boundary weight) while that ratio is below
    ``reg_strength`` (see ``cpp/include/overseg/baselines.hpp``). The merge order does not
    depend on ``reg_strength``, so the component count is monotone (non-increasing) in it.

    Parameters
    ----------
    features : (N, D) float array
    edges : (E, 2) integer array, any direction (duplicates are summed)
    reg_strength : float >= 0
    edge_weights : (E,) float >= 0, optional (1)
    node_weights : (N,) float > 0, optional (1)
    min_components : int >= 1
        Stop merging once this many components remain.

    Returns
    -------
    (N,) int64 component ids 0..K-1 numbered by smallest node id; every component is
    connected over ``edges``.
    """
    f = as_float_matrix(features, "features")
    n = len(f)
    e = as_edges(edges, "edges", n_nodes=max(n, 1)) if n else np.zeros((0, 2), dtype=np.int64)
    if isinstance(reg_strength, bool) or not isinstance(reg_strength, _numbers.Real) or not (reg_strength >= 0):
        raise InputError(f"reg_strength: expected a number >= 0, got {reg_strength!r}")
    ew = None
    if edge_weights is not None:
        ew = np.ascontiguousarray(as_array(edge_weights, "edge_weights"), dtype=np.float64).reshape(-1)
        if len(ew) != len(e):
            raise InputError(f"edge_weights: expected one value per edge ({len(e)}), got {len(ew)}")
        if ew.size and (not np.isfinite(ew).all() or ew.min() < 0):
            raise InputError("edge_weights: expected finite values >= 0")
    nw = None
    if node_weights is not None:
        nw = np.ascontiguousarray(as_array(node_weights, "node_weights"), dtype=np.float64).reshape(-1)
        if len(nw) != n:
            raise InputError(f"node_weights: expected one value per node ({n}), got {len(nw)}")
        if nw.size and (not np.isfinite(nw).all() or nw.min() <= 0):
            raise InputError("node_weights: expected finite values > 0")
    if isinstance(min_components, bool) or not isinstance(min_components, _numbers.Integral) or min_components < 1:
        raise InputError(f"min_components: expected an integer >= 1, got {min_components!r}")
    threads = check_threads(threads)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    f32 = np.ascontiguousarray(f, dtype=np.float32)
    return _call(_core.l0_partition, f32, e, ew, nw, float(reg_strength), int(min_components), threads)
