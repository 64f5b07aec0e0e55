// Superpoint clustering entry points: the region adjacency of the input graph
// (cluster_adjacency.hpp), optional parallel coarsening rounds (cluster_coarsen.hpp), then
// the exact greedy (cluster_greedy.hpp), and the labels numbered by smallest member node.
#include "overseg/cluster.hpp"

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <utility>

#include "overseg/cluster_adjacency.hpp"
#include "overseg/cluster_coarsen.hpp"
#include "overseg/cluster_greedy.hpp"
#include "overseg/regions.hpp"

namespace overseg {

using namespace cluster_detail;

namespace {

// ids[i] = root[map[i]] numbered by smallest member node (renumber_by_first of those ids)
// in two parallel passes over the nodes: each chunk's first node of every root region
// (chunks in node order, so the first chunk holding a region has its first node), then the
// ids. Per-chunk tables of root.size() entries, used while they total at most n entries.
RawVector<index_t> number_by_first_node(const std::vector<std::int32_t>& root, const RawVector<std::int32_t>& map,
                                        std::size_t n, int threads) {
    const std::size_t r = root.size();
    const int t = resolve_threads(threads);
    const std::size_t chunks = std::min(static_cast<std::size_t>(t), n);
    RawVector<index_t> out;
    if (r * chunks > n) {
        RawVector<index_t> lab;
        resize_big(lab, n);
        parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i) lab[i] = root[static_cast<std::size_t>(map[i])];
        });
        renumber_by_first(lab.data(), n, out);
        return out;
    }
    constexpr std::uint32_t kNone = 0xffffffffu;
    std::vector<std::vector<std::uint32_t>> first(chunks);
    parallel_chunks(n, chunks, t, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::vector<std::uint32_t>& f = first[c];
        f.assign(r, kNone);
        for (std::size_t i = b; i < e; ++i) {
            std::uint32_t& slot = f[static_cast<std::size_t>(root[static_cast<std::size_t>(map[i])])];
            if (slot == kNone) slot = static_cast<std::uint32_t>(i);
        }
    });
    std::vector<std::pair<std::uint32_t, std::int32_t>> order;  // (first node, root region)
    for (std::size_t x = 0; x < r; ++x)
        for (std::size_t c = 0; c < chunks; ++c)
            if (first[c][x] != kNone) {
                order.emplace_back(first[c][x], static_cast<std::int32_t>(x));
                break;
            }
    std::sort(order.begin(), order.end());
    std::vector<index_t> rank(r, -1);
    for (std::size_t k = 0; k < order.size(); ++k) rank[static_cast<std::size_t>(order[k].second)] = static_cast<index_t>(k);
    resize_big(out, n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i)
            out[i] = rank[static_cast<std::size_t>(root[static_cast<std::size_t>(map[i])])];
    });
    return out;
}

}  // namespace

template <class T, class I>
RawVector<index_t> cluster_superpoints(const I* edges, std::size_t e, const T* features, std::size_t n,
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

    RegionAdjacency g = build_region_adjacency(edges, e, edge_weights, n, threads, opt.coarsen > 0.0);
    RawVector<std::int32_t> map;  // node -> current region (empty: identity)
    std::vector<T> mean;
    std::vector<double> w;
    if (opt.coarsen > 0.0) {
        EdgeList list;
        if constexpr (std::is_same<I, std::int32_t>::value) list.e32 = edges;
        else list.e64 = edges;
        list.e = e;
        RawVector<T> cmean;
        RawVector<double> cw;
        coarsen_regions(g, features, weights, n, c, opt, w_ref, target, threads, &list, cmean, cw, map);
        if (!map.empty()) {  // the contracted regions (a few times n_target: a short copy)
            mean.assign(cmean.begin(), cmean.end());
            w.assign(cw.begin(), cw.end());
        }
    }
    if (map.empty()) {
        mean.assign(features, features + n * c);
        w.assign(n, 1.0);
        if (weights) std::copy(weights, weights + n, w.begin());
    }
    const std::vector<std::int32_t> root =
        greedy_merge(std::move(g), std::move(mean), std::move(w), c, opt, w_ref, target, threads);
    if (!map.empty()) return number_by_first_node(root, map, n, threads);
    RawVector<index_t> lab;  // every entry written below
    resize_big(lab, n);
    for (std::size_t i = 0; i < n; ++i) lab[i] = root[i];
    RawVector<index_t> out;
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
    const RawVector<index_t> lab = cluster_superpoints<T, std::int32_t>(edges.data(), edges.size() / 2, feats.data(), n, c, nullptr,
                                                      nullptr, opt, threads);
    for (std::size_t p = 0; p < hw; ++p)
        if (node[p] >= 0) out[p] = lab[static_cast<std::size_t>(node[p])];
    return out;
}

template RawVector<index_t> cluster_superpoints<float, index_t>(const index_t*, std::size_t, const float*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template RawVector<index_t> cluster_superpoints<float, std::int32_t>(const std::int32_t*, std::size_t, const float*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template RawVector<index_t> cluster_superpoints<double, index_t>(const index_t*, std::size_t, const double*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template RawVector<index_t> cluster_superpoints<double, std::int32_t>(const std::int32_t*, std::size_t, const double*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<float>(const float*, std::size_t, std::size_t, std::size_t,
                                                  const std::uint8_t*, const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<double>(const double*, std::size_t, std::size_t, std::size_t,
                                                   const std::uint8_t*, const ClusterOptions&, int);

}  // namespace overseg
