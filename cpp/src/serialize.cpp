#include "overseg/serialize.hpp"

#include <string>


namespace overseg {

namespace {

// Spreads the low 21 bits of v so that bit i lands at bit 3i.
inline std::uint64_t spread3(std::uint64_t v) {
    v &= 0x1fffffULL;
    v = (v | (v << 32)) & 0x1f00000000ffffULL;
    v = (v | (v << 16)) & 0x1f0000ff0000ffULL;
    v = (v | (v << 8)) & 0x100f00f00f00f00fULL;
    v = (v | (v << 4)) & 0x10c30c30c30c30c3ULL;
    v = (v | (v << 2)) & 0x1249249249249249ULL;
    return v;
}

}  // namespace

std::uint64_t morton3(std::uint64_t x, std::uint64_t y, std::uint64_t z) {
    return (spread3(x) << 2) | (spread3(y) << 1) | spread3(z);
}

std::uint64_t hilbert3(std::uint64_t x, std::uint64_t y, std::uint64_t z, int depth) {
    if (depth <= 0) return 0;
    std::uint64_t X[3] = {x, y, z};
    const std::uint64_t M = std::uint64_t(1) << (depth - 1);
    // Inverse undo: walk the levels from the top, reflecting/exchanging lower bits.
    // Branch-free: the bits are data-dependent, so branches would mispredict half the time.
    for (std::uint64_t Q = M; Q > 1; Q >>= 1) {
        const std::uint64_t P = Q - 1;
        for (int i = 0; i < 3; ++i) {
            const std::uint64_t set = std::uint64_t(0) - ((X[i] & Q) != 0);  // all ones if bit set
            X[0] ^= P & set;                                                  // invert
            const std::uint64_t t = (X[0] ^ X[i]) & P & ~set;                 // exchange
            X[0] ^= t;
            X[i] ^= t;
        }
    }
    // Gray encode.
    X[1] ^= X[0];
    X[2] ^= X[1];
    std::uint64_t t = 0;
    for (std::uint64_t Q = M; Q > 1; Q >>= 1) t ^= (Q - 1) & (std::uint64_t(0) - ((X[2] & Q) != 0));
    for (auto& v : X) v ^= t;
    // The transpose holds the index bits axis-interleaved, X[0] most significant.
    return morton3(X[0], X[1], X[2]);
}

std::vector<index_t> serialize(const index_t* coords, std::size_t n, const index_t* batch, CurveOrder order,
                               int depth, int threads) {
    require(depth >= 1 && depth <= kMaxSerializeDepth,
            "depth must be between 1 and " + std::to_string(kMaxSerializeDepth) + ", got " + std::to_string(depth));
    std::vector<index_t> out(n);
    if (n == 0) return out;
    const index_t limit = index_t(1) << depth;
    const int shift = 3 * depth;
    const index_t batch_limit = shift >= 63 ? 1 : (index_t(1) << (63 - shift));
    const bool trans = order == CurveOrder::ZTrans || order == CurveOrder::HilbertTrans;
    const bool hilbert = order == CurveOrder::Hilbert || order == CurveOrder::HilbertTrans;
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const index_t* c = coords + i * 3;
            for (int a = 0; a < 3; ++a)
                if (c[a] < 0 || c[a] >= limit)
                    throw std::invalid_argument("grid_coords: row " + std::to_string(i) + " has value " +
                                                       std::to_string(c[a]) + " outside [0, 2^" +
                                                       std::to_string(depth) + ")");
            std::uint64_t x = static_cast<std::uint64_t>(trans ? c[1] : c[0]);
            std::uint64_t y = static_cast<std::uint64_t>(trans ? c[0] : c[1]);
            std::uint64_t z = static_cast<std::uint64_t>(c[2]);
            std::uint64_t code = hilbert ? hilbert3(x, y, z, depth) : morton3(x, y, z);
            if (batch) {
                const index_t bi = batch[i];
                if (bi < 0 || bi >= batch_limit)
                    throw std::invalid_argument("batch: row " + std::to_string(i) + " has value " +
                                                         std::to_string(bi) + " outside [0, 2^" +
                                                         std::to_string(63 - shift) + ") for depth " +
                                                         std::to_string(depth));
                code |= static_cast<std::uint64_t>(bi) << shift;
            }
            out[i] = static_cast<index_t>(code);
        }
    });
    return out;
}

}  // namespace overseg
