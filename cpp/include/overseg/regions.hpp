// Region refinement on a node graph: splitting regions into connected, label-pure
// pieces and merging regions that are too small into a neighbour of the same label.
//
// split_components: union-find (path halving + union by size) over the edges whose two
//   endpoints share region and label; components renumbered 0..K-1 by smallest member
//   node id. O(E alpha(N) + N). Reference: scipy.sparse.csgraph.connected_components on
//   the filtered edges.
// merge_small: region adjacency counted from the edges (duplicates count, self-loops and
//   edges to region -1 ignored); small regions (fewer than min_size nodes) are processed in
//   ascending (size, id) order through a binary heap with lazy invalidation. Each is merged
//   into the same-label adjacent region with the most connecting edges (ties: larger region,
//   then smaller id); the target grows and, while still small, is processed again. A small
//   region without a same-label neighbour stays. Adjacency lists are merged smaller-into-
//   larger and deduplicated lazily, so the whole run is O(E log E).
// Both are sequential where order matters and give the same output for any thread count.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

// edges: (e,2) row-major node ids in [0,n). region, label: (n,), region -1 = none.
std::vector<index_t> split_components(const index_t* edges, std::size_t e, const index_t* region,
                                      const index_t* label, std::size_t n, int threads);

// Region label = most frequent label among its nodes (ties -> smallest label; -1 is a label
// value like any other). Output renumbered 0..K-1 by smallest member node id.
std::vector<index_t> merge_small(const index_t* edges, std::size_t e, const index_t* region,
                                 const index_t* label, std::size_t n, index_t min_size, int threads);

// Renumbers ids (>= 0; negative -> -1) to 0..K-1 in order of smallest member index.
// Returns K. Out: std::vector<index_t> or RawVector<index_t>.
template <class Out>
index_t renumber_by_first(const index_t* ids, std::size_t n, Out& out);

}  // namespace overseg
