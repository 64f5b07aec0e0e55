#include "overseg/cluster_adjacency.hpp"

#include <algorithm>

#include "overseg/radix.hpp"

namespace overseg {
namespace cluster_detail {

template <class I>
RegionAdjacency build_region_adjacency(const I* edges, std::size_t e, const double* edge_weights, std::size_t n,
                                       int threads, bool allow_unit) {
    RegionAdjacency g;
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

template RegionAdjacency build_region_adjacency<index_t>(const index_t*, std::size_t, const double*, std::size_t, int,
                                                         bool);
template RegionAdjacency build_region_adjacency<std::int32_t>(const std::int32_t*, std::size_t, const double*,
                                                              std::size_t, int, bool);

}  // namespace cluster_detail
}  // namespace overseg
