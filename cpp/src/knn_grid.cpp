// The grid kNN of knn_grid.hpp: grid construction (cell side, cell sort) and the
// cell-by-cell queries; O(N) expected on surface-like clouds plus an O(N) radix sort.
#include "overseg/knn_grid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "overseg/bounds.hpp"
#include "overseg/knn_simd.hpp"
#include "overseg/prefetch.hpp"
#include "overseg/radix.hpp"

namespace overseg {
namespace knn_detail {

namespace {

// Points bucketed into cubic cells of side s (sorted by cell key); cells of one (x, y)
// column are contiguous and found through an open-addressing hash of the column.

struct ColSlot {
    std::uint64_t col;  // kEmptyCol: free
    std::uint32_t cb, ce;  // cell range of the column
};
constexpr std::uint64_t kEmptyCol = ~std::uint64_t(0);
constexpr std::size_t kPrefetch = 16;  // sorted points ahead

inline std::uint64_t mix64(std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

template <class T>
struct Grid {
    double lo[3] = {0, 0, 0};
    double s = 1.0, inv = 1.0, margin = 0.0;
    std::int64_t dim[3] = {1, 1, 1};
    // RawVector: written in full by the parallel passes of sort_into_cells (no serial zeroing)
    RawVector<T> px, py, pz;           // coordinates in cell order
    RawVector<std::uint32_t> ids;      // point id in cell order
    RawVector<std::uint64_t> cell_key; // sorted unique keys (col * dim[2] + iz)
    RawVector<std::uint32_t> cell_begin;  // (cells + 1) offsets into px/ids
    std::vector<std::uint32_t> col_first;  // dense (dim0 * dim1 + 1) column -> first cell, or empty
    std::vector<ColSlot> table;            // else: hash of the occupied columns
    std::uint64_t mask = 0;

    std::int64_t cell_of(double x, int a) const {
        const double f = std::floor((x - lo[a]) * inv);
        if (!(f > 0)) return 0;
        return std::min<std::int64_t>(static_cast<std::int64_t>(std::min(f, 9.0e18)), dim[a] - 1);
    }
    const ColSlot* find_col(std::uint64_t col) const {
        for (std::uint64_t h = mix64(col) & mask;; h = (h + 1) & mask) {
            const ColSlot& sl = table[h];
            if (sl.col == col) return &sl;
            if (sl.col == kEmptyCol) return nullptr;
        }
    }
    // Point range [pb, pe) of the cells of column (cx, cy) with z cell in [z0, z1].
    bool range(std::int64_t cx, std::int64_t cy, std::int64_t z0, std::int64_t z1, std::uint32_t& pb,
               std::uint32_t& pe) const {
        if (cx < 0 || cx >= dim[0] || cy < 0 || cy >= dim[1]) return false;
        z0 = std::max<std::int64_t>(z0, 0);
        z1 = std::min<std::int64_t>(z1, dim[2] - 1);
        if (z0 > z1) return false;
        const std::uint64_t col = static_cast<std::uint64_t>(cx * dim[1] + cy);
        std::uint32_t cb, ce;
        if (!col_first.empty()) {
            cb = col_first[col];
            ce = col_first[col + 1];
            if (cb == ce) return false;
        } else {
            const ColSlot* sl = find_col(col);
            if (!sl) return false;
            cb = sl->cb;
            ce = sl->ce;
        }
        const std::uint64_t* kb = cell_key.data() + cb;
        const std::uint64_t* ke = cell_key.data() + ce;
        const std::uint64_t base = col * static_cast<std::uint64_t>(dim[2]);
        const std::uint64_t k0 = base + static_cast<std::uint64_t>(z0), k1 = base + static_cast<std::uint64_t>(z1);
        const std::uint64_t* c0 = kb;
        const std::uint64_t* c1;
        if (ke - kb <= 8) {  // short column: linear
            while (c0 < ke && *c0 < k0) ++c0;
            c1 = c0;
            while (c1 < ke && *c1 <= k1) ++c1;
        } else {
            c0 = std::lower_bound(kb, ke, k0);
            c1 = std::upper_bound(c0, ke, k1);
        }
        if (c0 >= c1) return false;
        pb = cell_begin[static_cast<std::size_t>(c0 - cell_key.data())];
        pe = cell_begin[static_cast<std::size_t>(c1 - cell_key.data())];
        return true;
    }
    // Distance from q (in cell c) to the nearest point outside the block of cells within
    // Chebyshev distance r of c (infinity where the block covers the grid on every side).
    double coverage(const double q[3], const std::int64_t c[3], std::int64_t r) const {
        double cov = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) {
            if (c[a] - r > 0) cov = std::min(cov, q[a] - (lo[a] + static_cast<double>(c[a] - r) * s));
            if (c[a] + r < dim[a] - 1) cov = std::min(cov, (lo[a] + static_cast<double>(c[a] + r + 1) * s) - q[a]);
        }
        return cov - margin;
    }
};

// Point-weighted mean cell occupancy (sum over cells of count^2 / N) for cell side s,
// estimated on the subsample sub (fraction p of the points).
inline double occupancy(const std::vector<double>& sub, double p, const double lo[3], double s) {
    const std::size_t m = sub.size() / 3;
    if (m == 0) return 0.0;
    const double inv = 1.0 / s;
    std::vector<std::uint64_t> keys(m);
    for (std::size_t i = 0; i < m; ++i) {
        std::uint64_t key = 0;
        for (int a = 0; a < 3; ++a) {
            const double f = std::floor((sub[i * 3 + a] - lo[a]) * inv);
            key = key * 2097152u + static_cast<std::uint64_t>(std::min(std::max(f, 0.0), 2097151.0));
        }
        keys[i] = key;
    }
    std::sort(keys.begin(), keys.end());
    double sq = 0.0;
    for (std::size_t i = 0, j; i < m; i = j) {
        for (j = i + 1; j < m && keys[j] == keys[i];) ++j;
        const double c = static_cast<double>(j - i);
        sq += c * c;
    }
    const double ms = static_cast<double>(m);
    return std::max(0.0, sq - (1.0 - p) * ms) / (p * ms);
}

// Cell side giving about `target` points in the cell of an average point.
template <class T>
double choose_cell(const T* xyz, std::size_t n, const double* origin, const double lo[3], const double hi[3],
                   double target) {
    double ext = 0.0, vol = 1.0;
    for (int a = 0; a < 3; ++a) ext = std::max(ext, hi[a] - lo[a]);
    if (!(ext > 0)) return 1.0;
    for (int a = 0; a < 3; ++a) vol *= std::max(hi[a] - lo[a], ext * 1e-3);
    const std::size_t kSub = 1u << 17;
    const double p = n <= kSub ? 1.0 : static_cast<double>(kSub) / static_cast<double>(n);
    const std::uint64_t thr = p >= 1.0 ? ~std::uint64_t(0) : static_cast<std::uint64_t>(p * 18446744073709551615.0);
    std::vector<double> sub;
    sub.reserve(static_cast<std::size_t>(p * static_cast<double>(n) * 1.1 + 16) * 3);
    for (std::size_t i = 0; i < n; ++i)
        if (p >= 1.0 || mix64(i) <= thr)
            for (int a = 0; a < 3; ++a) sub.push_back(static_cast<double>(stored(xyz, i, a, origin)));
    const double s_min = ext / 1048576.0, s_max = ext * 2.0;
    double s = std::min(std::max(std::cbrt(vol * target / static_cast<double>(n)), s_min), s_max);
    double o = occupancy(sub, p, lo, s);
    double dimx = 2.0;  // occupancy ~ s^dimx (2 for surfaces)
    for (int it = 0; it < 6; ++it) {
        if (o > 0.7 * target && o < 1.4 * target) break;
        const double ratio = o > 0 ? target / o : 8.0;
        double s2 = s * std::min(8.0, std::max(0.125, std::pow(ratio, 1.0 / dimx)));
        s2 = std::min(std::max(s2, s_min), s_max);
        if (s2 == s) break;
        const double o2 = occupancy(sub, p, lo, s2);
        if (o2 > 0 && o > 0 && o2 != o) dimx = std::min(3.0, std::max(1.0, std::log(o2 / o) / std::log(s2 / s)));
        s = s2;
        o = o2;
    }
    return s;
}

// Points sorted by cell key (K: 32 or 64 bits, wide enough for max_key), their
// coordinates gathered in that order, and the cells' keys and point ranges.
template <class K, class T>
void sort_into_cells(Grid<T>& g, const T* xyz, std::size_t n, const double* origin, std::uint64_t max_key,
                     int threads) {
    const std::uint64_t d1 = static_cast<std::uint64_t>(g.dim[1]), d2 = static_cast<std::uint64_t>(g.dim[2]);
    RawVector<K> keys;
    resize_big(keys, n);
    resize_big(g.ids, n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            std::uint64_t c[3];
            for (int a = 0; a < 3; ++a)
                c[a] = static_cast<std::uint64_t>(g.cell_of(static_cast<double>(stored(xyz, i, a, origin)), a));
            keys[i] = static_cast<K>((c[0] * d1 + c[1]) * d2 + c[2]);
            g.ids[i] = static_cast<std::uint32_t>(i);
        }
    });
    radix_sort_pairs(keys, g.ids, bit_width_u64(max_key), threads);
    // The cells (runs of equal keys) numbered per chunk from the runs begun before it.
    const int t = resolve_threads(threads);
    const std::size_t chunks = static_cast<std::size_t>(t);
    const std::vector<std::size_t> starts = run_starts(keys, chunks, t);
    const std::size_t cells = starts[chunks];
    resize_big(g.cell_key, cells);
    resize_big(g.cell_begin, cells + 1);
    parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::size_t v = starts[c];
        for (std::size_t i = b; i < e; ++i)
            if (i == 0 || keys[i] != keys[i - 1]) {
                g.cell_key[v] = static_cast<std::uint64_t>(keys[i]);
                g.cell_begin[v++] = static_cast<std::uint32_t>(i);
            }
    });
    g.cell_begin[cells] = static_cast<std::uint32_t>(n);
    RawVector<K>().swap(keys);  // freed before the coordinates are gathered (lower peak)
    for (auto* v : {&g.px, &g.py, &g.pz}) resize_big(*v, n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            if (i + kPrefetch < e) prefetch_read(xyz + std::size_t(g.ids[i + kPrefetch]) * 3);
            const std::size_t id = g.ids[i];
            g.px[i] = stored(xyz, id, 0, origin);
            g.py[i] = stored(xyz, id, 1, origin);
            g.pz[i] = stored(xyz, id, 2, origin);
        }
    });
}

template <class T>
Grid<T> build_grid(const T* xyz, std::size_t n, const double* origin, double target, int threads) {
    Grid<T> g;
    double lo[3], hi[3];
    bounds_of(
        n, threads, [&](std::size_t i, int a) { return static_cast<double>(stored(xyz, i, a, origin)); }, lo, hi);
    g.s = choose_cell(xyz, n, origin, lo, hi, target);
    g.inv = 1.0 / g.s;
    double mag = 0.0;
    for (int a = 0; a < 3; ++a) {
        g.lo[a] = lo[a];
        g.dim[a] = static_cast<std::int64_t>(std::floor((hi[a] - lo[a]) * g.inv)) + 1;
        mag = std::max({mag, std::abs(lo[a]), std::abs(hi[a])});
    }
    // Cell bounds are computed with a few roundings: shrink the covered radius by far more.
    g.margin = 1e-9 * (mag + g.s);
    const std::uint64_t d1 = static_cast<std::uint64_t>(g.dim[1]), d2 = static_cast<std::uint64_t>(g.dim[2]);
    const std::uint64_t max_key = (static_cast<std::uint64_t>(g.dim[0]) * d1) * d2;
    if (max_key <= 0xFFFFFFFFull)  // 32-bit keys: half the key memory and sort traffic
        sort_into_cells<std::uint32_t>(g, xyz, n, origin, max_key, threads);
    else
        sort_into_cells<std::uint64_t>(g, xyz, n, origin, max_key, threads);
    const std::size_t cells = g.cell_key.size();
    const std::uint64_t ncols = static_cast<std::uint64_t>(g.dim[0]) * d1;
    if (ncols <= 4 * static_cast<std::uint64_t>(n) + 4096) {  // dense column table
        g.col_first.assign(ncols + 1, 0);
        std::size_t c = 0;
        for (std::uint64_t col = 0; col <= ncols; ++col) {
            while (c < cells && g.cell_key[c] / d2 < col) ++c;
            g.col_first[col] = static_cast<std::uint32_t>(c);
        }
        return g;
    }
    std::size_t cols = 0;
    for (std::size_t c = 0; c < cells; ++c) cols += (c == 0 || g.cell_key[c] / d2 != g.cell_key[c - 1] / d2);
    std::size_t size = 16;
    while (size < 2 * cols) size <<= 1;
    g.table.assign(size, ColSlot{kEmptyCol, 0, 0});
    g.mask = size - 1;
    for (std::size_t c = 0, e; c < cells; c = e) {
        const std::uint64_t col = g.cell_key[c] / d2;
        for (e = c + 1; e < cells && g.cell_key[e] / d2 == col;) ++e;
        std::uint64_t h = mix64(col) & g.mask;
        while (g.table[h].col != kEmptyCol) h = (h + 1) & g.mask;
        g.table[h] = ColSlot{col, static_cast<std::uint32_t>(c), static_cast<std::uint32_t>(e)};
    }
    return g;
}

template <class T>
inline void scan_points(const Grid<T>& g, std::uint32_t b, std::uint32_t e, const double q[3], std::uint32_t self,
                        Cand* buf, std::size_t k) {
    for (std::uint32_t i = b; i < e; ++i) {
        const double dx = q[0] - static_cast<double>(g.px[i]);
        const double dy = q[1] - static_cast<double>(g.py[i]);
        const double dz = q[2] - static_cast<double>(g.pz[i]);
        const double d2 = dx * dx + dy * dy + dz * dz;
        const std::uint32_t id = g.ids[i];
        if (better(d2, id, buf[k - 1]) && id != self) insert_cand(buf, k, d2, id, i);
    }
}

// Cells at Chebyshev distance exactly r from c.
template <class T>
inline void scan_shell(const Grid<T>& g, const std::int64_t c[3], std::int64_t r, const double q[3],
                       std::uint32_t self, Cand* buf, std::size_t k) {
    std::uint32_t pb, pe;
    for (std::int64_t dx = -r; dx <= r; ++dx)
        for (std::int64_t dy = -r; dy <= r; ++dy) {
            if (dx == -r || dx == r || dy == -r || dy == r) {
                if (g.range(c[0] + dx, c[1] + dy, c[2] - r, c[2] + r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
            } else {
                if (g.range(c[0] + dx, c[1] + dy, c[2] - r, c[2] - r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
                if (g.range(c[0] + dx, c[1] + dy, c[2] + r, c[2] + r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
            }
        }
}

constexpr std::int64_t kMaxRing = 16;
constexpr std::size_t kRankMax = 64;  // rank selection for at most this many passing candidates

// Self kNN on the grid: queries cell by cell, the candidates of the 3x3x3 block around a
// cell gathered once for all its points; a query is final when its k-th candidate is
// strictly nearer than anything outside the searched block (else the block grows, up to
// kMaxRing rings; queries still open are returned for the kd-tree).
template <class T>
std::vector<std::uint32_t> grid_knn(const Grid<T>& g, std::size_t k, double r2, const RowWriter& out, int threads,
                                    const FeatureSink<T>* feat) {
    const std::size_t cells = g.cell_key.size();
    const int workers = resolve_threads(threads);
    const std::size_t chunks = std::min<std::size_t>(cells, static_cast<std::size_t>(workers) * 64);
    std::vector<std::vector<std::uint32_t>> open(chunks);
    const std::uint64_t d1 = static_cast<std::uint64_t>(g.dim[1]), d2 = static_cast<std::uint64_t>(g.dim[2]);
    const RankFn rank_select = pick_rank_select();
    const CompactFn compact = pick_compact();
    parallel_chunks(cells, chunks, workers, [&](std::size_t cb, std::size_t ce, std::size_t chunk) {
        std::vector<Cand> buf(k);
        std::vector<double> gx, gy, gz, dd, pd_buf;
        std::vector<std::uint32_t> gid, gpos, pass_buf, sel(kRankMax);
        std::vector<double> off(feat ? 3 * (k + 1) : 0);
        double guess = std::numeric_limits<double>::infinity(), guess_hi = guess;
        constexpr double kGuessLo = 1.5;
        for (std::size_t ci = cb; ci < ce; ++ci) {
            const std::uint64_t key = g.cell_key[ci];
            const std::int64_t c[3] = {static_cast<std::int64_t>(key / d2 / d1),
                                       static_cast<std::int64_t>((key / d2) % d1),
                                       static_cast<std::int64_t>(key % d2)};
            std::uint32_t pb, pe, rb[9], re[9];
            std::size_t nr = 0, nc = 0, self_base = 0;
            for (std::int64_t dx = -1; dx <= 1; ++dx)
                for (std::int64_t dy = -1; dy <= 1; ++dy)
                    if (g.range(c[0] + dx, c[1] + dy, c[2] - 1, c[2] + 1, pb, pe)) {
                        if (dx == 0 && dy == 0) self_base = nc - pb;  // this cell's column
                        rb[nr] = pb;
                        re[nr++] = pe;
                        nc += pe - pb;
                    }
            gx.resize(nc);
            gy.resize(nc);
            gz.resize(nc);
            gid.resize(nc);
            gpos.resize(nc);
            for (std::size_t t = 0, o = 0; t < nr; ++t)
                for (std::uint32_t i = rb[t]; i < re[t]; ++i, ++o) {
                    gx[o] = static_cast<double>(g.px[i]);
                    gy[o] = static_cast<double>(g.py[i]);
                    gz[o] = static_cast<double>(g.pz[i]);
                    gid[o] = g.ids[i];
                    gpos[o] = i;
                }
            dd.resize(nc + 4);
            for (std::size_t t = nc; t < nc + 4; ++t) dd[t] = std::numeric_limits<double>::quiet_NaN();
            pass_buf.resize(nc + 8);
            pd_buf.resize(nc + 8);
            std::uint32_t* pass = pass_buf.data();
            double* pd = pd_buf.data();
            const double* x = gx.data();
            const double* y = gy.data();
            const double* z = gz.data();
            double* d = dd.data();
            for (std::uint32_t s = g.cell_begin[ci]; s < g.cell_begin[ci + 1]; ++s) {
                const double q[3] = {static_cast<double>(g.px[s]), static_cast<double>(g.py[s]),
                                     static_cast<double>(g.pz[s])};
                const std::uint32_t self = g.ids[s];
                if (s + 1 < g.ids.size()) out.prefetch(g.ids[s + 1]);  // the next query's row
                block_d2(x, y, z, nc, q[0], q[1], q[2], d);
                d[self_base + s] = std::numeric_limits<double>::quiet_NaN();  // never within a bound
                // Select under a guessed bound (1.5x the previous query's k-th d^2): when k
                // candidates pass it they include the top k; otherwise (counted before any
                // insertion) select again under 3x, then unbounded.
                double bound = std::min(r2, guess);
                for (;;) {
                    const std::size_t m = compact(d, nc, bound, pass, pd);
                    if (m < k && bound < r2) {
                        bound = bound < guess_hi ? std::min(r2, guess_hi) : r2;
                        continue;
                    }
                    // Distinct d^2 (the usual case): the order (d^2, id) is the order of d^2,
                    // taken from the ranks; else insertion under (d^2, id).
                    bool ranked = false;
                    if (m <= kRankMax) {
                        for (std::size_t t = m; t < ((m + 7) & ~std::size_t(7)); ++t)
                            pd[t] = std::numeric_limits<double>::infinity();
                        ranked = rank_select(pd, m, sel.data());
                    }
                    if (ranked) {
                        const std::size_t top = std::min(m, k);
                        for (std::size_t t = 0; t < top; ++t) {
                            const std::uint32_t j = pass[sel[t]];
                            buf[t] = Cand{d[j], gid[j], gpos[j]};
                        }
                        for (std::size_t t = top; t < k; ++t) buf[t] = Cand{bound, kNoId};
                        break;
                    }
                    for (std::size_t j = 0; j < k; ++j) buf[j] = Cand{bound, kNoId};
                    for (std::size_t t = 0; t < m; ++t) {
                        const std::uint32_t j = pass[t];
                        if (better(d[j], gid[j], buf[k - 1])) insert_cand(buf.data(), k, d[j], gid[j], gpos[j]);
                    }
                    break;
                }
                if (buf[k - 1].id != kNoId) {
                    guess = kGuessLo * buf[k - 1].d2;
                    guess_hi = 3.0 * buf[k - 1].d2;
                }
                bool done = false;
                for (std::int64_t r = 1;; ++r) {
                    const double cov = g.coverage(q, c, r);
                    if (cov > 0 && buf[k - 1].d2 < cov * cov) {
                        done = true;
                        break;
                    }
                    if (r == kMaxRing) break;
                    scan_shell(g, c, r + 1, q, self, buf.data(), k);
                }
                if (done) {
                    out(self, buf.data());
                    if (feat) {
                        if (feat->xyz)
                            feat->row(self, buf.data(), off.data());
                        else
                            feat->row_sorted(g.px.data(), g.py.data(), g.pz.data(), s, self, buf.data(), off.data());
                    }
                } else
                    open[chunk].push_back(self);
            }
        }
    });
    std::vector<std::uint32_t> all;
    for (auto& v : open) all.insert(all.end(), v.begin(), v.end());
    return all;
}

}  // namespace

template <class T>
std::vector<std::uint32_t> grid_self_knn(const T* xyz, std::size_t n, const double* origin, double cell_target,
                                         std::size_t k, double r2, const RowWriter& out, int threads,
                                         const FeatureSink<T>* feat) {
    const Grid<T> g = build_grid(xyz, n, origin, cell_target, threads);
    return grid_knn(g, k, r2, out, threads, feat);
}

template std::vector<std::uint32_t> grid_self_knn<float>(const float*, std::size_t, const double*, double,
                                                         std::size_t, double, const RowWriter&, int,
                                                         const FeatureSink<float>*);
template std::vector<std::uint32_t> grid_self_knn<double>(const double*, std::size_t, const double*, double,
                                                          std::size_t, double, const RowWriter&, int,
                                                          const FeatureSink<double>*);

}  // namespace knn_detail
}  // namespace overseg
