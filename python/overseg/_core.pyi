"""overseg native kernels (private; use overseg.ops)"""

from collections.abc import Sequence
from typing import Annotated, overload

import numpy
from numpy.typing import NDArray


def hardware_threads() -> int:
    """Number of hardware threads (what threads=0 uses)."""

def voxelize_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], size: float, origin: object | None, threads: int, inverse32: bool = False, coords: bool = True, means: bool = True, local: bool = False, order: bool = True) -> tuple:
    """
    Voxel grid of the (n, 3) points, voxels in lexicographic (x, y, z) order: (inverse (n,) int64, or int32 with inverse32 when m < 2^31, coords (m, 3) int32, counts (m,), means (m, 3) float64, order (n,), offsets (m + 1,), origin (3,), local (m, 3) float32 = means - origin); coords, means, order and local are None unless asked for.
    """

def voxelize_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], size: float, origin: object | None, threads: int, inverse32: bool = False, coords: bool = True, means: bool = True, local: bool = False, order: bool = True) -> tuple:
    """
    Voxel grid of the (n, 3) points, voxels in lexicographic (x, y, z) order: (inverse (n,) int64, or int32 with inverse32 when m < 2^31, coords (m, 3) int32, counts (m,), means (m, 3) float64, order (n,), offsets (m + 1,), origin (3,), local (m, 3) float32 = means - origin); coords, means, order and local are None unless asked for.
    """

def occupied_cells_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], size: float, factor: int, threads: int) -> tuple:
    """
    (occupied cells of edge size, occupied cells of edge factor * size) of the (n, 3) points.
    """

def occupied_cells_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], size: float, factor: int, threads: int) -> tuple:
    """
    (occupied cells of edge size, occupied cells of edge factor * size) of the (n, 3) points.
    """

def voxel_mean_f32(values: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], order: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.float64]:
    """
    Per-voxel mean (m, c) float64 of the (n, c) values; voxels given by the order / offsets of voxelize.
    """

def voxel_mean_f64(values: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], order: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.float64]:
    """
    Per-voxel mean (m, c) float64 of the (n, c) values; voxels given by the order / offsets of voxelize.
    """

def voxel_majority(labels: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], order: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Per-voxel most frequent label (m,) int64, negative labels ignored (-1 when none), ties to the smallest label.
    """

def knn_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, max_radius: float, origin: object | None, threads: int, distances: bool = True, int32: bool = False, algorithm: int = 0, cell_target: float = 0.0) -> tuple:
    """
    Exact k nearest neighbours of every point among the others (ties: smaller index): (indices (n, k) int64, or int32 with int32=True, -1 padded; distances (n, k) float32, +inf padded, or None). algorithm: 0 auto, 1 kd-tree, 2 grid.
    """

def knn_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, max_radius: float, origin: object | None, threads: int, distances: bool = True, int32: bool = False, algorithm: int = 0, cell_target: float = 0.0) -> tuple:
    """
    Exact k nearest neighbours of every point among the others (ties: smaller index): (indices (n, k) int64, or int32 with int32=True, -1 padded; distances (n, k) float32, +inf padded, or None). algorithm: 0 auto, 1 kd-tree, 2 grid.
    """

def knn_query_f32(ref: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], query: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, max_radius: float, origin: object | None, threads: int, distances: bool = True, int32: bool = False) -> tuple:
    """
    Exact k nearest reference points of every query point: (indices (q, k) int64 or int32, -1 padded; distances (q, k) float32 or None).
    """

def knn_query_f64(ref: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], query: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, max_radius: float, origin: object | None, threads: int, distances: bool = True, int32: bool = False) -> tuple:
    """
    Exact k nearest reference points of every query point: (indices (q, k) int64 or int32, -1 padded; distances (q, k) float32 or None).
    """

def knn_graph_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, k_graph: int, max_radius: float, origin: object | None, threads: int, int32: bool, features: bool = False, edges32: bool = False) -> tuple:
    """
    One knn pass and the symmetric edges of its first k_graph columns: (indices (n, k), edges (E, 2) int64, or int32 with edges32=True); with features=True also linearity, planarity, scattering, verticality (n,), normals (n, 3) and eigenvalues (n, 3), float32.
    """

def knn_graph_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], k: int, k_graph: int, max_radius: float, origin: object | None, threads: int, int32: bool, features: bool = False, edges32: bool = False) -> tuple:
    """
    One knn pass and the symmetric edges of its first k_graph columns: (indices (n, k), edges (E, 2) int64, or int32 with edges32=True); with features=True also linearity, planarity, scattering, verticality (n,), normals (n, 3) and eigenvalues (n, 3), float32.
    """

def knn_edges(indices: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Unique undirected edges (E, 2) int64 (i < j, lexicographic order) of an (n, k) neighbour table; entries < 0 or equal to the row are ignored.
    """

def knn_edges_i32(indices: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Unique undirected edges (E, 2) int64 (i < j, lexicographic order) of an (n, k) neighbour table; entries < 0 or equal to the row are ignored.
    """

def rasterize_bev_f32_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], attrs: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], xmin: float, ymin: float, xmax: float, ymax: float, pixel_size: float, threads: int) -> tuple:
    """
    Bird's-eye-view raster of the points in [xmin, xmax] x [ymin, ymax]: (image (H, W, 3 + C) float32 of max z, min z, count and attribute means; pixel (n,) int64, row * W + col or -1 outside).
    """

def rasterize_bev_f32_f64(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], attrs: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], xmin: float, ymin: float, xmax: float, ymax: float, pixel_size: float, threads: int) -> tuple:
    """
    Bird's-eye-view raster of the points in [xmin, xmax] x [ymin, ymax]: (image (H, W, 3 + C) float32 of max z, min z, count and attribute means; pixel (n,) int64, row * W + col or -1 outside).
    """

def rasterize_bev_f64_f32(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], attrs: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], xmin: float, ymin: float, xmax: float, ymax: float, pixel_size: float, threads: int) -> tuple:
    """
    Bird's-eye-view raster of the points in [xmin, xmax] x [ymin, ymax]: (image (H, W, 3 + C) float32 of max z, min z, count and attribute means; pixel (n,) int64, row * W + col or -1 outside).
    """

def rasterize_bev_f64_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], attrs: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], xmin: float, ymin: float, xmax: float, ymax: float, pixel_size: float, threads: int) -> tuple:
    """
    Bird's-eye-view raster of the points in [xmin, xmax] x [ymin, ymax]: (image (H, W, 3 + C) float32 of max z, min z, count and attribute means; pixel (n,) int64, row * W + col or -1 outside).
    """

def point_bounds_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """((min x, y, z), (max x, y, z)) of the (n, 3) points, float64, exact."""

def point_bounds_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """((min x, y, z), (max x, y, z)) of the (n, 3) points, float64, exact."""

def height_over_ground_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], pixel: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], ground: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.float32]:
    """
    (n,) float32 max(z - ground[pixel], 0) in float64 (pixel -1: ground[0]; min z where the ground is not finite), as spatial.height_above_ground's numpy expression.
    """

def height_over_ground_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], pixel: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], ground: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.float32]:
    """
    (n,) float32 max(z - ground[pixel], 0) in float64 (pixel -1: ground[0]; min z where the ground is not finite), as spatial.height_above_ground's numpy expression.
    """

def bev_fill_holes(image: Annotated[NDArray[numpy.float32], dict(shape=(None, None, None), order='C', device='cpu', writable=False)], valid: Annotated[NDArray[numpy.uint8], dict(shape=(None, None), order='C', device='cpu', writable=False)], max_area: int, threads: int) -> tuple:
    """
    Fills empty 4-connected pixel regions of at most max_area pixels from the outside in: (image (H, W, C) float32, valid (H, W) uint8).
    """

def hillshade(z: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], valid: Annotated[NDArray[numpy.uint8], dict(shape=(None, None), order='C', device='cpu', writable=False)], pixel_size: float, azimuth: float, altitude: float, threads: int) -> NDArray[numpy.float32]:
    """
    Lambertian hillshade (H, W) float32 in [0, 1] of a height image where valid, 0 elsewhere.
    """

def bev_render(image: Annotated[NDArray[numpy.float32], dict(shape=(None, None, None), order='C', device='cpu', writable=False)], channels: Sequence[int], mode: int, fill: bool, max_area: int, pixel_size: float, azimuth: float, altitude: float, range_scale: float, threads: int) -> NDArray[numpy.uint8]:
    """
    8-bit RGB picture (H, W, 3) of a BEV raster; channels: the indices of max z, min z, count, intensity, red, green, blue (-1: absent); mode 0 hillshade, 1 colour.
    """

def lift_masks_i32(labels: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], pixel: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Per-point label (n,) int64 labels[pixel] of a label image (-1 for a negative pixel or label).
    """

def lift_masks_i64(labels: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], pixel: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Per-point label (n,) int64 labels[pixel] of a label image (-1 for a negative pixel or label).
    """

def split_components(edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], region: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], label: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    Connected components (n,) int64 of the edges joining nodes of equal region and label, numbered by smallest member node (-1 where region < 0).
    """

def merge_small(edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], region: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], label: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], min_size: int, threads: int) -> NDArray[numpy.int64]:
    """
    Regions of fewer than min_size nodes merged into the same-label neighbour region with the most connecting edges; (n,) int64 numbered by smallest member node.
    """

@overload
def cluster_superpoints_f32(edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], features: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], edge_weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, coarsen: float, threads: int) -> NDArray[numpy.int64]: ...

@overload
def cluster_superpoints_f32(edges: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], features: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], edge_weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, coarsen: float, threads: int) -> NDArray[numpy.int64]:
    """
    Greedy Ward-energy superpoints (n,) int64 of a graph (edges (E, 2) int64 or int32), numbered by smallest member node; empty weights / edge_weights mean all ones; coarsen 0: exact greedy, >= 1: parallel coarsening rounds first.
    """

@overload
def cluster_superpoints_f64(edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], features: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], edge_weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, coarsen: float, threads: int) -> NDArray[numpy.int64]: ...

@overload
def cluster_superpoints_f64(edges: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], features: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], edge_weights: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, coarsen: float, threads: int) -> NDArray[numpy.int64]:
    """
    Greedy Ward-energy superpoints (n,) int64 of a graph (edges (E, 2) int64 or int32), numbered by smallest member node; empty weights / edge_weights mean all ones; coarsen 0: exact greedy, >= 1: parallel coarsening rounds first.
    """

def cluster_grid_f32(image: Annotated[NDArray[numpy.float32], dict(shape=(None, None, None), order='C', device='cpu', writable=False)], mask: Annotated[NDArray[numpy.uint8], dict(shape=(None, None), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, threads: int) -> NDArray[numpy.int64]:
    """
    cluster_superpoints on the 4-connected pixel grid of an (H, W, C) image: (H, W) int64, -1 outside the mask (an empty (0, 0) mask: every pixel).
    """

def cluster_grid_f64(image: Annotated[NDArray[numpy.float64], dict(shape=(None, None, None), order='C', device='cpu', writable=False)], mask: Annotated[NDArray[numpy.uint8], dict(shape=(None, None), order='C', device='cpu', writable=False)], n_target: int, regularization: float, size_exponent: float, boundary_weight: float, boundary_exponent: float, threads: int) -> NDArray[numpy.int64]:
    """
    cluster_superpoints on the 4-connected pixel grid of an (H, W, C) image: (H, W) int64, -1 outside the mask (an empty (0, 0) mask: every pixel).
    """

def serialize(coords: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], batch: object | None, order: int, depth: int, threads: int) -> NDArray[numpy.int64]:
    """
    Space-filling-curve codes (n,) int64 of (n, 3) grid coordinates (order 0 z, 1 z-trans, 2 hilbert, 3 hilbert-trans); the batch index sits above the 3 * depth code bits.
    """

def submconv_f32(x: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], kmap: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], weight: Annotated[NDArray[numpy.float32], dict(shape=(None, None, None), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.float32]:
    """
    Submanifold sparse convolution (n_out, cout) float32: y_i = sum over k of weight[k]^T x[kmap[i, k]], absent entries (outside [0, n_in)) skipped.
    """

def kernel_map(coords: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], batch: object | None, kernel_size: int, dilation: int, threads: int) -> NDArray[numpy.int64]:
    """
    (n, kernel_size^3) int64: the row of the occupied cell at each kernel offset of every cell, -1 where absent.
    """

def downsample_map(coords: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], batch: object | None, stride: int, threads: int) -> tuple:
    """
    Parent cells floor(coords / stride): (parent (n,) int64 of every cell, parent_coords (p, 3) int64, parent_batch (p,) int64), parents in (batch, x, y, z) order.
    """

def geometric_features_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    Covariance features of each point's neighbourhood: (linearity, planarity, scattering, verticality (n,), normals (n, 3), eigenvalues (n, 3)), float32.
    """

def geometric_features_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    Covariance features of each point's neighbourhood: (linearity, planarity, scattering, verticality (n,), normals (n, 3), eigenvalues (n, 3)), float32.
    """

def geometric_features_f32_i32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    Covariance features of each point's neighbourhood: (linearity, planarity, scattering, verticality (n,), normals (n, 3), eigenvalues (n, 3)), float32.
    """

def geometric_features_f64_i32(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    Covariance features of each point's neighbourhood: (linearity, planarity, scattering, verticality (n,), normals (n, 3), eigenvalues (n, 3)), float32.
    """

def geometric_block_f32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int, columns: int = 7) -> NDArray[numpy.float32]:
    """
    Descriptor block (n, 7) float32 [linearity, planarity, scattering, verticality, |normal| (3)] of each point's neighbourhood (columns=4: the first four only): the values of geometric_features in one array.
    """

def geometric_block_f64(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int, columns: int = 7) -> NDArray[numpy.float32]:
    """
    Descriptor block (n, 7) float32 [linearity, planarity, scattering, verticality, |normal| (3)] of each point's neighbourhood (columns=4: the first four only): the values of geometric_features in one array.
    """

def geometric_block_f32_i32(xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int, columns: int = 7) -> NDArray[numpy.float32]:
    """
    Descriptor block (n, 7) float32 [linearity, planarity, scattering, verticality, |normal| (3)] of each point's neighbourhood (columns=4: the first four only): the values of geometric_features in one array.
    """

def geometric_block_f64_i32(xyz: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int, columns: int = 7) -> NDArray[numpy.float32]:
    """
    Descriptor block (n, 7) float32 [linearity, planarity, scattering, verticality, |normal| (3)] of each point's neighbourhood (columns=4: the first four only): the values of geometric_features in one array.
    """

def smooth_rows(values: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], rounds: int, threads: int) -> NDArray[numpy.float32]:
    """
    `rounds` passes of out[i] = (v[i] + sum of v[j] over the valid neighbours j) / (valid + 1): (n, c) float32; values: rows of any row stride.
    """

def smooth_rows_i32(values: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], rounds: int, threads: int) -> NDArray[numpy.float32]:
    """
    `rounds` passes of out[i] = (v[i] + sum of v[j] over the valid neighbours j) / (valid + 1): (n, c) float32; values: rows of any row stride.
    """

def smooth_rows_into(values: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], rounds: int, scale: Annotated[NDArray[numpy.float32], dict(shape=(None,), order='C', device='cpu', writable=False)], out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu')], threads: int) -> None:
    """
    smooth_rows with its last round times scale (c,) written into out (n, c): values and out rows of any row stride (columns of wider arrays), not overlapping.
    """

def smooth_rows_into_i32(values: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], rounds: int, scale: Annotated[NDArray[numpy.float32], dict(shape=(None,), order='C', device='cpu', writable=False)], out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu')], threads: int) -> None:
    """
    smooth_rows with its last round times scale (c,) written into out (n, c): values and out rows of any row stride (columns of wider arrays), not overlapping.
    """

def boundary_counts(labels: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], superpoints: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], tolerance: int, threads: int) -> tuple:
    """
    Boundary recall / precision counts (gt_transitions, gt_recalled, pred_transitions, pred_correct) over the directed edges, transitions dilated by `tolerance` hops.
    """

def oracle_counts(labels: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], superpoints: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    (correct, total, n_superpoints): labeled points carrying their superpoint's majority label, labeled points, distinct superpoints.
    """

def vccs(centroids: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], coords: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], normals: object | None, colors: object | None, voxel_resolution: float, seed_resolution: float, spatial_importance: float, normal_importance: float, color_importance: float, refine_iterations: int, threads: int) -> NDArray[numpy.int64]:
    """
    VCCS supervoxel label (m,) int64 of every voxel (centroids (m, 3) float64, integer coords (m, 3) int32), each supervoxel 26-connected.
    """

def voxel_adjacency(coords: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], threads: int) -> NDArray[numpy.int64]:
    """
    26-adjacency of integer voxel coordinates (m, 3) int32 as sorted undirected edges (E, 2) int64, i < j.
    """

def l0_partition(features: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], edges: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], edge_weights: object | None, node_weights: object | None, lam: float, min_components: int, threads: int) -> NDArray[numpy.int64]:
    """
    Greedy l0 (Potts) partition (n,) int64: adjacent components merge in increasing dF / W_AB while below lam, stopping at min_components.
    """

def hybrid_averages(eigen: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], eigen_s1: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], z_mean: float, neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], rows1_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu')], threads: int) -> NDArray[numpy.float32]:
    """
    Rounds 1 and 2 of neighbourhood averaging of [eigen (4), z - z_mean, (z - z_mean)^2] (smooth_rows' arithmetic), float32: round 1's rows into rows1_out (n, 6), round 2's rows returned (n, 6); round 1's eigen lanes from eigen_s1 (n, 4) unless it has 0 rows. eigen, eigen_s1, rows1_out: rows of any row stride (columns of wider arrays, in place).
    """

def hybrid_averages_i32(eigen: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], eigen_s1: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], z_mean: float, neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], rows1_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu')], threads: int) -> NDArray[numpy.float32]:
    """
    Rounds 1 and 2 of neighbourhood averaging of [eigen (4), z - z_mean, (z - z_mean)^2] (smooth_rows' arithmetic), float32: round 1's rows into rows1_out (n, 6), round 2's rows returned (n, 6); round 1's eigen lanes from eigen_s1 (n, 4) unless it has 0 rows. eigen, eigen_s1, rows1_out: rows of any row stride (columns of wider arrays, in place).
    """

def hybrid_third_round(rows1: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], rows2: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], z_mean: float, inv_voxel: float, neighbors: Annotated[NDArray[numpy.int64], dict(shape=(None, None), order='C', device='cpu', writable=False)], start: int, stop: int, eigen_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu')], eigen_col: int, steps_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu')], threads: int) -> None:
    """
    Round 3 of the averaging for the rows start .. stop - 1 (from rows2): its eigen-features into eigen_out's columns eigen_col .. eigen_col + 3 (row i - start), and steps_out[:, i - start] = per scale 1 (rows1 (n, 6), any row stride, read at those rows only), 3 the height-step arguments ((zc - mean_z) * inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel, float32.
    """

def hybrid_third_round_i32(rows1: Annotated[NDArray[numpy.float32], dict(shape=(None, None), device='cpu', writable=False)], rows2: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], xyz: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu', writable=False)], z_mean: float, inv_voxel: float, neighbors: Annotated[NDArray[numpy.int32], dict(shape=(None, None), order='C', device='cpu', writable=False)], start: int, stop: int, eigen_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu')], eigen_col: int, steps_out: Annotated[NDArray[numpy.float32], dict(shape=(None, None), order='C', device='cpu')], threads: int) -> None:
    """
    Round 3 of the averaging for the rows start .. stop - 1 (from rows2): its eigen-features into eigen_out's columns eigen_col .. eigen_col + 3 (row i - start), and steps_out[:, i - start] = per scale 1 (rows1 (n, 6), any row stride, read at those rows only), 3 the height-step arguments ((zc - mean_z) * inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel, float32.
    """

def encode_byte_layers(values: Annotated[NDArray[numpy.uint8], dict(shape=(None, None), order='C', device='cpu', writable=False)], contexts: object | None, chunk_starts: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], threads: int) -> tuple:
    """
    LASzip BYTE14 v3 layers of new extra bytes: values (n, m) uint8, contexts (n,) uint8 scanner channels or None, chunk_starts (chunks + 1,) int64 -> (data uint8, sizes (chunks, m) uint32).
    """
