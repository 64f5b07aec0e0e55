// Graph contraction of the clustering kernel's coarsening rounds: regions grouped into new
// regions become one node each, with the mass-weighted mean of the members' features, the
// summed mass, and one row listing every neighbouring new region once with the summed
// boundary weights. Algorithm: each thread packs its rows forward from the row capacity
// (summed member degrees) of its first row, summing duplicates through a per-thread
// position array over the new ids (no sort), then the packed blocks are moved into place.
// A row lists its neighbours in order of first appearance (members in id order, each
// member's row in order): the same for any thread count. Unit rows (the first round) count
// each boundary in its float weight directly (exact below 2^24, the value the double sum
// rounds to; larger rows take the double sums). O(m c + E) time; the pages between
// the threads' packed blocks are never touched (lower peak RSS, fewer page faults).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/cluster_adjacency.hpp"

namespace overseg {
namespace cluster_detail {

// The new regions of a round: members[member_off[R] .. member_off[R + 1]) are the old
// regions of new region R in increasing id order; row_cap[R] (prefix sums of the members'
// degrees, row_cap[count] the total) bounds where row R can start.
struct RegionGroups {
    std::size_t count = 0;
    std::vector<std::int32_t, NoInit<std::int32_t>> members;
    std::vector<std::size_t, NoInit<std::size_t>> member_off, row_cap;
};

// Contracts g (means mean (m, c), masses w or nullptr = all 1) along groups and new_id (old
// region -> new region) into out / out_mean / out_w (weighted rows; the buffers are reused).
template <class T>
void contract_regions(const RegionAdjacency& g, const T* mean, const double* w, std::size_t c,
                      const RegionGroups& groups, const RawVector<std::int32_t>& new_id, int threads,
                      RegionAdjacency& out, RawVector<T>& out_mean, RawVector<double>& out_w);

}  // namespace cluster_detail
}  // namespace overseg
