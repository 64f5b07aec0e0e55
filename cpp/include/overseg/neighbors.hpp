// Exact k-nearest neighbours in 3-D.
// Self queries (knn), default algorithm: a uniform grid. The cell side s is chosen so that
// the cell of an average point holds about max(4, k/2) points (point-weighted occupancy
// sum(count^2)/N, estimated on a deterministic ~2^17-point subsample, a few secant steps
// on log s); the points are radix-sorted by cell key ((ix * ny + iy) * nz + iz), so the
// cells of one (x, y) column are contiguous, and columns are found through a dense table
// (or a hash when the (x, y) grid is much larger than N). Queries run cell by cell: the
// candidates of the 3x3x3 block are gathered once per cell, every query computes all its
// squared distances and keeps the top k under (d^2, id) (first under a bound guessed from
// the previous query, redone unbounded when fewer than k pass). A query is final once its
// k-th d^2 is strictly below the squared distance from the query to the outside of the
// searched block (shrunk by a margin far above the rounding of the cell bounds); else the
// block grows ring by ring, and queries still open after 16 rings (isolated outliers)
// finish on the kd-tree below. Cost O(N) expected for surface-like clouds (plus the sort).
// kd-tree (algorithm 1, knn_query, and the fallback): a bucket kd-tree (leaves of at
// most kLeafSize points) built by median splits (std::nth_element on the total order
// (coordinate, point id)) along the widest axis of the cell; every node keeps the tight
// bounding box of its points and their smallest id. A self query scans its own leaf, then
// walks up the ancestors and searches each sibling subtree depth-first, nearer child first,
// skipping a subtree when its box distance and smallest id cannot beat the current k-th
// candidate under the order (d^2, id). External queries (knn_query) search from the root.
// Build O(N log N); a query O(log N + k) expected (Friedman, Bentley & Finkel 1977).
// Both give the unique exact top-k with ties broken by the smaller id, so the result is
// the same for any algorithm, tree/grid shape and thread count.
// Distances are computed in double from the stored coordinates (float32 input is
// stored exactly; float64 input is recentred on `origin` in double), always as
// dx*dx + dy*dy + dz*dz in that order.
// Grid selection: the candidates within the bound are compacted (AVX2 when available),
// and when their d^2 all differ their order comes from a branch-free SIMD rank count
// (then (d^2, id) is the order of d^2); with a tie, insertion under (d^2, id).
// knn_edges symmetrises an (N, k) neighbour table into unique undirected edges
// (i < j) in lexicographic order: the partners j > i of node i are row i's entries above
// i (sorted per row, repeats dropped) merged with the rows j > i that list i while row i
// does not list j (found from row j by a search of row i, kept as (i, j) pairs produced in
// row order and stably radix-sorted by i); both passes run over a fixed chunking of the
// rows and write in place, so the result is independent of the thread count. O(N k^2)
// time (row searches), scratch about 32 bytes per one-way pair.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/features.hpp"

namespace overseg {

struct KnnResult {
    std::vector<index_t> indices;        // (n_query, k), -1 padding (empty when int32)
    std::vector<std::int32_t> indices32;  // (n_query, k) when KnnOptions::int32
    std::vector<float> distances;        // (n_query, k), +inf padding (empty without distances)
};

struct KnnOptions {
    bool distances = true;   // fill KnnResult::distances
    bool int32 = false;      // indices in KnnResult::indices32 (n < 2^31)
    int algorithm = 0;       // self knn: 0 auto, 1 kd-tree, 2 grid (open queries finish on the kd-tree)
    double cell_target = 0;  // grid: points per cell of an average point (0: max(4, k/2))
    bool features = false;   // knn_graph: also KnnGraph::features (geometric_features of the table)
};

// Neighbours of every point among the others (self excluded; duplicates of a point at
// distance 0 are neighbours). Only neighbours with d^2 <= max_radius^2 are returned.
// origin: 3 values subtracted (in double) before the points are stored, or nullptr.
template <class T>
KnnResult knn(const T* xyz, std::size_t n, std::size_t k, double max_radius, const double* origin,
              int threads, const KnnOptions& opt = {});

// Neighbours of each query point among the reference points (nothing excluded).
template <class T>
KnnResult knn_query(const T* ref, std::size_t n_ref, const T* query, std::size_t n_query, std::size_t k,
                    double max_radius, const double* origin, int threads, const KnnOptions& opt = {});

// Unique undirected edges {i, j}, i < j, of a neighbour table (entries < 0 or equal to
// the row are ignored; entries must be < n), sorted lexicographically. Returns (E*2).
// I: index_t or std::int32_t; row i is indices[i * stride, i * stride + k) (stride 0: k).
template <class I>
std::vector<index_t> knn_edges(const I* indices, std::size_t n, std::size_t k, int threads, std::size_t stride = 0);

struct KnnGraph {
    KnnResult knn;               // (n, k) table as requested by the options
    std::vector<index_t> edges;  // knn_edges of its first k_graph columns, (E*2)
    GeometricFeatures features;  // with KnnOptions::features: geometric_features(xyz, table), bit-identical
};

// One knn pass, then the symmetric edges of the first k_graph (<= k) columns of its table,
// read in place (no sliced copy). With opt.features, the geometric features of each row are
// computed as soon as the row is final (grid queries: from the coordinates in cell order of
// the candidates just scanned, in cache; rows finished on the kd-tree, or float64 input
// recentred on an origin: from xyz), with the offsets and summation order of
// geometric_features, so the result equals geometric_features(xyz, table) bit for bit.
template <class T>
KnnGraph knn_graph(const T* xyz, std::size_t n, std::size_t k, std::size_t k_graph, double max_radius,
                   const double* origin, int threads, const KnnOptions& opt = {});

}  // namespace overseg
