// Compressed sparse rows: the neighbours of node i are targets[offsets[i] .. offsets[i + 1]).
// The plain graph layout of the kernels (O(n + E) memory, O(1) access to a row). The
// clustering kernel keeps its own weighted, mutable variant (RegionAdjacency in
// cluster_adjacency.hpp).
#pragma once

#include <cstddef>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct Csr {
    std::vector<index_t> offsets;  // (n + 1), offsets[0] = 0
    std::vector<index_t> targets;  // (offsets[n])
    std::size_t rows() const { return offsets.empty() ? 0 : offsets.size() - 1; }
    std::size_t degree(std::size_t i) const { return static_cast<std::size_t>(offsets[i + 1] - offsets[i]); }
};

}  // namespace overseg
