#include "overseg/metrics.hpp"

#include <algorithm>
#include <atomic>
#include <limits>
#include <memory>
#include <string>

#include "overseg/radix.hpp"

namespace overseg {

namespace {

using Bitmap = std::unique_ptr<std::atomic<std::uint8_t>[]>;

Bitmap make_bitmap(std::size_t n) {
    Bitmap b(new std::atomic<std::uint8_t>[n]);
    for (std::size_t i = 0; i < n; ++i) b[i].store(0, std::memory_order_relaxed);
    return b;
}

}  // namespace

BoundaryCounts boundary_counts(const index_t* labels, const index_t* superpoints, std::size_t n,
                               const index_t* edges, std::size_t e, int tolerance, int threads) {
    require(tolerance >= 0, "tolerance must be >= 0, got " + std::to_string(tolerance));
    BoundaryCounts out;
    if (e == 0) return out;
    // Validate once, in parallel.
    std::atomic<std::size_t> bad{e};
    parallel_for(e, threads, [&](std::size_t b, std::size_t f, std::size_t) {
        for (std::size_t k = b; k < f; ++k) {
            const index_t a = edges[2 * k], c = edges[2 * k + 1];
            if (a < 0 || c < 0 || static_cast<std::size_t>(a) >= n || static_cast<std::size_t>(c) >= n) {
                std::size_t cur = bad.load();
                while (k < cur && !bad.compare_exchange_weak(cur, k)) {
                }
                return;
            }
        }
    });
    if (bad.load() < e)
        throw std::invalid_argument("edges: row " + std::to_string(bad.load()) + " has a node id outside [0, " +
                                    std::to_string(n) + ")");
    // One pass: per-edge flags (bit 0 labeled, bit 1 GT transition, bit 2 Pred transition)
    // and the endpoint bitmaps N_1 of both transition sets.
    constexpr std::uint8_t kValid = 1, kGt = 2, kPred = 4;
    std::vector<std::uint8_t> flags(e);
    Bitmap near_gt = make_bitmap(n), near_pred = make_bitmap(n);
    const std::size_t chunks = fixed_chunks(e);
    std::vector<index_t> part(chunks * 2, 0);
    parallel_chunks(e, chunks, threads, [&](std::size_t b, std::size_t f, std::size_t c) {
        index_t ng = 0, np = 0;
        for (std::size_t k = b; k < f; ++k) {
            const index_t a = edges[2 * k], d = edges[2 * k + 1];
            const index_t la = labels[a], ld = labels[d];
            std::uint8_t fl = 0;
            if (la >= 0 && ld >= 0) {
                fl = kValid;
                if (la != ld) {
                    fl |= kGt;
                    ++ng;
                    near_gt[a].store(1, std::memory_order_relaxed);
                    near_gt[d].store(1, std::memory_order_relaxed);
                }
                if (superpoints[a] != superpoints[d]) {
                    fl |= kPred;
                    ++np;
                    near_pred[a].store(1, std::memory_order_relaxed);
                    near_pred[d].store(1, std::memory_order_relaxed);
                }
            }
            flags[k] = fl;
        }
        part[2 * c] = ng;
        part[2 * c + 1] = np;
    });
    for (std::size_t c = 0; c < chunks; ++c) {
        out.gt_transitions += part[2 * c];
        out.pred_transitions += part[2 * c + 1];
    }
    // N_{k+1} = N_k plus one hop over the labeled edges (both bitmaps in one pass).
    for (int step = 1; step < tolerance; ++step) {
        Bitmap next_gt = make_bitmap(n), next_pred = make_bitmap(n);
        parallel_for(n, threads, [&](std::size_t b, std::size_t f, std::size_t) {
            for (std::size_t i = b; i < f; ++i) {
                next_gt[i].store(near_gt[i].load(std::memory_order_relaxed), std::memory_order_relaxed);
                next_pred[i].store(near_pred[i].load(std::memory_order_relaxed), std::memory_order_relaxed);
            }
        });
        parallel_for(e, threads, [&](std::size_t b, std::size_t f, std::size_t) {
            for (std::size_t k = b; k < f; ++k) {
                if (!(flags[k] & kValid)) continue;
                const index_t a = edges[2 * k], d = edges[2 * k + 1];
                if (near_gt[a].load(std::memory_order_relaxed) || near_gt[d].load(std::memory_order_relaxed)) {
                    next_gt[a].store(1, std::memory_order_relaxed);
                    next_gt[d].store(1, std::memory_order_relaxed);
                }
                if (near_pred[a].load(std::memory_order_relaxed) || near_pred[d].load(std::memory_order_relaxed)) {
                    next_pred[a].store(1, std::memory_order_relaxed);
                    next_pred[d].store(1, std::memory_order_relaxed);
                }
            }
        });
        near_gt.swap(next_gt);
        near_pred.swap(next_pred);
    }
    std::fill(part.begin(), part.end(), 0);
    parallel_chunks(e, chunks, threads, [&](std::size_t b, std::size_t f, std::size_t c) {
        index_t rec = 0, cor = 0;
        for (std::size_t k = b; k < f; ++k) {
            const std::uint8_t fl = flags[k];
            if (!(fl & (kGt | kPred))) continue;
            const index_t a = edges[2 * k], d = edges[2 * k + 1];
            if (tolerance == 0) {
                const bool both = (fl & kGt) && (fl & kPred);
                rec += both;
                cor += both;
                continue;
            }
            if ((fl & kGt) && (near_pred[a].load(std::memory_order_relaxed) ||
                               near_pred[d].load(std::memory_order_relaxed)))
                ++rec;
            if ((fl & kPred) && (near_gt[a].load(std::memory_order_relaxed) ||
                                 near_gt[d].load(std::memory_order_relaxed)))
                ++cor;
        }
        part[2 * c] = rec;
        part[2 * c + 1] = cor;
    });
    for (std::size_t c = 0; c < chunks; ++c) {
        out.gt_recalled += part[2 * c];
        out.pred_correct += part[2 * c + 1];
    }
    return out;
}

OracleCounts oracle_counts(const index_t* labels, const index_t* superpoints, std::size_t n, int threads) {
    OracleCounts out;
    if (n == 0) return out;
    index_t smin = superpoints[0], smax = superpoints[0], lmax = -1;
    for (std::size_t i = 0; i < n; ++i) {
        smin = std::min(smin, superpoints[i]);
        smax = std::max(smax, superpoints[i]);
        lmax = std::max(lmax, labels[i]);
        if (labels[i] < -1 || labels[i] == std::numeric_limits<index_t>::max())
            throw std::invalid_argument("labels: row " + std::to_string(i) + " is out of range (-1 .. 2^63 - 2)");
    }
    // Key: (superpoint - smin, label + 1); label 0 in the key = unlabeled.
    const std::uint64_t srange = static_cast<std::uint64_t>(smax) - static_cast<std::uint64_t>(smin);
    const int sbits = bit_width_u64(srange), lbits = bit_width_u64(static_cast<std::uint64_t>(lmax + 1));
    std::vector<std::pair<std::uint64_t, std::uint64_t>> pairs;  // fallback when keys need > 64 bits
    std::vector<std::uint64_t> keys;
    const bool packed = sbits + lbits <= 64 && n < (std::size_t(1) << 32);
    auto sp_of = [&](std::size_t j) -> std::uint64_t {
        return packed ? (lbits >= 64 ? 0 : keys[j] >> lbits) : pairs[j].first;
    };
    auto lab_of = [&](std::size_t j) -> std::uint64_t {
        return packed ? (lbits == 0 ? 0 : (keys[j] & (lbits >= 64 ? ~0ULL : ((1ULL << lbits) - 1)))) : pairs[j].second;
    };
    if (packed) {
        keys.resize(n);
        std::vector<std::uint32_t> dummy(n);
        parallel_for(n, threads, [&](std::size_t b, std::size_t f, std::size_t) {
            for (std::size_t i = b; i < f; ++i) {
                const std::uint64_t s = static_cast<std::uint64_t>(superpoints[i]) - static_cast<std::uint64_t>(smin);
                keys[i] = (lbits >= 64 ? 0 : (s << lbits)) | static_cast<std::uint64_t>(labels[i] + 1);
                dummy[i] = 0;
            }
        });
        radix_sort_pairs(keys, dummy, sbits + lbits, threads);
    } else {
        pairs.resize(n);
        for (std::size_t i = 0; i < n; ++i)
            pairs[i] = {static_cast<std::uint64_t>(superpoints[i]) - static_cast<std::uint64_t>(smin),
                        static_cast<std::uint64_t>(labels[i] + 1)};
        std::sort(pairs.begin(), pairs.end());
    }
    // Runs of equal superpoint; inside, runs of equal label (sorted ascending, so the
    // first label reaching the largest count is the smallest one: ties -> smaller label).
    std::size_t i = 0;
    while (i < n) {
        const std::uint64_t s = sp_of(i);
        std::size_t j = i;
        index_t best = 0;
        while (j < n && sp_of(j) == s) {
            const std::uint64_t l = lab_of(j);
            std::size_t k = j;
            while (k < n && sp_of(k) == s && lab_of(k) == l) ++k;
            if (l != 0) {
                out.total += static_cast<index_t>(k - j);
                best = std::max(best, static_cast<index_t>(k - j));
            }
            j = k;
        }
        out.correct += best;
        ++out.n_superpoints;
        i = j;
    }
    return out;
}

}  // namespace overseg
