// Neighbour maps for sparse convolution on occupied grid cells.
// kernel_map: for each cell and each offset of a K^3 kernel (lexicographic dx, dy, dz in
// -r..r, times the dilation) the index of the occupied cell there, -1 when absent
// (submanifold: outputs only at existing cells). Cells (batch, x, y, z) are packed into a
// 63-bit key and radix-sorted; since packing is linear while coordinates stay in range,
// the first query key of each (dx, dy) kernel column increases along the sorted cells, so
// one galloping pointer per column finds it (a K^2-way merge join instead of K^3 random
// hash probes: near-sequential memory access) and the column's K taps follow as
// consecutive keys. O(N * K^3) time, 12 bytes per cell of scratch. A duplicated
// cell maps to its smallest row index. Chunks are fixed by N, results independent of
// the thread count.
// downsample_map: parent cell floor(c / stride) per cell, unique parents sorted
// lexicographically by (batch, x, y, z) via a stable radix sort, O(N) per radix digit.
// submconv: the convolution itself on that map, gathering only present neighbours.
// Reference: B. Graham, M. Engelcke, L. van der Maaten, "3D Semantic Segmentation with
// Submanifold Sparse Convolutional Networks", CVPR 2018.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

// coords: (n,3) row-major; batch: (n,) >= 0 or nullptr. kernel_size odd >= 1, dilation >= 1.
// Returns (n, kernel_size^3) row-major.
std::vector<index_t> kernel_map(const index_t* coords, std::size_t n, const index_t* batch, int kernel_size,
                                int dilation, int threads);

// submconv: submanifold sparse convolution y_i = sum_k W_k^T x_{kmap[i,k]} over the
// *present* neighbours only (an entry outside [0, n_in) is absent and skipped, so both the
// -1 of kernel_map and a "V = padding row" convention work). x (n_in, cin), kmap (n_out,
// kv), weight (kv, cin, cout), all row-major; out (n_out, cout) is overwritten. Cost
// O(pairs * cin * cout) with no gathered copy; rows are independent, so the result does
// not depend on the thread count (per row: offsets in order, then input channels).
void submconv(const float* x, std::size_t n_in, std::size_t cin, const index_t* kmap, std::size_t n_out,
              std::size_t kv, const float* weight, std::size_t cout, float* out, int threads);

struct DownsampleMap {
    std::vector<index_t> parent;         // (n,) parent id of each cell
    std::vector<index_t> parent_coords;  // (p,3) floor(coords / stride)
    std::vector<index_t> parent_batch;   // (p,)
};

DownsampleMap downsample_map(const index_t* coords, std::size_t n, const index_t* batch, index_t stride,
                             int threads);

}  // namespace overseg
