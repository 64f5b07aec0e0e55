// Per-axis bounds of n 3-D points over the threads: one (min, max) per chunk, then the
// extremes of those. Minima and maxima are exact, so the result is the same for any split.
#pragma once

#include <algorithm>
#include <cstddef>
#include <limits>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

// coord(i, a): coordinate a of point i as a double. lo = +inf and hi = -inf when n == 0.
template <class Coord>
void bounds_of(std::size_t n, int threads, Coord&& coord, double lo[3], double hi[3]) {
    const int t = n < 65536 ? 1 : resolve_threads(threads);
    constexpr double kInf = std::numeric_limits<double>::infinity();
    std::vector<double> part(static_cast<std::size_t>(t) * 6);
    for (int c = 0; c < t; ++c)
        for (int a = 0; a < 3; ++a) {
            part[c * 6 + a] = kInf;
            part[c * 6 + 3 + a] = -kInf;
        }
    parallel_chunks(n, static_cast<std::size_t>(t), t, [&](std::size_t b, std::size_t e, std::size_t c) {
        double* p = part.data() + c * 6;
        for (std::size_t i = b; i < e; ++i)
            for (int a = 0; a < 3; ++a) {
                const double v = coord(i, a);
                p[a] = std::min(p[a], v);
                p[3 + a] = std::max(p[3 + a], v);
            }
    });
    for (int a = 0; a < 3; ++a) {
        lo[a] = kInf;
        hi[a] = -kInf;
        for (int c = 0; c < t; ++c) {
            lo[a] = std::min(lo[a], part[c * 6 + a]);
            hi[a] = std::max(hi[a], part[c * 6 + 3 + a]);
        }
    }
}

}  // namespace overseg
