// Exact k-nearest neighbours in 3-D.
// Algorithm: a bucket kd-tree (leaves of at most kLeafSize points) built by median
// splits (std::nth_element on the total order (coordinate, point id)) along the widest
// axis of the cell; every node keeps the tight bounding box of its points and their
// smallest id. A self query scans its own leaf, then walks up the ancestors and searches
// each sibling subtree depth-first, nearer child first, skipping a subtree when its box
// distance and smallest id cannot beat the current k-th candidate under the order
// (d^2, id); so the answer is the unique exact top-k with ties broken by the smaller id,
// for any tree shape and any thread count. Self queries run leaf by leaf in tree order,
// so the data a query touches is mostly in cache; external queries (knn_query) search
// from the root.
// Cost: build O(N log N); a query O(log N + k) expected for clouds without huge
// degeneracies (cf. Friedman, Bentley & Finkel 1977; Arya & Mount 1993). Memory: one
// (x, y, z, id) copy of the points in tree order plus ~2N/kLeafSize nodes.
// Distances are computed in double from the stored coordinates (float32 input is
// stored exactly; float64 input is recentred on `origin` in double).
// knn_edges symmetrises an (N, k) neighbour table into unique undirected edges
// (i < j) in lexicographic order: O(N k) time via a reverse-adjacency bucket pass.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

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
};

// One knn pass, then the symmetric edges of the first k_graph (<= k) columns of its table,
// read in place (no sliced copy).
template <class T>
KnnGraph knn_graph(const T* xyz, std::size_t n, std::size_t k, std::size_t k_graph, double max_radius,
                   const double* origin, int threads, const KnnOptions& opt = {});

}  // namespace overseg
