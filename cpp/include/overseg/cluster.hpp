// Superpoints by greedy graph agglomeration of a piecewise-constant (Ward /
// Mumford-Shah-like) energy.
//
// Every node starts as its own region with mass w_i (weights, default 1) and feature
// vector f_i. Merging adjacent regions a and b raises the within-region squared error
// sum_i w_i ||f_i - mu_region||^2 by
//     dH(a, b) = w_a w_b / (w_a + w_b) * ||mu_a - mu_b||^2          (Ward's criterion)
// and the merge order key is
//     key(a, b) = dH(a, b) * ((w_a + w_b) / w_ref)^size_exponent / s_ab^boundary_exponent
//                 - boundary_weight * s_ab
// where w_ref = W / n_target (the mean superpoint mass; W / n when no target is given),
// and s_ab is the summed weight of the edges joining a and b (a boundary-length term:
// removing a long shared boundary is rewarded, as in the Potts / Mumford-Shah energy).
// The cheapest adjacent pair is merged until n_target regions remain or the cheapest key
// exceeds `regularization`; only graph neighbours merge, so every region is connected.
// Connected components are never merged, so their number is a floor on the count.
//
// Implementation, one file per stage: the region adjacency of the input graph
// (cluster_adjacency.hpp, O(n + E)); with coarsen >= 1, parallel rounds in which every
// mutual-best pair merges and the graph is contracted (cluster_coarsen.hpp,
// cluster_contract.hpp; O(E c) per round); then the exact global greedy with an indexed
// heap of every region's best partner (cluster_greedy.hpp; O(E log E + sum over merges of
// d (C + log N)) for d neighbouring regions of the merged one). Keys and their tie-break
// order: cluster_keys.hpp. Every step is per region or in a fixed order: the result is
// identical for any thread count.
// References: J. H. Ward (1963) hierarchical grouping; Mumford & Shah (1989);
// Guinard & Landrieu (2017) / EZ-SP greedy l0 partitions.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

struct ClusterOptions {
    index_t n_target = 0;  // stop at this many regions (0 = no count target)
    double regularization = std::numeric_limits<double>::infinity();  // stop when the cheapest key exceeds it
    double size_exponent = 0.0;    // size-regularity exponent (0 = plain Ward)
    double boundary_weight = 0.0;  // reward per unit of removed shared boundary
    double boundary_exponent = 0.0;  // key divided by s_ab^boundary_exponent (1 = SPG-like ratio order)
    // 0: exact global greedy from the first merge. >= 1: parallel coarsening rounds first
    // (mutual-best pairs merge, see cluster_coarsen.hpp) until at most coarsen x n_target regions remain
    // (with a regularization only: until a round merges < 1 % of the regions), then the
    // exact greedy on the contracted graph.
    double coarsen = 0.0;
};

// edges: (e,2) node ids in [0,n) (direction, duplicates and self-loops are fine), int32 or
// int64 (I = std::int32_t reads int32 edges without a widened copy; same result);
// features: (n,c) row-major; weights: (n,) positive or nullptr (all 1);
// edge_weights: (e,) non-negative or nullptr (all 1). Returns ids 0..S-1 numbered by
// smallest member node (a RawVector: its pages are first touched by the threads that fill it).
template <class T, class I = index_t>
RawVector<index_t> cluster_superpoints(const I* edges, std::size_t e, const T* features, std::size_t n,
                                         std::size_t c, const double* weights, const double* edge_weights,
                                         const ClusterOptions& opt, int threads);

// The same on the 4-connected grid of an (h, w, c) image; mask (h*w) of 0/1 or nullptr
// (all pixels). Returns (h*w) ids, -1 outside the mask.
template <class T>
std::vector<index_t> cluster_grid(const T* image, std::size_t h, std::size_t w, std::size_t c,
                                  const std::uint8_t* mask, const ClusterOptions& opt, int threads);

}  // namespace overseg
