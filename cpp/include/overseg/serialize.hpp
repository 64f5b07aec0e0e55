// Space-filling-curve serialization of integer grid coordinates (PointTransformerV3).
// Orders: "z" (Morton: bit interleave with x most significant in each 3-bit group),
// "z-trans" (Morton of (y, x, z)), "hilbert" (3-D Hilbert curve by Skilling's transpose
// algorithm, J. Skilling, "Programming the Hilbert curve", AIP Conf. Proc. 707, 2004),
// "hilbert-trans" (Hilbert of (y, x, z)). A code uses 3*depth bits; the batch index sits
// in the bits above them, so sorting codes groups points by batch first.
// O(N * depth) time, no scratch memory; each point is independent, so the result is the
// same for any thread count.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

enum class CurveOrder : int { Z = 0, ZTrans = 1, Hilbert = 2, HilbertTrans = 3 };

constexpr int kMaxSerializeDepth = 21;  // 3 * 21 = 63 bits

// Morton code of one cell (each coordinate < 2^depth).
std::uint64_t morton3(std::uint64_t x, std::uint64_t y, std::uint64_t z);
// Hilbert index of one cell on the 2^depth grid (Skilling's algorithm).
std::uint64_t hilbert3(std::uint64_t x, std::uint64_t y, std::uint64_t z, int depth);

// coords: (n,3) row-major, each value in [0, 2^depth). batch: (n,) values >= 0 or nullptr.
// Throws std::invalid_argument when a value is out of range or the code would need more
// than 63 bits.
std::vector<index_t> serialize(const index_t* coords, std::size_t n, const index_t* batch, CurveOrder order,
                               int depth, int threads);

}  // namespace overseg
