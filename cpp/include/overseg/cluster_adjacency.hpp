// Region adjacency of the clustering kernel: the symmetric rows of a graph whose nodes are
// regions, each neighbour with the summed weight of the edges joining the two regions
// (the shared boundary s_ab of the merge key). Compressed rows, region r's neighbours at
// adj[off[r] .. off[r + 1]); "unit" rows store ids only while every weight is 1 (half the
// memory). Built from an edge list by build_region_adjacency: input already in the form of
// symmetric_edges (u < v, strictly increasing, no edge weights) is counting-sorted into rows
// in parallel in O(n + E); any other input is radix-sorted by (min, max) pair and
// duplicates are summed, O(E) passes over 32 + log2(n) key bits. Rows list the neighbours
// in increasing id order, independent of the thread count.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {
namespace cluster_detail {

// One neighbour of a region.
struct Nbr {
    std::int32_t id;
    float w;  // summed weight of the edges to that region
};

// the rows are written right after, in parallel: no serial zeroing pass (no_init.hpp)
using overseg::NoInit;

struct RegionAdjacency {
    std::vector<std::size_t, NoInit<std::size_t>> off;
    std::vector<Nbr, NoInit<Nbr>> adj;
    // unit: rows hold ids only (every boundary weight 1), half the memory of adj
    bool unit = false;
    std::vector<std::int32_t, NoInit<std::int32_t>> ids;
    // unit rows -> weighted rows (same order)
    void to_weighted() {
        if (!unit) return;
        adj.resize(ids.size());
        for (std::size_t q = 0; q < ids.size(); ++q) adj[q] = {ids[q], 1.0f};
        decltype(ids)().swap(ids);
        unit = false;
    }
};

// Unique undirected edges (u < v, duplicates summed) as symmetric rows. With allow_unit,
// input in symmetric_edges form gives unit rows (ids only). Also checks the ids are in [0, n).
template <class I>
RegionAdjacency build_region_adjacency(const I* edges, std::size_t e, const double* edge_weights, std::size_t n,
                                       int threads, bool allow_unit);

}  // namespace cluster_detail
}  // namespace overseg
