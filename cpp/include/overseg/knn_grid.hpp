// Exact self kNN on a uniform grid (knn's default algorithm). The cell side s is chosen
// so that the cell of an average point holds about cell_target points (point-weighted
// occupancy sum(count^2)/N, estimated on a deterministic ~2^17-point subsample, a few
// secant steps on log s); the points are radix-sorted by cell key ((ix * ny + iy) * nz + iz;
// 32-bit keys when the grid has at most 2^32 cells, else 64-bit),
// so the cells of one (x, y) column are contiguous, and columns are found through a dense
// table (or a hash when the (x, y) grid is much larger than N). Queries run cell by cell:
// the candidates of the 3x3x3 block are gathered once per cell, every query computes all
// its squared distances (knn_simd.hpp) and keeps the top k under (d^2, id), first under a
// bound guessed from the previous query, redone unbounded when fewer than k pass. A query
// is final once its k-th d^2 is strictly below the squared distance from the query to the
// outside of the searched block (shrunk by a margin far above the rounding of the cell
// bounds); else the block grows ring by ring, and queries still open after 16 rings
// (isolated outliers) are returned for the kd-tree. Cost O(N) expected for surface-like
// clouds (plus the sort); the result is the unique exact top-k (knn_rows.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/knn_features.hpp"
#include "overseg/knn_rows.hpp"

namespace overseg {
namespace knn_detail {

// Self kNN of the n points (n >= 2); rows go to out (and feat when set). Returns the
// ids of the queries left open, to be finished by kdtree_finish_open.
template <class T>
std::vector<std::uint32_t> grid_self_knn(const T* xyz, std::size_t n, const double* origin, double cell_target,
                                         std::size_t k, double r2, const RowWriter& out, int threads,
                                         const FeatureSink<T>* feat);

}  // namespace knn_detail
}  // namespace overseg
