// Exact global greedy merging of the clustering kernel: the cheapest adjacent pair (under
// the order of cluster_keys.hpp) merges until `target` regions remain or the cheapest key
// exceeds the regularization. Every region keeps its best partner (smallest (key, min id,
// max id)) in an indexed 4-ary min-heap with one entry per region. After merging a and b
// (the merged region keeps the smaller id) its adjacency is rebuilt (stale ids resolved by
// union-find, duplicates summed through a scratch position array), its best partner
// recomputed, and each neighbour either compares its best against the new region or, when
// its best was a or b, rescans its own list. This is exactly the global greedy order, in
// O(E log E + sum over merges of d (C + log N)) where d is the merged region's number of
// neighbouring regions (bounded on spatial graphs when features include coordinates; a
// single region absorbing a whole scene would make it quadratic), O(N C + E) memory.
// Sequential merging: the result is identical for any thread count (threads only compute
// the initial best partners).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/cluster.hpp"
#include "overseg/cluster_adjacency.hpp"

namespace overseg {
namespace cluster_detail {

// Greedy on m regions (graph g, means mean (m, c), masses w (m)); returns the root region
// (the smallest original id of its final region) of every region.
template <class T>
std::vector<std::int32_t> greedy_merge(RegionAdjacency&& g, std::vector<T>&& mean, std::vector<double>&& w,
                                       std::size_t c, const ClusterOptions& opt, double w_ref, std::size_t target,
                                       int threads);

}  // namespace cluster_detail
}  // namespace overseg
