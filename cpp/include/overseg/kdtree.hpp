// Exact kNN on a bucket kd-tree (knn algorithm 1, knn_query, and the queries the grid
// leaves open). Algorithm: leaves of at most kLeafSize points, built by median splits
// (std::nth_element on the total order (coordinate, point id)) along the widest axis of the
// cell; the subtree shape depends on the point count only, so both halves are built in
// parallel into preassigned preorder slots. Every node keeps the tight bounding box of its
// points and their smallest id. A self query scans its own leaf, then walks up the
// ancestors and searches each sibling subtree depth-first, nearer child first, skipping a
// subtree when its box distance and smallest id cannot beat the current k-th candidate
// under (d^2, id); external queries search from the root. Build O(N log N); a query
// O(log N + k) expected (Friedman, Bentley & Finkel 1977). The result is the unique exact
// top-k (see knn_rows.hpp), the same for any thread count.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/knn_features.hpp"
#include "overseg/knn_rows.hpp"

namespace overseg {
namespace knn_detail {

// Self kNN of all n points from their own leaves; rows go to out (and feat when set).
template <class T>
void kdtree_self_knn(const T* xyz, std::size_t n, const double* origin, std::size_t k, double r2,
                     const RowWriter& out, int threads, const FeatureSink<T>* feat);

// Self kNN of the points `open` only (searched from the root of a tree over all n points).
template <class T>
void kdtree_finish_open(const T* xyz, std::size_t n, const double* origin, const std::vector<std::uint32_t>& open,
                        std::size_t k, double r2, const RowWriter& out, int threads, const FeatureSink<T>* feat);

}  // namespace knn_detail
}  // namespace overseg
