// Software prefetch for the kernels' indexed gathers (neighbour rows, region ids, voxel
// members): the address an access will need a few iterations ahead is requested now, so
// the cache miss overlaps the work in between instead of stalling it. A prefetch is only a
// hint (it never faults and changes no value), so results are bit-identical with or
// without it. Cost O(1) per call; compiled out on compilers without __builtin_prefetch.
// Distances in use: 16 entries ahead for rows stored contiguously (adjacency rows, sorted
// point orders), 2 rows ahead for per-row neighbour lists (k ids -> k prefetches).
#pragma once

#include <cstddef>

namespace overseg {

// Write intent 0 (read) or 1 (write); locality 3: keep in every cache level.
template <int Write>
inline void prefetch(const void* p) {
#if defined(__GNUC__) || defined(__clang__)
    __builtin_prefetch(p, Write, 3);
#else
    (void)p;
#endif
}

inline void prefetch_read(const void* p) { prefetch<0>(p); }
inline void prefetch_write(const void* p) { prefetch<1>(p); }

// Prefetches the rows base[v * width] of the ids v in ids[0, k) that lie in [0, n).
template <class V, class I>
inline void prefetch_rows(const V* base, std::size_t width, std::size_t n, const I* ids, std::size_t k) {
    for (std::size_t j = 0; j < k; ++j) {
        const I v = ids[j];
        if (v >= 0 && static_cast<std::size_t>(v) < n) prefetch_read(base + static_cast<std::size_t>(v) * width);
    }
}

}  // namespace overseg
