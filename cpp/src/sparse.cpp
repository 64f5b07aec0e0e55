#include "overseg/sparse.hpp"

#include <algorithm>
#include <limits>
#include <string>

#include "overseg/radix.hpp"

namespace overseg {

namespace {

// Per-axis packing of (batch, x, y, z) into one key; x, y, z relative to their minima.
struct Packer {
    index_t lo[3] = {0, 0, 0};
    index_t hi[3] = {-1, -1, -1};
    int bits[3] = {0, 0, 0};
    int batch_bits = 0;
    int total_bits = 0;

    std::uint64_t pack(index_t b, index_t x, index_t y, index_t z) const {
        std::uint64_t k = static_cast<std::uint64_t>(b);
        k = (k << bits[0]) | static_cast<std::uint64_t>(x - lo[0]);
        k = (k << bits[1]) | static_cast<std::uint64_t>(y - lo[1]);
        k = (k << bits[2]) | static_cast<std::uint64_t>(z - lo[2]);
        return k;
    }
    bool inside(index_t x, index_t y, index_t z) const {
        return x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1] && z >= lo[2] && z <= hi[2];
    }
};

// Range of coords (per axis) and batch in a deterministic parallel reduction.
Packer make_packer(const index_t* coords, std::size_t n, const index_t* batch, int threads,
                   const char* what) {
    const int t = resolve_threads(threads);
    const std::size_t chunks = static_cast<std::size_t>(t);
    std::vector<index_t> part(chunks * 7);
    for (std::size_t c = 0; c < chunks; ++c)
        for (int a = 0; a < 3; ++a) {
            part[c * 7 + a] = std::numeric_limits<index_t>::max();
            part[c * 7 + 3 + a] = std::numeric_limits<index_t>::min();
            part[c * 7 + 6] = 0;
        }
    std::vector<std::size_t> bad_batch(chunks, n);
    parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
        index_t* p = part.data() + c * 7;
        for (std::size_t i = b; i < e; ++i) {
            for (int a = 0; a < 3; ++a) {
                p[a] = std::min(p[a], coords[i * 3 + a]);
                p[3 + a] = std::max(p[3 + a], coords[i * 3 + a]);
            }
            if (batch) {
                if (batch[i] < 0 && bad_batch[c] == n) bad_batch[c] = i;
                p[6] = std::max(p[6], batch[i]);
            }
        }
    });
    for (std::size_t c = 0; c < chunks; ++c)
        if (bad_batch[c] != n)
            throw std::invalid_argument("batch: row " + std::to_string(bad_batch[c]) + " is negative");
    Packer pk;
    index_t bmax = 0;
    for (int a = 0; a < 3; ++a) {
        pk.lo[a] = std::numeric_limits<index_t>::max();
        pk.hi[a] = std::numeric_limits<index_t>::min();
    }
    for (std::size_t c = 0; c < chunks; ++c) {
        for (int a = 0; a < 3; ++a) {
            pk.lo[a] = std::min(pk.lo[a], part[c * 7 + a]);
            pk.hi[a] = std::max(pk.hi[a], part[c * 7 + 3 + a]);
        }
        bmax = std::max(bmax, part[c * 7 + 6]);
    }
    for (int a = 0; a < 3; ++a) {
        // A span that overflows int64 (lo near -2^63, hi near 2^63) is rejected too.
        require(pk.hi[a] - pk.lo[a] >= 0 && pk.hi[a] - pk.lo[a] < (index_t(1) << 62),
                std::string(what) + ": coordinate range too large to pack");
        pk.bits[a] = bit_width_u64(static_cast<std::uint64_t>(pk.hi[a] - pk.lo[a]));
    }
    pk.batch_bits = bit_width_u64(static_cast<std::uint64_t>(bmax));
    pk.total_bits = pk.bits[0] + pk.bits[1] + pk.bits[2] + pk.batch_bits;
    require(pk.total_bits <= 63, std::string(what) +
                                     ": the occupied coordinate range and batch count need " +
                                     std::to_string(pk.total_bits) + " key bits, more than 63");
    return pk;
}

inline index_t floor_div(index_t a, index_t b) {
    index_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
    return q;
}

}  // namespace

std::vector<index_t> kernel_map(const index_t* coords, std::size_t n, const index_t* batch, int kernel_size,
                                int dilation, int threads) {
    require(kernel_size >= 1 && kernel_size % 2 == 1 && kernel_size <= 15,
            "kernel_size must be odd and between 1 and 15, got " + std::to_string(kernel_size));
    require(dilation >= 1, "dilation must be >= 1, got " + std::to_string(dilation));
    require(n < (std::size_t(1) << 32), "kernel_map supports at most 2^32 - 1 cells");
    const std::size_t kv = static_cast<std::size_t>(kernel_size) * kernel_size * kernel_size;
    std::vector<index_t> out(n * kv, -1);
    if (n == 0) return out;
    const Packer pk = make_packer(coords, n, batch, threads, "grid_coords");
    std::vector<std::uint64_t> keys(n);
    std::vector<std::uint32_t> idx(n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const index_t* c = coords + i * 3;
            keys[i] = pk.pack(batch ? batch[i] : 0, c[0], c[1], c[2]);
            idx[i] = static_cast<std::uint32_t>(i);
        }
    });
    // Stable: equal keys keep ascending row order, so a duplicate maps to its first row.
    radix_sort_pairs(keys, idx, pk.total_bits, threads);

    const index_t r = (kernel_size - 1) / 2;
    std::vector<index_t> off;
    off.reserve(kv * 3);
    for (index_t dx = -r; dx <= r; ++dx)
        for (index_t dy = -r; dy <= r; ++dy)
            for (index_t dz = -r; dz <= r; ++dz) {
                off.push_back(dx * dilation);
                off.push_back(dy * dilation);
                off.push_back(dz * dilation);
            }
    // While all coordinates stay in range, packing is linear: key(c + o) = key(c) + delta(o),
    // so walking the cells in key order, each offset's query keys increase and one forward
    // pointer per offset finds them all (a kv-way merge join, O(n) steps per offset).
    parallel_chunks(n, fixed_chunks(n, 16384, 4096), threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<std::size_t> ptr(kv, n);
        std::vector<char> started(kv, 0);
        for (std::size_t i = b; i < e; ++i) {
            const std::uint32_t row_id = idx[i];
            const index_t* c = coords + static_cast<std::size_t>(row_id) * 3;
            const index_t bi = batch ? batch[row_id] : 0;
            index_t* row = out.data() + static_cast<std::size_t>(row_id) * kv;
            for (std::size_t k = 0; k < kv; ++k) {
                const index_t x = c[0] + off[k * 3], y = c[1] + off[k * 3 + 1], z = c[2] + off[k * 3 + 2];
                if (!pk.inside(x, y, z)) continue;
                const std::uint64_t q = pk.pack(bi, x, y, z);
                std::size_t p = ptr[k];
                if (!started[k]) {
                    p = static_cast<std::size_t>(std::lower_bound(keys.begin(), keys.end(), q) - keys.begin());
                    started[k] = 1;
                } else if (p < n && keys[p] < q) {
                    // gallop, then binary search the last step
                    std::size_t step = 1, lo = p;
                    while (p < n && keys[p] < q) {
                        lo = p;
                        p = (n - p > step) ? p + step : n;
                        step <<= 1;
                    }
                    p = static_cast<std::size_t>(std::lower_bound(keys.begin() + static_cast<std::ptrdiff_t>(lo),
                                                                  keys.begin() + static_cast<std::ptrdiff_t>(p), q) -
                                                 keys.begin());
                }
                ptr[k] = p;
                if (p < n && keys[p] == q) row[k] = static_cast<index_t>(idx[p]);
            }
        }
    });
    return out;
}

DownsampleMap downsample_map(const index_t* coords, std::size_t n, const index_t* batch, index_t stride,
                             int threads) {
    require(stride >= 1, "stride must be >= 1, got " + std::to_string(stride));
    require(n < (std::size_t(1) << 32), "downsample_map supports at most 2^32 - 1 cells");
    DownsampleMap dm;
    if (n == 0) return dm;
    std::vector<index_t> pc(n * 3);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b * 3; i < e * 3; ++i) pc[i] = floor_div(coords[i], stride);
    });
    const Packer pk = make_packer(pc.data(), n, batch, threads, "grid_coords");
    std::vector<std::uint64_t> keys(n);
    std::vector<std::uint32_t> idx(n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            keys[i] = pk.pack(batch ? batch[i] : 0, pc[i * 3], pc[i * 3 + 1], pc[i * 3 + 2]);
            idx[i] = static_cast<std::uint32_t>(i);
        }
    });
    radix_sort_pairs(keys, idx, pk.total_bits, threads);
    // Parent boundaries: counted per chunk, then numbered in chunk order.
    const int t = resolve_threads(threads);
    const std::size_t chunks = static_cast<std::size_t>(t);
    std::vector<std::size_t> starts(chunks + 1, 0);
    parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::size_t s = 0;
        for (std::size_t i = b; i < e; ++i) s += (i == 0 || keys[i] != keys[i - 1]);
        starts[c + 1] = s;
    });
    for (std::size_t c = 0; c < chunks; ++c) starts[c + 1] += starts[c];
    const std::size_t p = starts[chunks];
    dm.parent.resize(n);
    dm.parent_coords.resize(p * 3);
    dm.parent_batch.resize(p);
    parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::size_t v = starts[c];
        for (std::size_t i = b; i < e; ++i) {
            const std::size_t src = idx[i];
            if (i == 0 || keys[i] != keys[i - 1]) {
                for (int a = 0; a < 3; ++a) dm.parent_coords[v * 3 + a] = pc[src * 3 + a];
                dm.parent_batch[v] = batch ? batch[src] : 0;
                ++v;
            }
            dm.parent[src] = static_cast<index_t>(v - 1);
        }
    });
    return dm;
}

}  // namespace overseg
