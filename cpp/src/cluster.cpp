#include "overseg/cluster.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>
#include <utility>
#if defined(__SSE2__) || defined(_M_X64)
#include <emmintrin.h>
#endif

#include "overseg/radix.hpp"
#include "overseg/regions.hpp"

namespace overseg {

namespace {

struct Nbr {
    std::int32_t id;
    float w;  // summed weight of the edges to that region
};

// The best merge of one region (its owner) with its best partner nb, and its key
// (16 bytes: the pair (a, b) = (min, max) of owner and nb is derived).
struct Cand {
    double key;
    std::int32_t owner, nb;
    std::int32_t a() const { return std::min(owner, nb); }
    std::int32_t b() const { return std::max(owner, nb); }
};

// Total order: key, then (a, b), then owner (two owners may hold the same pair).
inline bool cand_less(const Cand& x, const Cand& y) {
    if (x.key != y.key) return x.key < y.key;
    if (x.a() != y.a()) return x.a() < y.a();
    if (x.b() != y.b()) return x.b() < y.b();
    return x.owner < y.owner;
}

// Indexed 4-ary min-heap with at most one entry per owner: set / erase / pop in
// O(log4 n), entries stored inline so that sifting reads contiguous memory.
class CandHeap {
public:
    explicit CandHeap(std::size_t n) : where_(n, -1) {}
    bool empty() const { return h_.empty(); }
    const Cand& top() const { return h_.front(); }
    void build(std::vector<Cand>&& items) {
        h_ = std::move(items);
        for (std::size_t i = 0; i < h_.size(); ++i) where_[h_[i].owner] = static_cast<std::int32_t>(i);
        if (h_.size() > 1)
            for (std::size_t i = (h_.size() - 2) / 4 + 1; i-- > 0;) down(i);
    }
    void set(const Cand& c) {
        const std::int32_t w = where_[c.owner];
        if (w < 0) {
            h_.push_back(c);
            where_[c.owner] = static_cast<std::int32_t>(h_.size() - 1);
            up(h_.size() - 1);
            return;
        }
        const std::size_t i = static_cast<std::size_t>(w);
        const bool smaller = cand_less(c, h_[i]);
        h_[i] = c;
        if (smaller) up(i); else down(i);
    }
    void erase(std::int32_t owner) {
        const std::int32_t w = where_[owner];
        if (w < 0) return;
        const std::size_t i = static_cast<std::size_t>(w);
        where_[owner] = -1;
        const Cand last = h_.back();
        h_.pop_back();
        if (i == h_.size()) return;
        h_[i] = last;
        where_[last.owner] = static_cast<std::int32_t>(i);
        if (i > 0 && cand_less(h_[i], h_[(i - 1) / 4])) up(i); else down(i);
    }

private:
    void place(std::size_t i, const Cand& c) {
        h_[i] = c;
        where_[c.owner] = static_cast<std::int32_t>(i);
    }
    void up(std::size_t i) {
        const Cand c = h_[i];
        while (i > 0) {
            const std::size_t p = (i - 1) / 4;
            if (!cand_less(c, h_[p])) break;
            place(i, h_[p]);
            i = p;
        }
        place(i, c);
    }
    void down(std::size_t i) {
        const Cand c = h_[i];
        const std::size_t n = h_.size();
        for (;;) {
            const std::size_t first = 4 * i + 1;
            if (first >= n) break;
            std::size_t best = first;
            const std::size_t last = std::min(first + 4, n);
            for (std::size_t j = first + 1; j < last; ++j)
                if (cand_less(h_[j], h_[best])) best = j;
            if (!cand_less(h_[best], c)) break;
            place(i, h_[best]);
            i = best;
        }
        place(i, c);
    }
    std::vector<Cand> h_;
    std::vector<std::int32_t> where_;
};

// Adjacency in compressed rows: region r's neighbours are adj[off[r] .. off[r + 1]).
// Allocator that leaves trivially constructible elements uninitialised on resize (the
// rows are written right after, in parallel: no serial zeroing pass).
template <class V>
struct NoInit : std::allocator<V> {
    using value_type = V;
    template <class U>
    struct rebind {
        using other = NoInit<U>;
    };
    NoInit() = default;
    template <class U>
    NoInit(const NoInit<U>&) {}
    template <class U, class... A>
    void construct(U* p, A&&... a) {
        if constexpr (sizeof...(A) == 0) ::new (static_cast<void*>(p)) U;
        else ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
    }
};

struct Csr {
    std::vector<std::size_t, NoInit<std::size_t>> off;
    std::vector<Nbr, NoInit<Nbr>> adj;
    // unit: rows hold ids only (every boundary weight 1), half the memory of adj
    bool unit = false;
    std::vector<std::int32_t, NoInit<std::int32_t>> ids;
    // unit rows -> weighted rows (same order)
    void to_weighted() {
        if (!unit) return;
        adj.resize(ids.size());
        for (std::size_t q = 0; q < ids.size(); ++q) adj[q] = {ids[q], 1.0f};
        decltype(ids)().swap(ids);
        unit = false;
    }
};

// Unique undirected edges (u < v, duplicates summed) as symmetric rows. Rows list the
// neighbours in increasing id order. Input already in that form (the output of
// symmetric_edges: u < v, strictly increasing, no edge weights) skips the sort, and with
// allow_unit gives unit rows (ids only). Also checks the ids are in [0, n).
template <class I>
inline Csr build_csr(const I* edges, std::size_t e, const double* edge_weights, std::size_t n, int threads,
                     bool allow_unit) {
    Csr g;
    bool sorted = edge_weights == nullptr;
    {
        // one parallel pass: ids in range, and whether the input is sorted unique u < v
        const std::size_t chunks = fixed_chunks(e);
        std::vector<std::uint8_t> ok(std::max<std::size_t>(chunks, 1), 1), in_range(ok.size(), 1);
        parallel_chunks(e, chunks, threads, [&](std::size_t b, std::size_t en, std::size_t c) {
            bool srt = sorted, rng = true;
            for (std::size_t k = b; k < en; ++k) {
                const I u = edges[2 * k], v = edges[2 * k + 1];
                rng &= u >= 0 && v >= 0 && static_cast<std::size_t>(u) < n && static_cast<std::size_t>(v) < n;
                if (srt) {
                    if (u >= v) srt = false;
                    else if (k > 0) {
                        const I pu = edges[2 * k - 2], pv = edges[2 * k - 1];
                        if (pu > u || (pu == u && pv >= v)) srt = false;
                    }
                }
            }
            ok[c] = srt;
            in_range[c] = rng;
        });
        for (std::size_t c = 0; c < ok.size(); ++c) {
            require(in_range[c] != 0, "edges: node id out of range [0, n)");
            sorted = sorted && ok[c];
        }
    }
    if (sorted) {
        // Counting sort into rows, in parallel over P edge ranges that own whole runs of one
        // first endpoint u: row x = its lower neighbours (edges (u, x), in edge order, i.e.
        // increasing u) then its upper ones (the run of edges (x, v)). Positions are fixed by
        // that order, so the rows do not depend on P.
        const int P = e < (std::size_t(1) << 18) ? 1 : std::min(resolve_threads(threads), 8);
        std::vector<std::size_t> eb(static_cast<std::size_t>(P) + 1, e);
        eb[0] = 0;
        for (int t = 1; t < P; ++t) {
            std::size_t k = std::max(eb[static_cast<std::size_t>(t) - 1], e * static_cast<std::size_t>(t) / static_cast<std::size_t>(P));
            while (k > 0 && k < e && edges[2 * k] == edges[2 * k - 2]) ++k;
            eb[static_cast<std::size_t>(t)] = k;
        }
        // low[t][x]: edges (u, x) in range t; up[x]: run length of edges (x, v)
        std::vector<std::vector<std::uint32_t, NoInit<std::uint32_t>>> low(static_cast<std::size_t>(P));
        std::vector<std::uint32_t, NoInit<std::uint32_t>> up;
        resize_big(up, n);
        parallel_chunks(static_cast<std::size_t>(P), static_cast<std::size_t>(P), P, [&](std::size_t t, std::size_t, std::size_t) {
            auto& l = low[t];
            resize_big(l, n);
            std::fill(l.begin(), l.end(), 0u);
            // up[] of the nodes in [n t / P, n (t+1) / P) zeroed here; written below only after
            // the barrier of this parallel_chunks call
            std::fill(up.begin() + static_cast<std::ptrdiff_t>(n * t / static_cast<std::size_t>(P)),
                      up.begin() + static_cast<std::ptrdiff_t>(n * (t + 1) / static_cast<std::size_t>(P)), 0u);
        });
        parallel_chunks(static_cast<std::size_t>(P), static_cast<std::size_t>(P), P, [&](std::size_t t, std::size_t, std::size_t) {
            auto& l = low[t];
            for (std::size_t k = eb[t]; k < eb[t + 1]; ++k) {
                ++l[static_cast<std::size_t>(edges[2 * k + 1])];
                ++up[static_cast<std::size_t>(edges[2 * k])];
            }
        });
        // degrees -> offsets (two-pass parallel prefix); low[t][x] -> start of range t's
        // entries in row x (relative), up[x] -> start of the upper part (relative)
        resize_big(g.off, n + 1);
        const int Q = resolve_threads(threads);
        const std::size_t nc = static_cast<std::size_t>(Q);
        std::vector<std::size_t> part(nc + 1, 0);
        parallel_chunks(n, nc, Q, [&](std::size_t b, std::size_t en, std::size_t c) {
            std::size_t s = 0;
            for (std::size_t x = b; x < en; ++x) {
                std::uint32_t acc = 0;
                for (int t = 0; t < P; ++t) {
                    const std::uint32_t d = low[static_cast<std::size_t>(t)][x];
                    low[static_cast<std::size_t>(t)][x] = acc;
                    acc += d;
                }
                const std::uint32_t deg = acc + up[x];
                up[x] = acc;
                g.off[x + 1] = deg;
                s += deg;
            }
            part[c + 1] = s;
        });
        for (std::size_t c = 0; c < nc; ++c) part[c + 1] += part[c];
        g.off[0] = 0;
        parallel_chunks(n, nc, Q, [&](std::size_t b, std::size_t en, std::size_t c) {
            std::size_t s = part[c];
            for (std::size_t x = b; x < en; ++x) {
                s += g.off[x + 1];
                g.off[x + 1] = s;
            }
        });
        auto fill = [&](auto* dst, auto make) {
            parallel_chunks(static_cast<std::size_t>(P), static_cast<std::size_t>(P), P, [&](std::size_t t, std::size_t, std::size_t) {
                auto& l = low[t];
                for (std::size_t k = eb[t]; k < eb[t + 1]; ++k) {
                    const auto u = static_cast<std::size_t>(edges[2 * k]), v = static_cast<std::size_t>(edges[2 * k + 1]);
                    dst[g.off[v] + l[v]++] = make(static_cast<std::int32_t>(u));
                    dst[g.off[u] + up[u]++] = make(static_cast<std::int32_t>(v));
                }
            });
        };
        if (allow_unit) {
            g.unit = true;
            resize_big(g.ids, g.off[n]);
            fill(g.ids.data(), [](std::int32_t x) { return x; });
        } else {
            resize_big(g.adj, g.off[n]);
            fill(g.adj.data(), [](std::int32_t x) { return Nbr{x, 1.0f}; });
        }
        return g;
    }
    g.off.assign(n + 1, 0);
    std::vector<std::uint64_t> keys;
    std::vector<std::uint32_t> idx;
    keys.reserve(e);
    idx.reserve(e);
    for (std::size_t k = 0; k < e; ++k) {
        std::uint64_t u = static_cast<std::uint64_t>(edges[2 * k]), v = static_cast<std::uint64_t>(edges[2 * k + 1]);
        if (u == v) continue;
        if (u > v) std::swap(u, v);
        keys.push_back((u << 32) | v);
        idx.push_back(static_cast<std::uint32_t>(k));
    }
    radix_sort_pairs(keys, idx, 32 + bit_width_u64(n), threads);
    for (std::size_t i = 0; i < keys.size(); ++i)
        if (i == 0 || keys[i] != keys[i - 1]) {
            ++g.off[(keys[i] >> 32) + 1];
            ++g.off[(keys[i] & 0xffffffffu) + 1];
        }
    for (std::size_t i = 0; i < n; ++i) g.off[i + 1] += g.off[i];
    g.adj.resize(g.off[n]);
    std::vector<std::size_t> pos(g.off.begin(), g.off.end() - 1);
    for (std::size_t i = 0; i < keys.size();) {
        std::size_t j = i;
        double s = 0.0;
        while (j < keys.size() && keys[j] == keys[i]) {
            s += edge_weights ? edge_weights[idx[j]] : 1.0;
            ++j;
        }
        const auto u = static_cast<std::int32_t>(keys[i] >> 32), v = static_cast<std::int32_t>(keys[i] & 0xffffffffu);
        g.adj[pos[u]++] = {v, static_cast<float>(s)};
        g.adj[pos[v]++] = {u, static_cast<float>(s)};
        i = j;
    }
    return g;
}

// Merge key of regions with means ma, mb, masses wa, wb and shared boundary s (see cluster.hpp).
// Squared distance, summed in index order (the same rounding for every c); common widths
// get a fixed-length loop the compiler unrolls.
template <class T>
inline double sqdist_n(const T* ma, const T* mb, std::size_t c) {
    double d2 = 0.0;
    for (std::size_t j = 0; j < c; ++j) {
        const double d = static_cast<double>(ma[j]) - static_cast<double>(mb[j]);
        d2 += d * d;
    }
    return d2;
}

#if defined(__SSE2__) || defined(_M_X64)
// float x 8: the differences and squares two lanes at a time (cvtps2pd, subpd, mulpd: the
// same IEEE operations as the scalar loop), then summed in index order as sqdist_n does:
// bit-identical to it.
inline double sqdist8(const float* ma, const float* mb) {
    const __m128 a0 = _mm_loadu_ps(ma), a1 = _mm_loadu_ps(ma + 4);
    const __m128 b0 = _mm_loadu_ps(mb), b1 = _mm_loadu_ps(mb + 4);
    const __m128d d0 = _mm_sub_pd(_mm_cvtps_pd(a0), _mm_cvtps_pd(b0));
    const __m128d d1 = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(a0, a0)), _mm_cvtps_pd(_mm_movehl_ps(b0, b0)));
    const __m128d d2 = _mm_sub_pd(_mm_cvtps_pd(a1), _mm_cvtps_pd(b1));
    const __m128d d3 = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(a1, a1)), _mm_cvtps_pd(_mm_movehl_ps(b1, b1)));
    const __m128d s0 = _mm_mul_pd(d0, d0), s1 = _mm_mul_pd(d1, d1), s2 = _mm_mul_pd(d2, d2), s3 = _mm_mul_pd(d3, d3);
    double d2s = 0.0;
    d2s += _mm_cvtsd_f64(s0);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s0, s0));
    d2s += _mm_cvtsd_f64(s1);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s1, s1));
    d2s += _mm_cvtsd_f64(s2);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s2, s2));
    d2s += _mm_cvtsd_f64(s3);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s3, s3));
    return d2s;
}
#define OVERSEG_SQDIST8 1
#endif

template <class T>
inline double sqdist_fixed8(const T* ma, const T* mb) {
#ifdef OVERSEG_SQDIST8
    if constexpr (std::is_same<T, float>::value) return sqdist8(ma, mb);
#endif
    return sqdist_n(ma, mb, 8);
}

template <class T>
inline double sqdist(const T* ma, const T* mb, std::size_t c) {
    switch (c) {  // a constant width per case: the inlined loop is unrolled
        case 3: return sqdist_n(ma, mb, 3);
        case 4: return sqdist_n(ma, mb, 4);
        case 6: return sqdist_n(ma, mb, 6);
        case 7: return sqdist_n(ma, mb, 7);
        case 8: return sqdist_fixed8(ma, mb);
        case 9: return sqdist_n(ma, mb, 9);
        default: return sqdist_n(ma, mb, c);
    }
}

template <class T>
inline double pair_key(const T* ma, const T* mb, std::size_t c, double wa, double wb, double shared,
                       const ClusterOptions& opt, double w_ref) {
    const double d2 = sqdist(ma, mb, c);
    const double ws = wa + wb;
    double k = wa * wb / ws * d2;
    if (opt.size_exponent != 0.0) k *= std::pow(ws / w_ref, opt.size_exponent);
    if (opt.boundary_exponent != 0.0) k /= std::pow(std::max(shared, 1e-12), opt.boundary_exponent);
    if (opt.boundary_weight != 0.0) k -= opt.boundary_weight * shared;
    return k;
}

// (key, lo, hi) lexicographic order of candidate pairs.
inline bool pair_before(double k1, std::int32_t a1, std::int32_t b1, double k2, std::int32_t a2, std::int32_t b2) {
    if (k1 != k2) return k1 < k2;
    if (a1 != a2) return a1 < a2;
    return b1 < b2;
}

// Best partner (smallest (key, lo, hi)) of the rows [b, e) of g: the key of pair_key, with
// the width C (0: c at run time), the row layout (UNIT: ids only) and PLAIN (all knobs 0:
// key = dH, the same expression as pair_key) fixed at compile time.
template <class T, int C, bool UNIT, bool PLAIN>
void best_rows(const Csr& g, const T* __restrict mean, const double* __restrict w, std::size_t c_rt,
               const ClusterOptions& opt, double w_ref, std::size_t b, std::size_t e, std::int32_t* __restrict best,
               double* __restrict bkey) {
    const std::size_t c = C > 0 ? static_cast<std::size_t>(C) : c_rt;
    const std::size_t* __restrict off = g.off.data();
    const std::int32_t* __restrict ids = UNIT ? g.ids.data() : nullptr;
    const Nbr* __restrict adj = UNIT ? nullptr : g.adj.data();
    for (std::size_t i = b; i < e; ++i) {
        const auto r = static_cast<std::int32_t>(i);
        const T* mr = mean + i * c;
        const double wr = w ? w[i] : 1.0;
        double bk = 0.0;
        std::int32_t bn = -1;
        const std::size_t q0 = off[i], q1 = off[i + 1];
        for (std::size_t q = q0; q < q1; ++q) {
            const std::int32_t x = UNIT ? ids[q] : adj[q].id;
            const T* mx = mean + static_cast<std::size_t>(x) * c;
            const double wx = w ? w[x] : 1.0;
            double k;
            if (PLAIN) {
                const double d2 = C == 8 ? sqdist_fixed8(mr, mx) : C > 0 ? sqdist_n(mr, mx, static_cast<std::size_t>(C)) : sqdist(mr, mx, c);
                const double ws = wr + wx;
                k = wr * wx / ws * d2;
            } else {
                k = pair_key(mr, mx, c, wr, wx, UNIT ? 1.0 : static_cast<double>(adj[q].w), opt, w_ref);
            }
            if (bn < 0 || pair_before(k, std::min(r, x), std::max(r, x), bk, std::min(r, bn), std::max(r, bn))) {
                bk = k;
                bn = x;
            }
        }
        best[i] = bn;
        bkey[i] = bk;
    }
}

// One synchronous coarsening round over a snapshot: every region finds its best partner
// (the greedy key and tie-break), mutual-best pairs with key <= regularization merge (at
// most max_merges of them, the cheapest by (key, lo, hi)), and the graph is contracted.
// Region ids stay ordered by smallest member node (new id = rank of the pair's smaller
// id), so ties break as in the exact greedy. mean / w: current level (w nullptr = all 1).
// Fills newid (old region -> new region) and the next level; returns the merge count.
// Every step is per region or in a fixed order: the result does not depend on threads.
template <class T>
std::size_t coarsen_round(const Csr& g, const T* mean, const double* w, std::size_t c, const ClusterOptions& opt,
                          double w_ref, std::size_t max_merges, bool stars, int threads, std::vector<std::int32_t>& newid,
                          Csr& out, std::vector<T>& out_mean, std::vector<double>& out_w) {
    const std::size_t m = g.off.size() - 1;
    auto wt = [&](std::size_t r) { return w ? w[r] : 1.0; };
    const bool unit = g.unit;
    // every entry written below (no serial zeroing)
    std::vector<std::int32_t, NoInit<std::int32_t>> best(m);
    std::vector<double, NoInit<double>> bkey(m);
    const bool plain = opt.size_exponent == 0.0 && opt.boundary_exponent == 0.0 && opt.boundary_weight == 0.0;
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        // the width, the row layout and the knobs fixed per instantiation: no per-edge switch
        if (c == 8) {
            if (unit) {
                if (plain) best_rows<T, 8, true, true>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
                else best_rows<T, 8, true, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
            } else {
                if (plain) best_rows<T, 8, false, true>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
                else best_rows<T, 8, false, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
            }
        } else {
            if (unit) best_rows<T, 0, true, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
            else best_rows<T, 0, false, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
        }
    });
    // Global order: the greedy still has to make m - n_target merges from here, which it takes
    // from the cheapest regions, so only pairs with a key below the (m - n_target) / m
    // quantile of the regions' best keys (estimated on a fixed subsample) merge this round;
    // regions in costly places stay small, as in the greedy order.
    double limit = opt.regularization;
    if (opt.n_target > 0) {
        const std::size_t stride = std::max<std::size_t>(1, m / 262144);
        std::vector<double> sample;
        sample.reserve(m / stride + 1);
        for (std::size_t i = 0; i < m; i += stride)
            if (best[i] >= 0) sample.push_back(bkey[i]);
        if (!sample.empty()) {
            const double q = static_cast<double>(m - std::min<std::size_t>(m, static_cast<std::size_t>(opt.n_target))) /
                             static_cast<double>(m);
            const auto at = static_cast<std::size_t>(q * static_cast<double>(sample.size() - 1));
            std::nth_element(sample.begin(), sample.begin() + static_cast<std::ptrdiff_t>(at), sample.end());
            limit = std::min(limit, sample[at]);
        }
    }
    // partner[r]: the region r merges with this round, or -1.
    std::vector<std::int32_t>& partner = newid;
    resize_big(partner, m);  // every entry written below
    const std::size_t chunks = fixed_chunks(m);
    std::vector<std::size_t> cnt(std::max<std::size_t>(chunks, 1), 0);
    parallel_chunks(m, chunks, threads, [&](std::size_t b, std::size_t e, std::size_t ch) {
        std::size_t k = 0;
        for (std::size_t i = b; i < e; ++i) {
            const std::int32_t x = best[i];
            if (x >= 0 && best[static_cast<std::size_t>(x)] == static_cast<std::int32_t>(i) && bkey[i] <= limit) {
                partner[i] = x;
                k += static_cast<std::size_t>(x) > i;
            } else {
                partner[i] = -1;
            }
        }
        cnt[ch] = k;
    });
    std::size_t pairs = 0;
    for (std::size_t k : cnt) pairs += k;
    if (pairs > max_merges) {
        // keep the cheapest max_merges pairs
        std::vector<std::pair<double, std::int32_t>> cand;
        cand.reserve(pairs);
        for (std::size_t i = 0; i < m; ++i)
            if (partner[i] > static_cast<std::int32_t>(i)) cand.push_back({bkey[i], static_cast<std::int32_t>(i)});
        std::sort(cand.begin(), cand.end(), [&](const auto& x, const auto& y) {
            return pair_before(x.first, x.second, partner[x.second], y.first, y.second, partner[y.second]);
        });
        for (std::size_t q = max_merges; q < cand.size(); ++q) {
            const std::int32_t a = cand[q].second;
            partner[static_cast<std::size_t>(partner[a])] = -1;
            partner[a] = -1;
        }
        pairs = max_merges;
    }
    // Satellites (early rounds only, see cluster.hpp): an unmatched region whose best partner
    // is matched joins that pair's group when its key is below the limit too.
    std::vector<std::int32_t, NoInit<std::int32_t>> grp(m);  // every entry written below
    std::size_t merges = pairs;
    if (stars) {
        std::vector<std::size_t> sc(std::max<std::size_t>(chunks, 1), 0);
        parallel_chunks(m, chunks, threads, [&](std::size_t b, std::size_t e, std::size_t ch) {
            std::size_t k = 0;
            for (std::size_t i = b; i < e; ++i) {
                const std::int32_t p = partner[i], x = best[i];
                if (p >= 0) grp[i] = std::min(static_cast<std::int32_t>(i), p);
                else if (x >= 0 && partner[static_cast<std::size_t>(x)] >= 0 && bkey[i] <= limit) {
                    grp[i] = std::min(x, partner[static_cast<std::size_t>(x)]);
                    ++k;
                } else grp[i] = static_cast<std::int32_t>(i);
            }
            sc[ch] = k;
        });
        for (std::size_t k : sc) merges += k;
        if (merges > max_merges) stars = false;
    }
    if (!stars) {
        merges = pairs;
        parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i)
                grp[i] = partner[i] >= 0 ? std::min(static_cast<std::int32_t>(i), partner[i]) : static_cast<std::int32_t>(i);
        });
    }
    if (merges == 0) return 0;
    decltype(bkey)().swap(bkey);
    const std::size_t M = m - merges;
    // New ids in order of smallest member; member lists in increasing id order. ub[R]: start
    // of row R at upper-bound offsets (summed member degrees).
    std::vector<std::int32_t>& nid = partner;  // old region -> new region
    std::vector<std::int32_t, NoInit<std::int32_t>> members(m);
    std::vector<std::size_t, NoInit<std::size_t>> moff(M + 1), ub(M + 1);
    if (!stars) {
        // singletons and pairs only, a group's smallest member is grp[i] == i (the root):
        // ids by a two-pass parallel count over fixed chunks (root i in chunk ch gets the
        // next id after the roots of the chunks before)
        struct Acc {
            std::size_t roots = 0, mem = 0, deg = 0;
        };
        std::vector<Acc> acc(std::max<std::size_t>(chunks, 1));
        auto deg = [&](std::size_t u) { return g.off[u + 1] - g.off[u]; };
        parallel_chunks(m, chunks, threads, [&](std::size_t b, std::size_t e, std::size_t ch) {
            Acc a;
            for (std::size_t i = b; i < e; ++i) {
                if (grp[i] != static_cast<std::int32_t>(i)) continue;
                ++a.roots;
                a.deg += deg(i);
                const std::int32_t p = partner[i];
                if (p >= 0) {
                    ++a.mem;
                    a.deg += deg(static_cast<std::size_t>(p));
                }
                ++a.mem;
            }
            acc[ch] = a;
        });
        Acc run;
        for (auto& a : acc) {
            const Acc x = a;
            a = run;
            run.roots += x.roots;
            run.mem += x.mem;
            run.deg += x.deg;
        }
        moff[M] = m;
        ub[M] = run.deg;
        parallel_chunks(m, chunks, threads, [&](std::size_t b, std::size_t e, std::size_t ch) {
            std::size_t R = acc[ch].roots, mp = acc[ch].mem, d = acc[ch].deg;
            for (std::size_t i = b; i < e; ++i) {
                if (grp[i] != static_cast<std::int32_t>(i)) continue;
                const std::int32_t p = partner[i];
                moff[R] = mp;
                ub[R] = d;
                members[mp++] = static_cast<std::int32_t>(i);
                d += deg(i);
                nid[i] = static_cast<std::int32_t>(R);
                if (p >= 0) {  // p > i: its chunk skips it (grp[p] != p), never reads partner[p]
                    members[mp++] = p;
                    d += deg(static_cast<std::size_t>(p));
                    nid[static_cast<std::size_t>(p)] = static_cast<std::int32_t>(R);
                }
                ++R;
            }
        });
    } else {
        auto& gid = best;  // group (root) -> new id
        std::fill(gid.begin(), gid.end(), -1);
        std::fill(moff.begin(), moff.end(), 0);
        std::int32_t next = 0;
        for (std::size_t i = 0; i < m; ++i) {
            std::int32_t& id = gid[static_cast<std::size_t>(grp[i])];
            if (id < 0) id = next++;
            ++moff[static_cast<std::size_t>(id) + 1];
        }
        for (std::size_t R = 0; R < M; ++R) moff[R + 1] += moff[R];
        {
            std::vector<std::size_t> fill(moff.begin(), moff.end() - 1);
            for (std::size_t i = 0; i < m; ++i) {
                const std::int32_t R = gid[static_cast<std::size_t>(grp[i])];
                nid[i] = R;
                members[fill[static_cast<std::size_t>(R)]++] = static_cast<std::int32_t>(i);
            }
        }
        ub[0] = 0;
        parallel_for(M, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t R = b; R < e; ++R) {
                std::size_t d = 0;
                for (std::size_t q = moff[R]; q < moff[R + 1]; ++q) {
                    const auto u = static_cast<std::size_t>(members[q]);
                    d += g.off[u + 1] - g.off[u];
                }
                ub[R + 1] = d;
            }
        });
        for (std::size_t R = 0; R < M; ++R) ub[R + 1] += ub[R];
    }
    decltype(grp)().swap(grp);
    resize_big(out_mean, M * c);
    resize_big(out_w, M);
    out.unit = false;
    decltype(out.ids)().swap(out.ids);
    resize_big(out.adj, ub[M]);
    resize_big(out.off, M + 1);
    out.off[0] = 0;
    // Each thread packs its rows forward from its first upper bound (cursor), so the pages
    // between the threads' packed blocks are never touched (lower peak RSS, fewer page
    // faults); the blocks are moved into place after. Duplicates are summed through a
    // per-thread position array over the new ids (no sort): a row lists its neighbours in
    // order of first appearance (members in id order, each member's row in order), the
    // same for any thread count.
    const std::size_t nth = std::min<std::size_t>(static_cast<std::size_t>(resolve_threads(threads)), M);
    std::vector<std::size_t> rend(nth, 0);
    parallel_for(M, threads, [&](std::size_t b, std::size_t e, std::size_t t) {
        std::vector<double> acc(c);
        std::vector<std::int32_t, NoInit<std::int32_t>> pos(M);
        std::fill(pos.begin(), pos.end(), -1);
        std::vector<double> sum(256);
        std::size_t cur = ub[b];
        for (std::size_t R = b; R < e; ++R) {
            const std::size_t m0 = moff[R], m1 = moff[R + 1];
            if (m1 - m0 == 1) {
                const auto ua = static_cast<std::size_t>(members[m0]);
                std::copy(mean + ua * c, mean + (ua + 1) * c, out_mean.begin() + R * c);
                out_w[R] = wt(ua);
            } else {
                std::fill(acc.begin(), acc.end(), 0.0);
                double ws = 0.0;
                for (std::size_t q = m0; q < m1; ++q) {
                    const auto u = static_cast<std::size_t>(members[q]);
                    const double wu = wt(u);
                    ws += wu;
                    for (std::size_t j = 0; j < c; ++j) acc[j] += wu * static_cast<double>(mean[u * c + j]);
                }
                for (std::size_t j = 0; j < c; ++j) out_mean[R * c + j] = static_cast<T>(acc[j] / ws);
                out_w[R] = ws;
            }
            const std::size_t need = ub[R + 1] - ub[R];
            if (sum.size() < need) sum.resize(2 * need);
            Nbr* row = out.adj.data() + cur;
            double* sm = sum.data();
            std::int32_t* ps = pos.data();
            const auto self = static_cast<std::int32_t>(R);
            std::int32_t k = 0;
            for (std::size_t mq = m0; mq < m1; ++mq) {
                const auto ur = static_cast<std::size_t>(members[mq]);
                const std::size_t q0 = g.off[ur], q1 = g.off[ur + 1];
                for (std::size_t q = q0; q < q1; ++q) {
                    const std::int32_t y = nid[static_cast<std::size_t>(unit ? g.ids[q] : g.adj[q].id)];
                    if (y == self) continue;
                    const double wq = unit ? 1.0 : static_cast<double>(g.adj[q].w);
                    const std::int32_t p = ps[y];
                    if (p < 0) {
                        ps[y] = k;
                        row[k].id = y;
                        sm[k++] = wq;
                    } else {
                        sm[p] += wq;
                    }
                }
            }
            for (std::int32_t i = 0; i < k; ++i) {
                row[i].w = static_cast<float>(sm[i]);
                ps[row[i].id] = -1;
            }
            out.off[R + 1] = static_cast<std::size_t>(k);
            cur += static_cast<std::size_t>(k);
        }
        rend[t] = cur;
    });
    for (std::size_t R = 0; R < M; ++R) out.off[R + 1] += out.off[R];
    for (std::size_t t = 0; t < nth; ++t) {
        const std::size_t b = M * t / nth;  // parallel_for's bounds
        const std::size_t src = ub[b], dst = out.off[b];
        if (src != dst && rend[t] > src)
            std::memmove(out.adj.data() + dst, out.adj.data() + src, (rend[t] - src) * sizeof(Nbr));
    }
    out.adj.resize(out.off[M]);
    return merges;
}

// Exact global greedy on a graph in compressed rows. Region lists live in their CSR row
// (shrunk in place when resolved) until a merged list outgrows it, then in a pooled
// overflow vector.
template <class T>
class Agglomerator {
public:
    Agglomerator(std::size_t n, std::size_t c, Csr&& g, std::vector<T>&& mean, std::vector<double>&& w,
                 const ClusterOptions& opt, double w_ref)
        : n_(n), c_(c), opt_(opt), g_(std::move(g)), mean_(std::move(mean)), w_(std::move(w)), parent_(n),
          len_(n), slot_(n, -1), pos_(n, -1), best_(n, Best{0.0, -1}), heap_(n), w_ref_(w_ref) {
        for (std::size_t i = 0; i < n; ++i) {
            parent_[i] = static_cast<std::int32_t>(i);
            len_[i] = static_cast<std::int32_t>(g_.off[i + 1] - g_.off[i]);
        }
    }

    double key(std::int32_t a, std::int32_t b, double shared) const {
        return pair_key(mean_.data() + static_cast<std::size_t>(a) * c_, mean_.data() + static_cast<std::size_t>(b) * c_,
                        c_, w_[a], w_[b], shared, opt_, w_ref_);
    }

    // Runs the greedy down to target regions; returns the root region of every region.
    std::vector<std::int32_t> run(std::size_t target, int threads) {
        // Initial best partner of every region (costs in parallel, independent of threads).
        parallel_for(n_, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i) best_of(static_cast<std::int32_t>(i));
        });
        {
            std::vector<Cand> items;
            items.reserve(n_);
            for (std::size_t i = 0; i < n_; ++i)
                if (best_[i].nb >= 0) items.push_back(entry(static_cast<std::int32_t>(i)));
            heap_.build(std::move(items));
        }
        std::size_t regions = n_;
        while (regions > target && !heap_.empty()) {
            const Cand cd = heap_.top();
            if (cd.key > opt_.regularization) break;
            merge(cd.a(), cd.b());
            --regions;
        }
        std::vector<std::int32_t> root(n_);
        for (std::size_t i = 0; i < n_; ++i) root[i] = find(static_cast<std::int32_t>(i));
        return root;
    }

private:
    struct Best {
        double key;
        std::int32_t nb;  // -1: no neighbour
    };

    Nbr* list(std::int32_t r) {
        const std::int32_t s = slot_[r];
        return s < 0 ? g_.adj.data() + g_.off[r] : pool_[static_cast<std::size_t>(s)].data();
    }

    Cand entry(std::int32_t r) const { return {best_[r].key, r, best_[r].nb}; }

    // Best partner of r over its resolved, duplicate-free neighbour list.
    void best_of(std::int32_t r) {
        Best bs{0.0, -1};
        const Nbr* l = list(r);
        for (std::int32_t q = 0; q < len_[r]; ++q) {
            const Nbr& nb = l[q];
            const double k = key(r, nb.id, nb.w);
            if (bs.nb < 0 || pair_before(k, std::min(r, nb.id), std::max(r, nb.id), bs.key, std::min(r, bs.nb),
                                         std::max(r, bs.nb)))
                bs = {k, nb.id};
        }
        best_[r] = bs;
    }

    void set_best(std::int32_t r) {
        if (best_[r].nb >= 0) heap_.set(entry(r));
        else heap_.erase(r);
    }

    std::int32_t find(std::int32_t x) {
        while (parent_[x] != x) {
            parent_[x] = parent_[parent_[x]];
            x = parent_[x];
        }
        return x;
    }

    // Resolves stale ids of src[0..len) (duplicates summed, r itself dropped), appending to
    // out at out[base..]; returns the new length. In place when out == src and base == 0.
    std::int32_t resolve_into(std::int32_t r, const Nbr* src, std::int32_t len, Nbr* out, std::int32_t base) {
        std::int32_t k = base;
        for (std::int32_t q = 0; q < len; ++q) {
            const Nbr nb = src[q];
            const std::int32_t x = find(nb.id);
            if (x == r) continue;
            std::int32_t& p = pos_[x];
            if (p < 0) {
                p = k;
                out[k++] = {x, nb.w};
            } else {
                out[p].w += nb.w;
            }
        }
        return k;
    }

    void clear_pos(const Nbr* l, std::int32_t len) {
        for (std::int32_t q = 0; q < len; ++q) pos_[l[q].id] = -1;
    }

    void release(std::int32_t r) {
        const std::int32_t s = slot_[r];
        if (s < 0) return;
        std::vector<Nbr>().swap(pool_[static_cast<std::size_t>(s)]);
        free_.push_back(s);
        slot_[r] = -1;
    }

    void merge(std::int32_t a, std::int32_t b) {
        // a < b: b joins a.
        const double wa = w_[a], wb = w_[b], ws = wa + wb;
        T* ma = mean_.data() + static_cast<std::size_t>(a) * c_;
        const T* mb = mean_.data() + static_cast<std::size_t>(b) * c_;
        for (std::size_t j = 0; j < c_; ++j)
            ma[j] = static_cast<T>((wa * static_cast<double>(ma[j]) + wb * static_cast<double>(mb[j])) / ws);
        w_[a] = ws;
        parent_[b] = a;
        heap_.erase(b);
        // a's list then b's, resolved, into scratch; back into a's storage when it fits.
        scratch_.resize(static_cast<std::size_t>(len_[a]) + static_cast<std::size_t>(len_[b]));
        std::int32_t k = resolve_into(a, list(a), len_[a], scratch_.data(), 0);
        k = resolve_into(a, list(b), len_[b], scratch_.data(), k);
        clear_pos(scratch_.data(), k);
        scratch_.resize(static_cast<std::size_t>(k));
        const std::size_t cap = slot_[a] < 0 ? g_.off[a + 1] - g_.off[a] : pool_[static_cast<std::size_t>(slot_[a])].capacity();
        if (static_cast<std::size_t>(k) <= cap) {
            if (slot_[a] >= 0) pool_[static_cast<std::size_t>(slot_[a])].assign(scratch_.begin(), scratch_.end());
            else std::copy(scratch_.begin(), scratch_.end(), list(a));
        } else {
            if (slot_[a] < 0) {
                if (free_.empty()) {
                    slot_[a] = static_cast<std::int32_t>(pool_.size());
                    pool_.emplace_back();
                } else {
                    slot_[a] = free_.back();
                    free_.pop_back();
                }
            }
            pool_[static_cast<std::size_t>(slot_[a])].swap(scratch_);
        }
        len_[a] = k;
        release(b);
        len_[b] = 0;
        // New best of a; neighbours either compare against a or, when their best was a or b, rescan.
        Best bs{0.0, -1};
        for (std::int32_t q = 0; q < len_[a]; ++q) {
            const Nbr nb = list(a)[q];
            const std::int32_t x = nb.id;
            const double kk = key(a, x, nb.w);
            const std::int32_t lo = std::min(a, x), hi = std::max(a, x);
            if (bs.nb < 0 || pair_before(kk, lo, hi, bs.key, std::min(a, bs.nb), std::max(a, bs.nb))) bs = {kk, x};
            Best& bx = best_[x];
            if (bx.nb == a || bx.nb == b) {
                Nbr* lx = list(x);
                len_[x] = resolve_into(x, lx, len_[x], lx, 0);
                clear_pos(lx, len_[x]);
                best_of(x);
                set_best(x);
            } else if (bx.nb < 0 || pair_before(kk, lo, hi, bx.key, std::min(x, bx.nb), std::max(x, bx.nb))) {
                bx = {kk, a};
                set_best(x);
            }
        }
        best_[a] = bs;
        set_best(a);
    }

    std::size_t n_, c_;
    ClusterOptions opt_;
    Csr g_;
    std::vector<T> mean_;
    std::vector<double> w_;
    std::vector<std::int32_t> parent_, len_, slot_, free_;
    std::vector<std::vector<Nbr>> pool_;
    std::vector<std::int32_t> pos_;
    std::vector<Best> best_;
    std::vector<Nbr> scratch_;
    CandHeap heap_;
    double w_ref_ = 1.0;
};

}  // namespace

template <class T, class I>
std::vector<index_t> cluster_superpoints(const I* edges, std::size_t e, const T* features, std::size_t n,
                                         std::size_t c, const double* weights, const double* edge_weights,
                                         const ClusterOptions& opt, int threads) {
    if (n == 0) return {};
    require(n < (std::size_t(1) << 31), "cluster_superpoints supports at most 2^31 - 1 nodes");
    require(e < (std::size_t(1) << 32), "cluster_superpoints supports at most 2^32 - 1 edges");
    require(opt.n_target > 0 || std::isfinite(opt.regularization), "give n_superpoints or a finite regularization");
    require(opt.coarsen == 0.0 || opt.coarsen >= 1.0, "coarsen must be 0 or >= 1");
    double total = 0.0;
    for (std::size_t i = 0; i < n; ++i) total += weights ? weights[i] : 1.0;
    const double parts = opt.n_target > 0 ? static_cast<double>(opt.n_target) : static_cast<double>(n);
    double w_ref = total / std::max(1.0, parts);
    if (!(w_ref > 0)) w_ref = 1.0;
    const std::size_t target = opt.n_target > 0 ? static_cast<std::size_t>(opt.n_target) : 1;

    Csr g = build_csr(edges, e, edge_weights, n, threads, opt.coarsen > 0.0);
    std::vector<T> mean;
    std::vector<double> w;
    std::vector<std::int32_t> map;  // node -> current region (empty: identity)
    if (opt.coarsen > 0.0) {
        // Coarsening rounds until at most coarsen x target regions remain (count target), or
        // a round merges fewer than 1 % of the regions (then the exact greedy finishes).
        const double stop = opt.n_target > 0 ? opt.coarsen * static_cast<double>(opt.n_target) : 0.0;
        // Satellites while at least kStarRatio x n_target regions remain (count target only).
        constexpr double kStarRatio = 16.0;
        const double stars_above = opt.n_target > 0 ? kStarRatio * static_cast<double>(opt.n_target) : 0.0;
        std::vector<std::int32_t> newid;
        Csr g2;  // the next level, written into the buffers of the level before (ping-pong)
        std::vector<T> mean2;
        std::vector<double> w2;
        for (int round = 0; round < 200; ++round) {
            const std::size_t m = g.off.size() - 1;
            if (static_cast<double>(m) <= stop || m <= target) break;
            const T* mp = mean.empty() ? features : mean.data();
            const double* wp = map.empty() ? weights : w.data();
            const bool stars = stars_above > 0 && static_cast<double>(m) >= stars_above;
            const std::size_t merged =
                coarsen_round(g, mp, wp, c, opt, w_ref, m - target, stars, threads, newid, g2, mean2, w2);
            if (merged == 0) break;
            std::swap(g, g2);
            mean.swap(mean2);
            w.swap(w2);
            if (map.empty()) {
                map.swap(newid);
            } else {
                parallel_for(n, threads, [&](std::size_t b, std::size_t en, std::size_t) {
                    for (std::size_t i = b; i < en; ++i) map[i] = newid[static_cast<std::size_t>(map[i])];
                });
            }
            if (merged * 100 < m) break;
        }
        g2 = Csr();
        g.to_weighted();
        g.adj.shrink_to_fit();
        g.off.shrink_to_fit();
        mean.shrink_to_fit();
        w.shrink_to_fit();
    }
    if (map.empty()) {
        mean.assign(features, features + n * c);
        w.assign(n, 1.0);
        if (weights) std::copy(weights, weights + n, w.begin());
    }
    const std::size_t m = g.off.size() - 1;
    std::vector<std::int32_t> root;
    {
        Agglomerator<T> agg(m, c, std::move(g), std::move(mean), std::move(w), opt, w_ref);
        root = agg.run(target, threads);
    }
    std::vector<index_t> lab(n);
    if (map.empty()) {
        for (std::size_t i = 0; i < n; ++i) lab[i] = root[i];
    } else {
        parallel_for(n, threads, [&](std::size_t b, std::size_t en, std::size_t) {
            for (std::size_t i = b; i < en; ++i) lab[i] = root[static_cast<std::size_t>(map[i])];
        });
    }
    std::vector<index_t> out;
    renumber_by_first(lab.data(), n, out);
    return out;
}

template <class T>
std::vector<index_t> cluster_grid(const T* image, std::size_t h, std::size_t w, std::size_t c,
                                  const std::uint8_t* mask, const ClusterOptions& opt, int threads) {
    const std::size_t hw = h * w;
    std::vector<index_t> out(hw, -1);
    if (hw == 0) return out;
    std::vector<index_t> node(hw, -1);
    std::size_t n = 0;
    for (std::size_t p = 0; p < hw; ++p)
        if (!mask || mask[p]) node[p] = static_cast<index_t>(n++);
    if (n == 0) return out;
    std::vector<T> feats(n * c);
    require(n < (std::size_t(1) << 31), "cluster_grid supports at most 2^31 - 1 pixels");
    std::vector<std::int32_t> edges;  // int32: half the memory (ids < 2^31)
    edges.reserve(4 * n);
    for (std::size_t y = 0; y < h; ++y)
        for (std::size_t x = 0; x < w; ++x) {
            const std::size_t p = y * w + x;
            const index_t u = node[p];
            if (u < 0) continue;
            std::copy(image + p * c, image + (p + 1) * c, feats.begin() + static_cast<std::size_t>(u) * c);
            const auto u32 = static_cast<std::int32_t>(u);
            if (x + 1 < w && node[p + 1] >= 0) { edges.push_back(u32); edges.push_back(static_cast<std::int32_t>(node[p + 1])); }
            if (y + 1 < h && node[p + w] >= 0) { edges.push_back(u32); edges.push_back(static_cast<std::int32_t>(node[p + w])); }
        }
    std::vector<index_t> lab = cluster_superpoints<T, std::int32_t>(edges.data(), edges.size() / 2, feats.data(), n, c, nullptr,
                                                      nullptr, opt, threads);
    for (std::size_t p = 0; p < hw; ++p)
        if (node[p] >= 0) out[p] = lab[static_cast<std::size_t>(node[p])];
    return out;
}

template std::vector<index_t> cluster_superpoints<float, index_t>(const index_t*, std::size_t, const float*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_superpoints<float, std::int32_t>(const std::int32_t*, std::size_t, const float*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_superpoints<double, index_t>(const index_t*, std::size_t, const double*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_superpoints<double, std::int32_t>(const std::int32_t*, std::size_t, const double*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<float>(const float*, std::size_t, std::size_t, std::size_t,
                                                  const std::uint8_t*, const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<double>(const double*, std::size_t, std::size_t, std::size_t,
                                                   const std::uint8_t*, const ClusterOptions&, int);

}  // namespace overseg
