// Best partners of the first coarsening round straight from the sorted edge list: when the
// input graph is in the form of symmetric_edges (u < v, strictly increasing, no edge
// weights: the unit rows of cluster_adjacency.hpp), every node's best partner (smallest
// (key, lo, hi), the order of cluster_keys.hpp) is found with one key per undirected edge
// instead of one per row entry (half the key computations, and the mean of u is read in
// order). Algorithm: P edge ranges that own whole runs of u, each owning the nodes from its
// first u up to the next range's first u; an edge updates both endpoints, an endpoint v
// owned by a later range goes to a short per-range spill list (only edges that cross a
// range boundary) applied after the join. The best partner is the minimum under a total
// order, so it does not depend on the order of the updates: the same result as the row scan
// of cluster_coarsen.cpp for any thread count. O(E c / P) time, O(spill) extra memory.
#pragma once

#include <cstddef>
#include <cstdint>

#include "overseg/cluster.hpp"

namespace overseg {
namespace cluster_detail {

// The input edge list of cluster_superpoints (one of the two pointers set).
struct EdgeList {
    const std::int32_t* e32 = nullptr;
    const index_t* e64 = nullptr;
    std::size_t e = 0;
};

// best[i], bkey[i] for the n nodes (features (n, c), weights (n) or nullptr = all 1):
// the best partner (-1: none) and its key. edges: sorted unique pairs u < v.
template <class T>
void edge_best_partners(const EdgeList& edges, const T* features, const double* weights, std::size_t n,
                        std::size_t c, const ClusterOptions& opt, double w_ref, int threads, std::int32_t* best,
                        double* bkey);

}  // namespace cluster_detail
}  // namespace overseg
