#include "overseg/sparse.hpp"

#include <algorithm>
#include <cstring>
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
    const index_t ks = kernel_size, dil = dilation;
    const std::size_t ncol = static_cast<std::size_t>(ks * ks);
    // While all coordinates stay in range, packing is linear in (x, y, z). Walking the cells
    // in key order, the first query key of each (dx, dy) column of the kernel (its lowest
    // in-range dz) never decreases, so one galloping pointer per column finds it (a
    // K^2-way merge join); the column's K taps are then consecutive keys (spaced by the
    // dilation) read by a short forward scan.
    parallel_chunks(n, fixed_chunks(n, 16384, 4096), threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<std::size_t> ptr(ncol, 0);
        std::vector<char> started(ncol, 0);
        for (std::size_t i = b; i < e; ++i) {
            const std::uint32_t row_id = idx[i];
            const index_t* c = coords + static_cast<std::size_t>(row_id) * 3;
            const index_t bi = batch ? batch[row_id] : 0;
            index_t* row = out.data() + static_cast<std::size_t>(row_id) * kv;
            // dz taps j in [jlo, jhi] keep z + j * dil inside [lo_z, hi_z]
            index_t jlo = -r, jhi = r;
            while (jlo <= jhi && c[2] + jlo * dil < pk.lo[2]) ++jlo;
            while (jhi >= jlo && c[2] + jhi * dil > pk.hi[2]) --jhi;
            if (jlo > jhi) continue;
            for (index_t dx = -r; dx <= r; ++dx) {
                const index_t x = c[0] + dx * dil;
                if (x < pk.lo[0] || x > pk.hi[0]) continue;
                for (index_t dy = -r; dy <= r; ++dy) {
                    const index_t y = c[1] + dy * dil;
                    if (y < pk.lo[1] || y > pk.hi[1]) continue;
                    const std::size_t col = static_cast<std::size_t>((dx + r) * ks + (dy + r));
                    const std::uint64_t q0 = pk.pack(bi, x, y, c[2] + jlo * dil);
                    const std::uint64_t q1 = q0 + static_cast<std::uint64_t>((jhi - jlo) * dil);
                    // Search key: the column's lowest z clipped to the range, monotone in the
                    // walk (z + jlo * dil is not when dilation > 1), and <= q0.
                    const std::uint64_t qs = pk.pack(bi, x, y, std::max(c[2] - r * dil, pk.lo[2]));
                    std::size_t p = ptr[col];
                    if (!started[col]) {
                        p = static_cast<std::size_t>(std::lower_bound(keys.begin(), keys.end(), qs) - keys.begin());
                        started[col] = 1;
                    } else if (p < n && keys[p] < qs) {
                        std::size_t step = 1, lo = p;
                        while (p < n && keys[p] < qs) {
                            lo = p;
                            p = (n - p > step) ? p + step : n;
                            step <<= 1;
                        }
                        p = static_cast<std::size_t>(
                            std::lower_bound(keys.begin() + static_cast<std::ptrdiff_t>(lo),
                                             keys.begin() + static_cast<std::ptrdiff_t>(p), qs) -
                            keys.begin());
                    }
                    ptr[col] = p;
                    index_t* tap = row + col * static_cast<std::size_t>(ks) + static_cast<std::size_t>(jlo + r);
                    for (std::size_t j = p; j < n && keys[j] <= q1; ++j) {
                        if (keys[j] < q0 || (j > p && keys[j] == keys[j - 1])) continue;  // duplicate: first row
                        const std::uint64_t d = keys[j] - q0;
                        if (d % static_cast<std::uint64_t>(dil)) continue;
                        tap[d / static_cast<std::uint64_t>(dil)] = static_cast<index_t>(idx[j]);
                    }
                }
            }
        }
    });
    return out;
}

namespace {

// One output row of any width: for each present neighbour j at offset k and each input
// channel c, out += x[j, c] * W[k, c, :].
inline void submconv_row_any(const float* __restrict x, std::size_t n_in, std::size_t cin, const index_t* km,
                             std::size_t kv, const float* __restrict weight, std::size_t cout,
                             float* __restrict out) {
    std::fill(out, out + cout, 0.0f);
    for (std::size_t k = 0; k < kv; ++k) {
        const index_t j = km[k];
        if (j < 0 || static_cast<std::size_t>(j) >= n_in) continue;
        const float* xr = x + static_cast<std::size_t>(j) * cin;
        const float* wk = weight + k * cin * cout;
        for (std::size_t c = 0; c < cin; ++c) {
            const float a = xr[c];
            const float* w = wk + c * cout;
            for (std::size_t o = 0; o < cout; ++o) out[o] += a * w[o];
        }
    }
}

// The same for CO (a multiple of 4) output channels held in registers. GCC/Clang vector
// types give 4-wide SIMD even on the baseline x86-64 target, where the plain loop above does
// not vectorize well for CO = 16; other compilers use the plain loop.
#if defined(__GNUC__)
template <std::size_t CO>
inline void submconv_row(const float* __restrict x, std::size_t n_in, std::size_t cin, const index_t* km,
                         std::size_t kv, const float* __restrict weight, float* __restrict out) {
    typedef float v4 __attribute__((vector_size(16)));
    constexpr std::size_t NV = CO / 4;
    v4 acc[NV];
    for (std::size_t q = 0; q < NV; ++q) acc[q] = v4{0.0f, 0.0f, 0.0f, 0.0f};
    for (std::size_t k = 0; k < kv; ++k) {
        const index_t j = km[k];
        if (j < 0 || static_cast<std::size_t>(j) >= n_in) continue;
        const float* xr = x + static_cast<std::size_t>(j) * cin;
        const float* wk = weight + k * cin * CO;
        for (std::size_t c = 0; c < cin; ++c) {
            const float a = xr[c];
            const v4 av = {a, a, a, a};
            const float* w = wk + c * CO;
            for (std::size_t q = 0; q < NV; ++q) {
                v4 wv;
                std::memcpy(&wv, w + 4 * q, sizeof(v4));
                acc[q] += av * wv;
            }
        }
    }
    for (std::size_t q = 0; q < NV; ++q) std::memcpy(out + 4 * q, &acc[q], sizeof(v4));
}
#else
template <std::size_t CO>
inline void submconv_row(const float* __restrict x, std::size_t n_in, std::size_t cin, const index_t* km,
                         std::size_t kv, const float* __restrict weight, float* __restrict out) {
    submconv_row_any(x, n_in, cin, km, kv, weight, CO, out);
}
#endif

}  // namespace

void submconv(const float* x, std::size_t n_in, std::size_t cin, const index_t* kmap, std::size_t n_out,
              std::size_t kv, const float* weight, std::size_t cout, float* out, int threads) {
    if (n_out == 0 || cout == 0) return;
    parallel_chunks(n_out, fixed_chunks(n_out, 4096, 1024), threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const index_t* km = kmap + i * kv;
            float* o = out + i * cout;
            switch (cout) {
                case 8: submconv_row<8>(x, n_in, cin, km, kv, weight, o); break;
                case 16: submconv_row<16>(x, n_in, cin, km, kv, weight, o); break;
                case 32: submconv_row<32>(x, n_in, cin, km, kv, weight, o); break;
                case 64: submconv_row<64>(x, n_in, cin, km, kv, weight, o); break;
                default: submconv_row_any(x, n_in, cin, km, kv, weight, cout, o);
            }
        }
    });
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
    const std::vector<std::size_t> starts = run_starts(keys, chunks, t);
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
