// First-round best partners from the sorted edge list (see cluster_edge_best.hpp).
#include "overseg/cluster_edge_best.hpp"

#include <algorithm>
#include <type_traits>
#include <vector>

#include "overseg/cluster_keys.hpp"
#include "overseg/prefetch.hpp"

namespace overseg {
namespace cluster_detail {

namespace {

constexpr std::size_t kPrefetch = 16;  // edges ahead

struct Spill {
    double key;
    std::int32_t node, nb;
};

// A region takes x (key k) when it has no partner yet or (k, x) comes first.
inline void offer(std::int32_t x, double k, std::int32_t& bn, double& bk) {
    if (partner_before(k, x, bk, bn)) {
        bk = k;
        bn = x;
    }
}

// Edges [k0, k1) whose nodes below n_hi belong to this range; the others are spilled.
template <class T, class I, int C, bool PLAIN>
void edge_range(const I* __restrict edges, std::size_t k0, std::size_t k1, std::size_t n_hi, const T* __restrict mean,
                const double* __restrict w, std::size_t c_rt, const ClusterOptions& opt, double w_ref,
                std::int32_t* __restrict best, double* __restrict bkey, std::vector<Spill>& spill) {
    const std::size_t c = C > 0 ? static_cast<std::size_t>(C) : c_rt;
    std::size_t k = k0;
    while (k < k1) {
        const I u = edges[2 * k];
        const auto r = static_cast<std::int32_t>(u);
        const T* mr = mean + static_cast<std::size_t>(u) * c;
        const double wr = w ? w[u] : 1.0;
        // the lower neighbours' edges came before this run: start from their best
        std::int32_t bn = best[u];
        double bk = bkey[u];
        for (; k < k1 && edges[2 * k] == u; ++k) {
            if (k + kPrefetch < k1) {  // the mean (and mass) of an endpoint kPrefetch ahead,
                // and its best partner, which this edge may update
                const auto xa = static_cast<std::size_t>(edges[2 * (k + kPrefetch) + 1]);
                prefetch_read(mean + xa * c);
                if (w) prefetch_read(w + xa);
                prefetch_write(best + xa);
                prefetch_write(bkey + xa);
            }
            const I v = edges[2 * k + 1];
            const auto x = static_cast<std::int32_t>(v);
            const double key = round_key<T, C, PLAIN>(mr, mean + static_cast<std::size_t>(v) * c, c, wr,
                                                      w ? w[v] : 1.0, 1.0, opt, w_ref);
            offer(x, key, bn, bk);
            if (static_cast<std::size_t>(v) < n_hi) offer(r, key, best[v], bkey[v]);
            else spill.push_back({key, x, r});
        }
        best[u] = bn;
        bkey[u] = bk;
    }
}

#ifdef OVERSEG_SQDIST_PAIR
constexpr std::size_t kBatch = 32;  // edges whose keys are computed before their offers

// edge_range for float32 rows of width C (8, 16) and the plain key (every knob 0): the keys
// of kBatch edges at a time, two per sqdist_pair chain (each bit-identical to round_key),
// then the same offers in the same edge order as edge_range.
template <class I, int C>
void edge_range_batched(const I* __restrict edges, std::size_t k0, std::size_t k1, std::size_t n_hi,
                        const float* __restrict mean, const double* __restrict w, std::int32_t* __restrict best,
                        double* __restrict bkey, std::vector<Spill>& spill) {
    double keys[kBatch];
    std::int32_t u_run = -1, bn = -1;  // the run of u in progress and its best so far
    double bk = 0.0;
    for (std::size_t k = k0; k < k1;) {
        const std::size_t kb = std::min(k1, k + kBatch), nb = kb - k;
        for (std::size_t q = k; q < kb; ++q) {  // the means of kPrefetch edges ahead; the best
            const std::size_t qa = q + kPrefetch;  // partners this batch's offers update
            if (qa < k1) {
                const auto xa = static_cast<std::size_t>(edges[2 * qa + 1]);
                prefetch_read(mean + xa * C);
                if (w) prefetch_read(w + xa);
            }
            const auto v = static_cast<std::size_t>(edges[2 * q + 1]);
            prefetch_write(best + v);
            prefetch_write(bkey + v);
        }
        std::size_t i = 0;
        for (; i + 1 < nb; i += 2) {
            const I* e0 = edges + 2 * (k + i);
            const auto u0 = static_cast<std::size_t>(e0[0]), v0 = static_cast<std::size_t>(e0[1]);
            const auto u1 = static_cast<std::size_t>(e0[2]), v1 = static_cast<std::size_t>(e0[3]);
            const __m128d d2 = sqdist_pair<C>(mean + u0 * C, mean + v0 * C, mean + u1 * C, mean + v1 * C);
            const double wu0 = w ? w[u0] : 1.0, wv0 = w ? w[v0] : 1.0;
            const double wu1 = w ? w[u1] : 1.0, wv1 = w ? w[v1] : 1.0;
            keys[i] = wu0 * wv0 / (wu0 + wv0) * _mm_cvtsd_f64(d2);  // round_key's plain expression
            keys[i + 1] = wu1 * wv1 / (wu1 + wv1) * _mm_cvtsd_f64(_mm_unpackhi_pd(d2, d2));
        }
        if (i < nb) {
            const auto u = static_cast<std::size_t>(edges[2 * (k + i)]);
            const auto v = static_cast<std::size_t>(edges[2 * (k + i) + 1]);
            ClusterOptions plain;
            keys[i] = round_key<float, C, true>(mean + u * C, mean + v * C, C, w ? w[u] : 1.0, w ? w[v] : 1.0, 1.0,
                                                plain, 1.0);
        }
        for (std::size_t q = k; q < kb; ++q) {
            const auto r = static_cast<std::int32_t>(edges[2 * q]);
            const I v = edges[2 * q + 1];
            const auto x = static_cast<std::int32_t>(v);
            if (r != u_run) {  // a new run: the lower neighbours' edges came before it
                if (u_run >= 0) {
                    best[u_run] = bn;
                    bkey[u_run] = bk;
                }
                u_run = r;
                bn = best[r];
                bk = bkey[r];
            }
            const double key = keys[q - k];
            offer(x, key, bn, bk);
            if (static_cast<std::size_t>(v) < n_hi) offer(r, key, best[v], bkey[v]);
            else spill.push_back({key, x, r});
        }
        k = kb;
    }
    if (u_run >= 0) {
        best[u_run] = bn;
        bkey[u_run] = bk;
    }
}
#endif

// edge_range, batched where the rows are float32 of width C and the key is plain.
template <class T, class I, int C, bool PLAIN>
void edge_range_fixed(const I* edges, std::size_t k0, std::size_t k1, std::size_t n_hi, const T* mean,
                      const double* w, std::size_t c, const ClusterOptions& opt, double w_ref, std::int32_t* best,
                      double* bkey, std::vector<Spill>& spill) {
#ifdef OVERSEG_SQDIST_PAIR
    if constexpr (PLAIN && std::is_same<T, float>::value) {
        edge_range_batched<I, C>(edges, k0, k1, n_hi, mean, w, best, bkey, spill);
        return;
    }
#endif
    edge_range<T, I, C, PLAIN>(edges, k0, k1, n_hi, mean, w, c, opt, w_ref, best, bkey, spill);
}

template <class T, class I>
void edge_best(const I* edges, std::size_t e, const T* mean, const double* w, std::size_t n, std::size_t c,
               const ClusterOptions& opt, double w_ref, int threads, std::int32_t* best, double* bkey) {
    const int P = e < (std::size_t(1) << 16) ? 1 : resolve_threads(threads);
    const auto Pz = static_cast<std::size_t>(P);
    // range t: edges [eb[t], eb[t + 1]), nodes [nb[t], nb[t + 1])
    std::vector<std::size_t> eb(Pz + 1, e), nb(Pz + 1, n);
    eb[0] = 0;
    nb[0] = 0;
    for (std::size_t t = 1; t < Pz; ++t) {
        std::size_t k = std::max(eb[t - 1], e * t / Pz);
        while (k > 0 && k < e && edges[2 * k] == edges[2 * k - 2]) ++k;
        eb[t] = k;
        nb[t] = k < e ? static_cast<std::size_t>(edges[2 * k]) : n;
    }
    const bool plain = opt.size_exponent == 0.0 && opt.boundary_exponent == 0.0 && opt.boundary_weight == 0.0;
    std::vector<std::vector<Spill>> spills(Pz);
    parallel_chunks(Pz, Pz, P, [&](std::size_t t, std::size_t, std::size_t) {
        std::fill(best + nb[t], best + nb[t + 1], -1);
        std::fill(bkey + nb[t], bkey + nb[t + 1], 0.0);
        const std::size_t hi = nb[t + 1];
        if (c == 8) {
            if (plain) edge_range_fixed<T, I, 8, true>(edges, eb[t], eb[t + 1], hi, mean, w, c, opt, w_ref, best, bkey, spills[t]);
            else edge_range<T, I, 8, false>(edges, eb[t], eb[t + 1], hi, mean, w, c, opt, w_ref, best, bkey, spills[t]);
        } else if (c == 16) {  // the learned mode's width
            if (plain) edge_range_fixed<T, I, 16, true>(edges, eb[t], eb[t + 1], hi, mean, w, c, opt, w_ref, best, bkey, spills[t]);
            else edge_range<T, I, 16, false>(edges, eb[t], eb[t + 1], hi, mean, w, c, opt, w_ref, best, bkey, spills[t]);
        } else {
            edge_range<T, I, 0, false>(edges, eb[t], eb[t + 1], hi, mean, w, c, opt, w_ref, best, bkey, spills[t]);
        }
    });
    for (const auto& sp : spills)
        for (const Spill& s : sp) offer(s.nb, s.key, best[s.node], bkey[s.node]);
}

}  // namespace

template <class T>
void edge_best_partners(const EdgeList& edges, const T* features, const double* weights, std::size_t n,
                        std::size_t c, const ClusterOptions& opt, double w_ref, int threads, std::int32_t* best,
                        double* bkey) {
    if (edges.e32)
        edge_best(edges.e32, edges.e, features, weights, n, c, opt, w_ref, threads, best, bkey);
    else
        edge_best(edges.e64, edges.e, features, weights, n, c, opt, w_ref, threads, best, bkey);
}

template void edge_best_partners<float>(const EdgeList&, const float*, const double*, std::size_t, std::size_t,
                                        const ClusterOptions&, double, int, std::int32_t*, double*);
template void edge_best_partners<double>(const EdgeList&, const double*, const double*, std::size_t, std::size_t,
                                         const ClusterOptions&, double, int, std::int32_t*, double*);

}  // namespace cluster_detail
}  // namespace overseg
