#include "overseg/voxel.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

#include "overseg/bounds.hpp"
#include "overseg/prefetch.hpp"
#include "overseg/radix.hpp"

namespace overseg {

namespace {

constexpr std::size_t kPrefetch = 16;  // sorted entries ahead

template <class T>
void min_max(const T* xyz, std::size_t n, int threads, double lo[3], double hi[3]) {
    bounds_of(n, threads, [xyz](std::size_t i, int a) { return static_cast<double>(xyz[i * 3 + a]); }, lo, hi);
}

}  // namespace

template <class T>
VoxelGrid voxelize(const T* xyz, std::size_t n, double size, const double* origin, int threads,
                   const VoxelRequest& request) {
    require(size > 0 && std::isfinite(size), "voxel size must be positive and finite");
    require(n < (std::size_t(1) << 32), "voxelize supports at most 2^32 - 1 points");
    VoxelGrid g;
    g.offsets.assign(1, 0);
    if (n == 0) {
        if (origin) std::copy(origin, origin + 3, g.origin);
        return g;
    }
    double lo[3], hi[3];
    min_max(xyz, n, threads, lo, hi);
    // Integer cell of x is floor(x / size) - base; with a user origin, floor((x - o) / size).
    double shift[3], base[3];
    for (int a = 0; a < 3; ++a) {
        if (origin) {
            shift[a] = origin[a];
            base[a] = 0.0;
            g.origin[a] = origin[a];
        } else {
            shift[a] = 0.0;
            base[a] = std::floor(lo[a] / size);
            g.origin[a] = base[a] * size;
        }
    }
    auto cell = [&](std::size_t i, int a) {
        return std::floor((static_cast<double>(xyz[i * 3 + a]) - shift[a]) / size) - base[a];
    };
    // Occupied integer range per axis (monotone in x, so from the extremes).
    double cmin[3], cmax[3];
    int bits[3];
    for (int a = 0; a < 3; ++a) {
        cmin[a] = std::floor((lo[a] - shift[a]) / size) - base[a];
        cmax[a] = std::floor((hi[a] - shift[a]) / size) - base[a];
        require(cmin[a] >= std::numeric_limits<std::int32_t>::min() &&
                    cmax[a] <= std::numeric_limits<std::int32_t>::max(),
                "voxel coordinates overflow int32: choose a larger voxel size or an origin nearer the points");
        bits[a] = bit_width_u64(static_cast<std::uint64_t>(cmax[a] - cmin[a]));
    }
    require(bits[0] + bits[1] + bits[2] <= 64,
            "the cloud spans too many voxels to key in 64 bits: choose a larger voxel size");
    const int total_bits = bits[0] + bits[1] + bits[2];

    // Keys of at most 32 bits (most scans: e.g. 11 + 11 + 8 bits) are sorted as uint32.
    auto run = [&](auto key_type) {
        using K = decltype(key_type);
        RawVector<K> keys;
        RawVector<std::uint32_t> idx;
        resize_big(keys, n);
        resize_big(idx, n);
        parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i) {
                std::uint64_t kx = static_cast<std::uint64_t>(cell(i, 0) - cmin[0]);
                std::uint64_t ky = static_cast<std::uint64_t>(cell(i, 1) - cmin[1]);
                std::uint64_t kz = static_cast<std::uint64_t>(cell(i, 2) - cmin[2]);
                keys[i] = static_cast<K>((((kx << bits[1]) | ky) << bits[2]) | kz);
                idx[i] = static_cast<std::uint32_t>(i);
            }
        });
        radix_sort_pairs(keys, idx, total_bits, threads);

        // Voxel boundaries in sorted order -> offsets.
        const int t = resolve_threads(threads);
        const std::size_t chunks = static_cast<std::size_t>(t);
        const std::vector<std::size_t> starts_per_chunk = run_starts(keys, chunks, t);
        const std::size_t m = starts_per_chunk[chunks];
        resize_big(g.offsets, m + 1);  // every entry written below (one start per voxel)
        g.offsets[m] = static_cast<index_t>(n);
        const bool order = request.order;
        const bool inv32 = request.inverse32 && m <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max());
        if (order) resize_big(g.order, n);
        if (inv32)
            resize_big(g.inverse32, n);
        else
            resize_big(g.inverse, n);
        // One loop per inverse type (the hot scatter stays branch-free).
        auto boundaries = [&](auto* inverse) {
            parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
                using I = std::remove_pointer_t<decltype(inverse)>;
                std::size_t v = starts_per_chunk[c];  // voxels started before this chunk
                for (std::size_t i = b; i < e; ++i) {
                    if (i + kPrefetch < e) prefetch_write(&inverse[idx[i + kPrefetch]]);
                    if (i == 0 || keys[i] != keys[i - 1]) g.offsets[v++] = static_cast<index_t>(i);
                    if (order) g.order[i] = static_cast<index_t>(idx[i]);
                    inverse[idx[i]] = static_cast<I>(v - 1);
                }
            });
        };
        if (inv32)
            boundaries(g.inverse32.data());
        else
            boundaries(g.inverse.data());
        // Point ids in voxel order for the sums below: order when kept (idx freed first, a lower
        // peak), else idx itself (the same ids).
        if (order) decltype(idx)().swap(idx);

        if (request.coords) resize_big(g.coords, m * 3);
        resize_big(g.counts, m);
        if (request.means) resize_big(g.means, m * 3);
        if (request.local) resize_big(g.local, m * 3);
        const bool coords = request.coords, means = request.means, local = request.local;
        auto point = [&](std::size_t i) {
            return order ? static_cast<std::size_t>(g.order[i]) : static_cast<std::size_t>(idx[i]);
        };
        const std::uint64_t mask_y = (bits[1] == 64) ? ~0ull : ((1ull << bits[1]) - 1);
        const std::uint64_t mask_z = (bits[2] == 64) ? ~0ull : ((1ull << bits[2]) - 1);
        parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t v = b; v < e; ++v) {
                const std::size_t s = static_cast<std::size_t>(g.offsets[v]);
                const std::size_t f = static_cast<std::size_t>(g.offsets[v + 1]);
                const std::uint64_t k = keys[s];
                const std::uint64_t kz = k & mask_z;
                const std::uint64_t ky = (k >> bits[2]) & mask_y;
                const std::uint64_t kx = bits[1] + bits[2] >= 64 ? 0 : (k >> (bits[1] + bits[2]));
                if (coords) {
                    g.coords[v * 3 + 0] = static_cast<std::int32_t>(static_cast<double>(kx) + cmin[0]);
                    g.coords[v * 3 + 1] = static_cast<std::int32_t>(static_cast<double>(ky) + cmin[1]);
                    g.coords[v * 3 + 2] = static_cast<std::int32_t>(static_cast<double>(kz) + cmin[2]);
                }
                g.counts[v] = static_cast<index_t>(f - s);
                double acc[3] = {0.0, 0.0, 0.0};
                for (std::size_t i = s; i < f; ++i) {
                    // the point kPrefetch ahead in voxel order (the order runs on over the voxels)
                    if (i + kPrefetch < n) prefetch_read(xyz + point(i + kPrefetch) * 3);
                    const std::size_t p = point(i);
                    for (int a = 0; a < 3; ++a) acc[a] += static_cast<double>(xyz[p * 3 + a]);
                }
                for (int a = 0; a < 3; ++a) {
                    const double mean = acc[a] / static_cast<double>(f - s);
                    if (means) g.means[v * 3 + a] = mean;
                    if (local) g.local[v * 3 + a] = static_cast<float>(mean - g.origin[a]);
                }
            }
        });
    };
    if (total_bits <= 32)
        run(std::uint32_t{});
    else
        run(std::uint64_t{});
    return g;
}

template <class T>
OccupiedCells occupied_cells(const T* xyz, std::size_t n, double size, std::int64_t factor, int threads) {
    require(size > 0 && std::isfinite(size), "cell size must be positive and finite");
    require(factor >= 1 && factor <= (std::int64_t(1) << 20), "parent factor must be in [1, 2^20]");
    require(n < (std::size_t(1) << 32), "occupied_cells supports at most 2^32 - 1 points");
    OccupiedCells out;
    if (n == 0) return out;
    double lo[3], hi[3];
    min_max(xyz, n, threads, lo, hi);
    const auto fdiv = [factor](std::int64_t c) { return c >= 0 ? c / factor : -((-c + factor - 1) / factor); };
    std::int64_t pmin[3];
    int bits[3];
    const int cbits = bit_width_u64(static_cast<std::uint64_t>(factor - 1));
    for (int a = 0; a < 3; ++a) {
        const double c0 = std::floor(lo[a] / size), c1 = std::floor(hi[a] / size);
        require(c0 >= -4.0e18 && c1 <= 4.0e18, "cell indices overflow int64: choose a larger cell size");
        pmin[a] = fdiv(static_cast<std::int64_t>(c0));
        bits[a] = bit_width_u64(static_cast<std::uint64_t>(fdiv(static_cast<std::int64_t>(c1)) - pmin[a]));
    }
    const int pbits = bits[0] + bits[1] + bits[2];
    require(pbits + 3 * cbits <= 64, "the cloud spans too many cells to key in 64 bits: choose a larger cell size");
    const int total_bits = pbits + 3 * cbits;
    // parent-major keys: equal parents are adjacent after the sort, so one scan counts both;
    // keys of at most 32 bits are sorted as uint32, and no payload is carried
    auto run = [&](auto key_type) {
        using K = decltype(key_type);
        RawVector<K> keys;
        resize_big(keys, n);
        parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i) {
                std::uint64_t pk = 0, ck = 0;
                for (int a = 0; a < 3; ++a) {
                    const std::int64_t c = static_cast<std::int64_t>(std::floor(static_cast<double>(xyz[i * 3 + a]) / size));
                    const std::int64_t p = fdiv(c);
                    pk = (pk << bits[a]) | static_cast<std::uint64_t>(p - pmin[a]);
                    ck = (ck << cbits) | static_cast<std::uint64_t>(c - p * factor);
                }
                keys[i] = static_cast<K>((pk << (3 * cbits)) | ck);
            }
        });
        radix_sort_pairs(keys, no_payload, total_bits, threads);
        // runs of equal keys and of equal parents, counted per chunk (integers: any split)
        const int t = resolve_threads(threads);
        std::vector<std::size_t> cells(static_cast<std::size_t>(t), 0), parents(static_cast<std::size_t>(t), 0);
        const int shift = 3 * cbits;
        parallel_chunks(n, static_cast<std::size_t>(t), t, [&](std::size_t b, std::size_t e, std::size_t c) {
            std::size_t nc = 0, np = 0;
            for (std::size_t i = b; i < e; ++i) {
                const std::uint64_t k = keys[i], prev = i == 0 ? 0 : keys[i - 1];
                nc += (i == 0 || k != prev);
                np += (i == 0 || (k >> shift) != (prev >> shift));
            }
            cells[c] = nc;
            parents[c] = np;
        });
        for (int c = 0; c < t; ++c) {
            out.cells += cells[static_cast<std::size_t>(c)];
            out.parents += parents[static_cast<std::size_t>(c)];
        }
    };
    if (total_bits <= 32)
        run(std::uint32_t{});
    else
        run(std::uint64_t{});
    return out;
}

template <class T>
std::vector<double> voxel_mean(const T* values, std::size_t n, std::size_t c, const index_t* order,
                               const index_t* offsets, std::size_t m, int threads) {
    std::vector<double> out(m * c, 0.0);
    require(m == 0 || static_cast<std::size_t>(offsets[m]) == n, "offsets do not cover the values");
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t v = b; v < e; ++v) {
            const index_t s = offsets[v], f = offsets[v + 1];
            double* o = out.data() + v * c;
            for (index_t i = s; i < f; ++i) {
                const T* row = values + static_cast<std::size_t>(order[i]) * c;
                for (std::size_t j = 0; j < c; ++j) o[j] += static_cast<double>(row[j]);
            }
            if (f > s)
                for (std::size_t j = 0; j < c; ++j) o[j] /= static_cast<double>(f - s);
        }
    });
    return out;
}

std::vector<index_t> voxel_majority(const index_t* labels, std::size_t n, const index_t* order,
                                    const index_t* offsets, std::size_t m, int threads) {
    std::vector<index_t> out(m, -1);
    require(m == 0 || static_cast<std::size_t>(offsets[m]) == n, "offsets do not cover the labels");
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<index_t> buf;
        for (std::size_t v = b; v < e; ++v) {
            buf.clear();
            for (index_t i = offsets[v]; i < offsets[v + 1]; ++i) {
                index_t l = labels[order[i]];
                if (l >= 0) buf.push_back(l);
            }
            if (buf.empty()) continue;
            std::sort(buf.begin(), buf.end());
            index_t best = buf[0], best_n = 0;
            for (std::size_t i = 0; i < buf.size();) {
                std::size_t j = i;
                while (j < buf.size() && buf[j] == buf[i]) ++j;
                if (static_cast<index_t>(j - i) > best_n) { best_n = static_cast<index_t>(j - i); best = buf[i]; }
                i = j;
            }
            out[v] = best;
        }
    });
    return out;
}

template VoxelGrid voxelize<float>(const float*, std::size_t, double, const double*, int, const VoxelRequest&);
template VoxelGrid voxelize<double>(const double*, std::size_t, double, const double*, int, const VoxelRequest&);
template OccupiedCells occupied_cells<float>(const float*, std::size_t, double, std::int64_t, int);
template OccupiedCells occupied_cells<double>(const double*, std::size_t, double, std::int64_t, int);
template std::vector<double> voxel_mean<float>(const float*, std::size_t, std::size_t, const index_t*,
                                               const index_t*, std::size_t, int);
template std::vector<double> voxel_mean<double>(const double*, std::size_t, std::size_t, const index_t*,
                                                const index_t*, std::size_t, int);

}  // namespace overseg
