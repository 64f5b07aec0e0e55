#include "overseg/cluster_contract.hpp"

#include <algorithm>
#include <cstring>

#include "overseg/prefetch.hpp"

namespace overseg {
namespace cluster_detail {

namespace {
constexpr std::size_t kPrefetch = 16;  // adjacency entries ahead
constexpr std::size_t kAhead = 4;      // new regions ahead
constexpr std::size_t kExactCount = std::size_t(1) << 24;  // float counts 0..2^24 exactly
inline void prefetch(const void* p) { prefetch_read(p); }

// The weighted mean of the members' rows (width C; 0: c at run time, acc: c values of
// scratch) into out; returns their summed mass. Each column is summed in member order in
// double, the same operations for every C.
template <class T, std::size_t C>
inline double members_mean(const T* __restrict mean, const double* __restrict w, std::size_t c_rt,
                           const std::int32_t* mem, std::size_t count, double* __restrict acc, T* __restrict out) {
    const std::size_t c = C > 0 ? C : c_rt;
    double fixed[C > 0 ? C : 1];
    double* a = C > 0 ? fixed : acc;
    for (std::size_t j = 0; j < c; ++j) a[j] = 0.0;
    double ws = 0.0;
    for (std::size_t q = 0; q < count; ++q) {
        const auto u = static_cast<std::size_t>(mem[q]);
        const double wu = w ? w[u] : 1.0;
        ws += wu;
        const T* mu = mean + u * c;
        for (std::size_t j = 0; j < c; ++j) a[j] += wu * static_cast<double>(mu[j]);
    }
    for (std::size_t j = 0; j < c; ++j) out[j] = static_cast<T>(a[j] / ws);
    return ws;
}
// memmove(base + dst, base + src, len entries) for dst < src, in pieces of at most
// src - dst entries, each copied in parallel (a piece's source and destination do not
// overlap, and it reads nothing that an earlier piece wrote): the same bytes as memmove.
template <class V>
void move_left(V* base, std::size_t dst, std::size_t src, std::size_t len, int threads) {
    const std::size_t d = src - dst;
    if (len < (std::size_t(1) << 16) || d * 8 < len || resolve_threads(threads) == 1) {
        std::memmove(base + dst, base + src, len * sizeof(V));
        return;
    }
    for (std::size_t k = 0; k < len; k += d) {
        const std::size_t piece = std::min(d, len - k);
        parallel_for(piece, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            std::memcpy(base + dst + k + b, base + src + k + b, (e - b) * sizeof(V));
        });
    }
}
}  // namespace

template <class T>
void contract_regions(const RegionAdjacency& g, const T* mean, const double* w, std::size_t c,
                      const RegionGroups& groups, const RawVector<std::int32_t>& new_id, int threads,
                      RegionAdjacency& out, RawVector<T>& out_mean, RawVector<double>& out_w) {
    const std::size_t M = groups.count;
    const auto& members = groups.members;
    const auto& moff = groups.member_off;
    const auto& ub = groups.row_cap;
    const RawVector<std::int32_t>& nid = new_id;
    const bool unit = g.unit;
    const std::size_t g_end = g.off.back();
    auto wt = [&](std::size_t r) { return w ? w[r] : 1.0; };
    resize_big(out_mean, M * c);
    resize_big(out_w, M);
    out.unit = false;
    decltype(out.ids)().swap(out.ids);
    resize_big(out.adj, ub[M]);
    resize_big(out.off, M + 1);
    out.off[0] = 0;
    // Each thread packs its rows forward from its first row capacity (cursor); the blocks
    // are moved into place after.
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
            // the members of a region kAhead rows on (their means, masses and rows)
            if (R + kAhead < M)
                for (std::size_t mq = moff[R + kAhead]; mq < moff[R + kAhead + 1]; ++mq) {
                    const auto u = static_cast<std::size_t>(members[mq]);
                    prefetch(mean + u * c);
                    if (w) prefetch(w + u);
                    prefetch(&g.off[u]);
                }
            if (m1 - m0 == 1) {
                const auto ua = static_cast<std::size_t>(members[m0]);
                std::copy(mean + ua * c, mean + (ua + 1) * c, out_mean.begin() + R * c);
                out_w[R] = wt(ua);
            } else {  // geometric mode's width 8 and the learned mode's 16 unrolled, in registers
                const std::int32_t* mem = members.data() + m0;
                T* o = out_mean.data() + R * c;
                if (c == 8) out_w[R] = members_mean<T, 8>(mean, w, c, mem, m1 - m0, acc.data(), o);
                else if (c == 16) out_w[R] = members_mean<T, 16>(mean, w, c, mem, m1 - m0, acc.data(), o);
                else out_w[R] = members_mean<T, 0>(mean, w, c, mem, m1 - m0, acc.data(), o);
            }
            const std::size_t need = ub[R + 1] - ub[R];
            if ((!unit || need >= kExactCount) && sum.size() < need) sum.resize(2 * need);
            Nbr* row = out.adj.data() + cur;
            double* sm = sum.data();
            std::int32_t* ps = pos.data();
            const auto self = static_cast<std::int32_t>(R);
            std::int32_t k = 0;
            if (unit && need < kExactCount) {
                // unit rows: every weight is 1, so the boundaries are counts, summed in the
                // float itself (exact below 2^24, the value the double sum rounds to)
                const std::int32_t* __restrict ids = g.ids.data();
                for (std::size_t mq = m0; mq < m1; ++mq) {
                    const auto ur = static_cast<std::size_t>(members[mq]);
                    const std::size_t q0 = g.off[ur], q1 = g.off[ur + 1];
                    for (std::size_t q = q0; q < q1; ++q) {
                        if (q + kPrefetch < g_end) prefetch(&nid[static_cast<std::size_t>(ids[q + kPrefetch])]);
                        const std::int32_t y = nid[static_cast<std::size_t>(ids[q])];
                        if (y == self) continue;
                        const std::int32_t p = ps[y];
                        if (p < 0) {
                            ps[y] = k;
                            row[k++] = {y, 1.0f};
                        } else {
                            row[p].w += 1.0f;
                        }
                    }
                }
                for (std::int32_t i = 0; i < k; ++i) ps[row[i].id] = -1;
            } else {
                for (std::size_t mq = m0; mq < m1; ++mq) {
                    const auto ur = static_cast<std::size_t>(members[mq]);
                    const std::size_t q0 = g.off[ur], q1 = g.off[ur + 1];
                    for (std::size_t q = q0; q < q1; ++q) {
                        // the new id of an entry kPrefetch ahead (rows are contiguous in adj / ids)
                        if (q + kPrefetch < g_end)
                            prefetch(&nid[static_cast<std::size_t>(unit ? g.ids[q + kPrefetch] : g.adj[q + kPrefetch].id)]);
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
        if (src != dst && rend[t] > src) move_left(out.adj.data(), dst, src, rend[t] - src, threads);
    }
    out.adj.resize(out.off[M]);
}

template void contract_regions<float>(const RegionAdjacency&, const float*, const double*, std::size_t,
                                      const RegionGroups&, const RawVector<std::int32_t>&, int, RegionAdjacency&,
                                      RawVector<float>&, RawVector<double>&);
template void contract_regions<double>(const RegionAdjacency&, const double*, const double*, std::size_t,
                                       const RegionGroups&, const RawVector<std::int32_t>&, int, RegionAdjacency&,
                                       RawVector<double>&, RawVector<double>&);

}  // namespace cluster_detail
}  // namespace overseg
