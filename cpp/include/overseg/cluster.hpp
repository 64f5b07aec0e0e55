// Superpoints by greedy graph agglomeration of a piecewise-constant (Ward /
// Mumford-Shah-like) energy.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct ClusterOptions {
    index_t n_target = 0;  // stop at this many regions (0 = no count target)
    double regularization = std::numeric_limits<double>::infinity();  // stop when the cheapest cost exceeds it
    double size_weight = 0.0;  // strength of the size-regularity factor
    double boundary_weight = 0.0;  // strength of the shared-boundary bonus
};

template <class T>
std::vector<index_t> cluster_superpoints(const index_t* edges, std::size_t e, const T* features, std::size_t n,
                                         std::size_t c, const double* weights, const double* edge_weights,
                                         const ClusterOptions& opt, int threads);

}  // namespace overseg
