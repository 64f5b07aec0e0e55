// Oversegmentation metrics of SSP (Landrieu & Boussaha, CVPR 2019) and SPCNet
// (Lu et al., 2025) with exact set semantics.
// boundary_metrics: over a directed edge list restricted to edges whose two endpoints are
// labeled (label >= 0), GT = edges whose endpoints have different labels, Pred = edges
// whose endpoints are in different superpoints. dilate_t(T) = edges with an endpoint in
// N_t(T), where N_1(T) = endpoints of T and N_{k+1} = N_k plus the neighbours of N_k over
// the same (labeled) edges; dilate_0(T) = T. Counts |GT|, |GT ∩ dilate_t(Pred)|, |Pred|,
// |Pred ∩ dilate_t(GT)|. O(E * t) with one node bitmap per side; integer counts, so the
// result does not depend on the thread count.
// oracle_accuracy: each superpoint takes the most frequent label among its labeled points
// (ties -> smaller label); counts labeled points that carry their superpoint's label.
// One radix sort of (superpoint, label) keys, O(N) per digit.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct BoundaryCounts {
    index_t gt_transitions = 0, gt_recalled = 0, pred_transitions = 0, pred_correct = 0;
};

// labels (n,) >= -1, superpoints (n,), edges (e,2) row-major with ids in [0, n).
BoundaryCounts boundary_counts(const index_t* labels, const index_t* superpoints, std::size_t n,
                               const index_t* edges, std::size_t e, int tolerance, int threads);

struct OracleCounts {
    index_t correct = 0, total = 0, n_superpoints = 0;
};

// n_superpoints: distinct superpoint ids over all points (labeled or not).
OracleCounts oracle_counts(const index_t* labels, const index_t* superpoints, std::size_t n, int threads);

}  // namespace overseg
