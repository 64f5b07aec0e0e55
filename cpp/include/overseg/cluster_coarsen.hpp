// Parallel coarsening rounds of the clustering kernel (coarsen >= 1), run before the exact
// greedy (cluster_greedy.hpp). Each round works on a snapshot: every region computes its
// best partner (the greedy's key and tie-break, cluster_keys.hpp) in parallel and every
// mutual-best pair merges, then the graph is contracted (cluster_contract.hpp; region ids
// stay ordered by smallest member node). Mutual best pairs are the merges the greedy would
// also make first when keys only rise with merging (Ward's reducibility). Only pairs with
// key <= regularization merge, and, with a count target, key <= the (m - n_target) / m
// quantile of the m regions' best keys (the greedy takes its remaining m - n_target merges
// from the cheapest regions): without that global limit every area would coarsen at the
// same pace and cheap areas would end up over-split (+12 % Ward energy on segment()-like
// graphs). While >= 16 x n_target regions remain, an unmatched region whose best partner is
// matched also joins that pair (below the same limits): far fewer rounds, <= 1 % energy.
// Never below n_target (the cheapest pairs first). Rounds stop at coarsen x n_target
// regions, at < 1 % merges per round or when nothing merges. A round costs O(E c + m) and
// halves the region count or better on spatial graphs; every step is per region or in a
// fixed order, so the result is identical for any thread count. The first round on the
// unit rows of the input takes its best partners from the sorted edge list
// (cluster_edge_best.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/cluster.hpp"
#include "overseg/cluster_adjacency.hpp"
#include "overseg/cluster_edge_best.hpp"

namespace overseg {
namespace cluster_detail {

// Coarsens g (the graph of the n nodes, features (n, c), weights (n) or nullptr = all 1)
// in place. On return, g is the contracted graph in weighted rows and, when any round
// merged, mean / w hold its regions' means and masses and map the region of every node
// (map empty: nothing merged, g is the node graph). edges: the input edge list when g holds
// its unit rows (the first round then takes its best partners from the list,
// cluster_edge_best.hpp), else nullptr.
template <class T>
void coarsen_regions(RegionAdjacency& g, const T* features, const double* weights, std::size_t n, std::size_t c,
                     const ClusterOptions& opt, double w_ref, std::size_t target, int threads, const EdgeList* edges,
                     RawVector<T>& mean, RawVector<double>& w, RawVector<std::int32_t>& map);

}  // namespace cluster_detail
}  // namespace overseg
