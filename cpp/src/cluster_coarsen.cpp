#include "overseg/cluster_coarsen.hpp"

#include <algorithm>
#include <type_traits>
#include <utility>
#include <vector>

#include "overseg/cluster_contract.hpp"
#include "overseg/cluster_edge_best.hpp"
#include "overseg/cluster_keys.hpp"
#include "overseg/prefetch.hpp"

namespace overseg {
namespace cluster_detail {

namespace {

constexpr std::size_t kPrefetch = 16;  // adjacency entries ahead

// Best partner (smallest (key, lo, hi)) of the rows [b, e) of g: the key of pair_key, with
// the width C (0: c at run time), the row layout (UNIT: ids only) and PLAIN (all knobs 0:
// key = dH, the same expression as pair_key) fixed at compile time.
template <class T, int C, bool UNIT, bool PLAIN>
void best_rows(const RegionAdjacency& g, const T* __restrict mean, const double* __restrict w, std::size_t c_rt,
               const ClusterOptions& opt, double w_ref, std::size_t b, std::size_t e, std::int32_t* __restrict best,
               double* __restrict bkey) {
    const std::size_t c = C > 0 ? static_cast<std::size_t>(C) : c_rt;
    const std::size_t* __restrict off = g.off.data();
    const std::int32_t* __restrict ids = UNIT ? g.ids.data() : nullptr;
    const Nbr* __restrict adj = UNIT ? nullptr : g.adj.data();
    const std::size_t q_end = off[g.off.size() - 1];
    for (std::size_t i = b; i < e; ++i) {
        const T* mr = mean + i * c;
        const double wr = w ? w[i] : 1.0;
        double bk = 0.0;
        std::int32_t bn = -1;
        const std::size_t q0 = off[i], q1 = off[i + 1];
        for (std::size_t q = q0; q < q1; ++q) {
            if (q + kPrefetch < q_end) {  // the mean (and mass) of an entry kPrefetch ahead
                const auto xa = static_cast<std::size_t>(UNIT ? ids[q + kPrefetch] : adj[q + kPrefetch].id);
                prefetch_read(mean + xa * c);
                if (w) prefetch_read(w + xa);
            }
            const std::int32_t x = UNIT ? ids[q] : adj[q].id;
            const T* mx = mean + static_cast<std::size_t>(x) * c;
            const double wx = w ? w[x] : 1.0;
            const double k =
                round_key<T, C, PLAIN>(mr, mx, c, wr, wx, UNIT ? 1.0 : static_cast<double>(adj[q].w), opt, w_ref);
            if (partner_before(k, x, bk, bn)) {
                bk = k;
                bn = x;
            }
        }
        best[i] = bn;
        bkey[i] = bk;
    }
}

template <class V>
using Scratch = std::vector<V, NoInit<V>>;  // every entry written before it is read

#ifdef OVERSEG_SQDIST_PAIR
constexpr std::size_t kBatch = 32;  // row entries whose keys are computed before their offers

// best_rows for float32 means of width C (8, 16) and the plain key (every knob 0): the keys
// of up to kBatch entries of a row at a time, two per sqdist_pair chain (each bit-identical
// to round_key), then the same comparisons in the same entry order as best_rows.
template <int C, bool UNIT>
void best_rows_batched(const RegionAdjacency& g, const float* __restrict mean, const double* __restrict w,
                       std::size_t b, std::size_t e, std::int32_t* __restrict best, double* __restrict bkey) {
    const std::size_t* __restrict off = g.off.data();
    const std::int32_t* __restrict ids = UNIT ? g.ids.data() : nullptr;
    const Nbr* __restrict adj = UNIT ? nullptr : g.adj.data();
    const std::size_t q_end = off[g.off.size() - 1];
    auto id = [&](std::size_t q) { return UNIT ? ids[q] : adj[q].id; };
    double keys[kBatch];
    for (std::size_t i = b; i < e; ++i) {
        const float* mr = mean + i * C;
        const double wr = w ? w[i] : 1.0;
        double bk = 0.0;
        std::int32_t bn = -1;
        const std::size_t q1 = off[i + 1];
        for (std::size_t q = off[i]; q < q1;) {
            const std::size_t qb = std::min(q1, q + kBatch), nb = qb - q;
            for (std::size_t j = q; j < qb; ++j)  // the mean (and mass) of an entry kPrefetch ahead
                if (j + kPrefetch < q_end) {
                    const auto xa = static_cast<std::size_t>(id(j + kPrefetch));
                    prefetch_read(mean + xa * C);
                    if (w) prefetch_read(w + xa);
                }
            std::size_t t = 0;
            for (; t + 1 < nb; t += 2) {
                const auto x0 = static_cast<std::size_t>(id(q + t)), x1 = static_cast<std::size_t>(id(q + t + 1));
                const __m128d d2 = sqdist_pair<C>(mr, mean + x0 * C, mr, mean + x1 * C);
                const double w0 = w ? w[x0] : 1.0, w1 = w ? w[x1] : 1.0;
                keys[t] = wr * w0 / (wr + w0) * _mm_cvtsd_f64(d2);  // round_key's plain expression
                keys[t + 1] = wr * w1 / (wr + w1) * _mm_cvtsd_f64(_mm_unpackhi_pd(d2, d2));
            }
            if (t < nb) {
                const auto x = static_cast<std::size_t>(id(q + t));
                ClusterOptions plain;
                keys[t] = round_key<float, C, true>(mr, mean + x * C, C, wr, w ? w[x] : 1.0, 1.0, plain, 1.0);
            }
            for (std::size_t j = q; j < qb; ++j) {
                const std::int32_t x = id(j);
                if (partner_before(keys[j - q], x, bk, bn)) {
                    bk = keys[j - q];
                    bn = x;
                }
            }
            q = qb;
        }
        best[i] = bn;
        bkey[i] = bk;
    }
}
#endif


// best_rows with the width C, the row layout and the knobs fixed per instantiation
template <class T, int C>
void best_rows_fixed(const RegionAdjacency& g, const T* mean, const double* w, std::size_t c, const ClusterOptions& opt,
                     double w_ref, bool plain, std::size_t b, std::size_t e, std::int32_t* best, double* bkey) {
#ifdef OVERSEG_SQDIST_PAIR
    if constexpr (std::is_same<T, float>::value) {
        if (plain) {  // two keys per chain
            if (g.unit) best_rows_batched<C, true>(g, mean, w, b, e, best, bkey);
            else best_rows_batched<C, false>(g, mean, w, b, e, best, bkey);
            return;
        }
    }
#endif
    if (g.unit) {
        if (plain) best_rows<T, C, true, true>(g, mean, w, c, opt, w_ref, b, e, best, bkey);
        else best_rows<T, C, true, false>(g, mean, w, c, opt, w_ref, b, e, best, bkey);
    } else {
        if (plain) best_rows<T, C, false, true>(g, mean, w, c, opt, w_ref, b, e, best, bkey);
        else best_rows<T, C, false, false>(g, mean, w, c, opt, w_ref, b, e, best, bkey);
    }
}

// best[r], bkey[r]: the best partner of every region (-1: none) and its key.
template <class T>
void best_partners(const RegionAdjacency& g, const T* mean, const double* w, std::size_t c, const ClusterOptions& opt,
                   double w_ref, int threads, Scratch<std::int32_t>& best, Scratch<double>& bkey) {
    const std::size_t m = g.off.size() - 1;
    const bool plain = opt.size_exponent == 0.0 && opt.boundary_exponent == 0.0 && opt.boundary_weight == 0.0;
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        // no per-edge switch: geometric mode's width 8 and the learned mode's 16 (8 geometric +
        // the hybrid's 8-d embedding) compiled, other widths at run time
        if (c == 8) best_rows_fixed<T, 8>(g, mean, w, c, opt, w_ref, plain, b, e, best.data(), bkey.data());
        else if (c == 16) best_rows_fixed<T, 16>(g, mean, w, c, opt, w_ref, plain, b, e, best.data(), bkey.data());
        else if (g.unit) best_rows<T, 0, true, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
        else best_rows<T, 0, false, false>(g, mean, w, c, opt, w_ref, b, e, best.data(), bkey.data());
    });
}

// The largest key that merges this round. The greedy still has to make m - n_target merges
// from here, which it takes from the cheapest regions, so only pairs with a key below the
// (m - n_target) / m quantile of the regions' best keys (estimated on a fixed subsample)
// merge; regions in costly places stay small, as in the greedy order.
double merge_limit(const Scratch<std::int32_t>& best, const Scratch<double>& bkey, const ClusterOptions& opt) {
    const std::size_t m = best.size();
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
    return limit;
}

// partner[r]: the region r merges with (mutual best, key <= limit), or -1. Returns the
// number of pairs.
std::size_t mutual_pairs(const Scratch<std::int32_t>& best, const Scratch<double>& bkey, double limit, int threads,
                         RawVector<std::int32_t>& partner) {
    const std::size_t m = best.size();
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
    return pairs;
}

// Keeps the cheapest max_merges of the pairs (under (key, lo, hi)); returns the pair count.
std::size_t keep_cheapest_pairs(const Scratch<double>& bkey, std::size_t pairs, std::size_t max_merges,
                                RawVector<std::int32_t>& partner) {
    if (pairs <= max_merges) return pairs;
    const std::size_t m = bkey.size();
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
    return max_merges;
}

// grp[r]: the smallest member of the group r joins (r itself when it stays alone). With
// stars, an unmatched region whose best partner is matched joins that pair's group when
// its key is below the limit too, unless that would exceed max_merges (then stars is
// cleared and only the pairs merge). Returns the merge count.
std::size_t assign_groups(const Scratch<std::int32_t>& best, const Scratch<double>& bkey,
                          const RawVector<std::int32_t>& partner, double limit, std::size_t pairs,
                          std::size_t max_merges, int threads, bool& stars, Scratch<std::int32_t>& grp) {
    const std::size_t m = best.size();
    const std::size_t chunks = fixed_chunks(m);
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
    return merges;
}

// New ids when only pairs merge (every group is a singleton or a pair, its root grp[i] == i
// the smaller member): a two-pass parallel count over fixed chunks (root i in chunk ch gets
// the next id after the roots of the chunks before). partner is overwritten by the new ids
// (nid aliases it: a root's partner p > i lies in a chunk that skips it, so partner[p] is
// never read after nid[p] is written).
void number_pairs(const RegionAdjacency& g, const Scratch<std::int32_t>& grp, int threads,
                  RawVector<std::int32_t>& partner, RegionGroups& groups) {
    const std::size_t m = grp.size(), M = groups.count;
    RawVector<std::int32_t>& nid = partner;
    auto& members = groups.members;
    auto& moff = groups.member_off;
    auto& ub = groups.row_cap;
    const std::size_t chunks = fixed_chunks(m);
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
}

// New ids for groups of any size (with satellites), in order of smallest member, by a
// sequential scan; group_id is scratch (m entries). Writes nid (old region -> new region).
void number_groups(const RegionAdjacency& g, const Scratch<std::int32_t>& grp, int threads,
                   Scratch<std::int32_t>& group_id, RawVector<std::int32_t>& nid, RegionGroups& groups) {
    const std::size_t m = grp.size(), M = groups.count;
    auto& members = groups.members;
    auto& moff = groups.member_off;
    auto& ub = groups.row_cap;
    auto& gid = group_id;  // group (root) -> new id
    // the serial scans below write members and moff in scattered order: both are first
    // touched here in parallel (their page faults spread over the threads)
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::fill(gid.begin() + static_cast<std::ptrdiff_t>(b), gid.begin() + static_cast<std::ptrdiff_t>(e), -1);
        std::fill(members.begin() + static_cast<std::ptrdiff_t>(b), members.begin() + static_cast<std::ptrdiff_t>(e), 0);
    });
    parallel_for(M + 1, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::fill(moff.begin() + static_cast<std::ptrdiff_t>(b), moff.begin() + static_cast<std::ptrdiff_t>(e), 0);
    });
    std::int32_t next = 0;
    for (std::size_t i = 0; i < m; ++i) {
        std::int32_t& id = gid[static_cast<std::size_t>(grp[i])];
        if (id < 0) id = next++;
        ++moff[static_cast<std::size_t>(id) + 1];
    }
    // moff[R + 1] = start of group R, then the fill cursor of R: it ends at the start of R + 1
    std::size_t run = 0;
    for (std::size_t R = 0; R < M; ++R) {
        const std::size_t cnt = moff[R + 1];
        moff[R + 1] = run;
        run += cnt;
    }
    for (std::size_t i = 0; i < m; ++i) {
        const std::int32_t R = gid[static_cast<std::size_t>(grp[i])];
        nid[i] = R;
        members[moff[static_cast<std::size_t>(R) + 1]++] = static_cast<std::int32_t>(i);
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

// One synchronous coarsening round over a snapshot (see cluster_coarsen.hpp): at most
// max_merges merges; mean / w: current level (w nullptr = all 1). Fills newid (old region
// -> new region) and the next level; returns the merge count (0: nothing written).
template <class T>
std::size_t coarsen_round(const RegionAdjacency& g, const T* mean, const double* w, std::size_t c,
                          const ClusterOptions& opt, double w_ref, std::size_t max_merges, bool stars, int threads,
                          const EdgeList* edges, RawVector<std::int32_t>& newid, RegionAdjacency& out, RawVector<T>& out_mean,
                          RawVector<double>& out_w) {
    const std::size_t m = g.off.size() - 1;
    Scratch<std::int32_t> best(m);
    Scratch<double> bkey(m);
    if (edges)  // the node graph's unit rows: one key per edge of its sorted list
        edge_best_partners(*edges, mean, w, m, c, opt, w_ref, threads, best.data(), bkey.data());
    else
        best_partners(g, mean, w, c, opt, w_ref, threads, best, bkey);
    const double limit = merge_limit(best, bkey, opt);
    RawVector<std::int32_t>& partner = newid;  // then the new ids, in place
    std::size_t pairs = mutual_pairs(best, bkey, limit, threads, partner);
    pairs = keep_cheapest_pairs(bkey, pairs, max_merges, partner);
    Scratch<std::int32_t> grp(m);
    const std::size_t merges = assign_groups(best, bkey, partner, limit, pairs, max_merges, threads, stars, grp);
    if (merges == 0) return 0;
    decltype(bkey)().swap(bkey);
    RegionGroups groups;
    groups.count = m - merges;
    resize_big(groups.members, m);
    resize_big(groups.member_off, groups.count + 1);
    resize_big(groups.row_cap, groups.count + 1);
    if (stars)
        number_groups(g, grp, threads, best, newid, groups);
    else
        number_pairs(g, grp, threads, partner, groups);
    decltype(grp)().swap(grp);
    contract_regions(g, mean, w, c, groups, newid, threads, out, out_mean, out_w);
    return merges;
}

}  // namespace

template <class T>
void coarsen_regions(RegionAdjacency& g, const T* features, const double* weights, std::size_t n, std::size_t c,
                     const ClusterOptions& opt, double w_ref, std::size_t target, int threads, const EdgeList* edges,
                     RawVector<T>& mean, RawVector<double>& w, RawVector<std::int32_t>& map) {
    // Rounds until at most coarsen x target regions remain (count target), or a round merges
    // fewer than 1 % of the regions (then the exact greedy finishes).
    const double stop = opt.n_target > 0 ? opt.coarsen * static_cast<double>(opt.n_target) : 0.0;
    // Satellites while at least kStarRatio x n_target regions remain (count target only).
    constexpr double kStarRatio = 16.0;
    const double stars_above = opt.n_target > 0 ? kStarRatio * static_cast<double>(opt.n_target) : 0.0;
    RawVector<std::int32_t> newid;
    // the later rounds' region maps, composed once at the end (small) instead of each
    // rewriting the node map
    std::vector<RawVector<std::int32_t>> chain;
    RegionAdjacency g2;  // the next level, written into the buffers of the level before (ping-pong)
    RawVector<T> mean2;
    RawVector<double> w2;
    for (int round = 0; round < 200; ++round) {
        const std::size_t m = g.off.size() - 1;
        if (static_cast<double>(m) <= stop || m <= target) break;
        const T* mp = mean.empty() ? features : mean.data();
        const double* wp = map.empty() ? weights : w.data();
        const bool stars = stars_above > 0 && static_cast<double>(m) >= stars_above;
        const std::size_t merged =
            coarsen_round(g, mp, wp, c, opt, w_ref, m - target, stars, threads, round == 0 && g.unit ? edges : nullptr,
                          newid, g2, mean2, w2);
        if (merged == 0) break;
        std::swap(g, g2);
        mean.swap(mean2);
        w.swap(w2);
        if (map.empty()) {
            map.swap(newid);
        } else {
            chain.push_back(std::move(newid));
            newid = RawVector<std::int32_t>();
        }
        if (merged * 100 < m) break;
    }
    if (!chain.empty()) {
        RawVector<std::int32_t> comp = std::move(chain.back());
        for (std::size_t j = chain.size() - 1; j-- > 0;) {
            const RawVector<std::int32_t>& step = chain[j];
            RawVector<std::int32_t> next;
            resize_big(next, step.size());
            parallel_for(step.size(), threads, [&](std::size_t b, std::size_t en, std::size_t) {
                for (std::size_t r = b; r < en; ++r) next[r] = comp[static_cast<std::size_t>(step[r])];
            });
            comp.swap(next);
        }
        parallel_for(n, threads, [&](std::size_t b, std::size_t en, std::size_t) {
            for (std::size_t i = b; i < en; ++i) map[i] = comp[static_cast<std::size_t>(map[i])];
        });
    }
    g2 = RegionAdjacency();
    g.to_weighted();
    g.adj.shrink_to_fit();
    g.off.shrink_to_fit();
    mean.shrink_to_fit();
    w.shrink_to_fit();
}

template void coarsen_regions<float>(RegionAdjacency&, const float*, const double*, std::size_t, std::size_t,
                                     const ClusterOptions&, double, std::size_t, int, const EdgeList*, RawVector<float>&,
                                     RawVector<double>&, RawVector<std::int32_t>&);
template void coarsen_regions<double>(RegionAdjacency&, const double*, const double*, std::size_t, std::size_t,
                                      const ClusterOptions&, double, std::size_t, int, const EdgeList*, RawVector<double>&,
                                      RawVector<double>&, RawVector<std::int32_t>&);

}  // namespace cluster_detail
}  // namespace overseg
