// Exact k-nearest neighbours in 3-D: the public entry points of the kNN kernels.
// Self queries (knn) run on a uniform grid by default (knn_grid.hpp; O(N) expected on
// surface-like clouds), with the few queries the grid leaves open, and algorithm 1, on a
// bucket kd-tree (kdtree.hpp; build O(N log N), query O(log N + k)); external queries
// (knn_query) use the kd-tree. Both give the unique exact top-k under (d^2, id), ties
// broken by the smaller id (knn_rows.hpp), so the result is the same for any algorithm,
// tree/grid shape and thread count. The grid's distance, compaction and rank kernels are
// SIMD with run-time dispatch (knn_simd.hpp). knn_graph fuses the query with the
// geometric features of every row (knn_features.hpp) and the edge symmetrisation
// (knn_edges.hpp, O(N k^2)).
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/features.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

// RawVector: filled by the threads (make_result), no serial zeroing first.
struct KnnResult {
    RawVector<index_t> indices;        // (n_query, k), -1 padding (empty when int32)
    RawVector<std::int32_t> indices32;  // (n_query, k) when KnnOptions::int32
    RawVector<float> distances;        // (n_query, k), +inf padding (empty without distances)
};

struct KnnOptions {
    bool distances = true;   // fill KnnResult::distances
    bool int32 = false;      // indices in KnnResult::indices32 (n < 2^31)
    int algorithm = 0;       // self knn: 0 auto, 1 kd-tree, 2 grid (open queries finish on the kd-tree)
    double cell_target = 0;  // grid: points per cell of an average point (0: max(4, k/2))
    bool features = false;   // knn_graph: also KnnGraph::features (geometric_features of the table)
    bool edges32 = false;    // knn_graph: the edges in KnnGraph::edges32 (n < 2^31)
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
// The pairs are written by the threads (RawVector: no serial zeroing of the output first).
template <class I>
RawVector<index_t> knn_edges(const I* indices, std::size_t n, std::size_t k, int threads, std::size_t stride = 0);

// knn_edges written as int32 (n < 2^31): the same pairs at half the memory.
template <class I>
RawVector<std::int32_t> knn_edges32(const I* indices, std::size_t n, std::size_t k, int threads,
                                      std::size_t stride = 0);

struct KnnGraph {
    KnnResult knn;               // (n, k) table as requested by the options
    RawVector<index_t> edges;  // knn_edges of its first k_graph columns, (E*2)
    RawVector<std::int32_t> edges32;  // the same as int32 when KnnOptions::edges32 (edges empty)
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
