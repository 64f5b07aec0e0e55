#include "overseg/regions.hpp"

#include <algorithm>
#include <limits>
#include <queue>
#include <utility>

#include "overseg/radix.hpp"
#include "overseg/union_find.hpp"

namespace overseg {

namespace {

void check_edges(const index_t* edges, std::size_t e, std::size_t n) {
    for (std::size_t i = 0; i < 2 * e; ++i)
        require(edges[i] >= 0 && static_cast<std::size_t>(edges[i]) < n, "edge node id out of range [0, n)");
}

}  // namespace

template <class Out>
index_t renumber_by_first(const index_t* ids, std::size_t n, Out& out) {
    out.assign(n, -1);
    index_t mx = -1;
    for (std::size_t i = 0; i < n; ++i) mx = std::max(mx, ids[i]);
    if (mx < 0) return 0;
    index_t next = 0;
    if (static_cast<std::size_t>(mx) <= 2 * n + 1024) {
        std::vector<index_t> table(static_cast<std::size_t>(mx) + 1, -1);
        for (std::size_t i = 0; i < n; ++i) {
            const index_t v = ids[i];
            if (v < 0) continue;
            index_t& t = table[static_cast<std::size_t>(v)];
            if (t < 0) t = next++;
            out[i] = t;
        }
        return next;
    }
    // Sparse ids: sort (id, index) pairs, then number groups by their smallest index.
    std::vector<std::pair<index_t, index_t>> pairs;
    pairs.reserve(n);
    for (std::size_t i = 0; i < n; ++i)
        if (ids[i] >= 0) pairs.emplace_back(ids[i], static_cast<index_t>(i));
    std::sort(pairs.begin(), pairs.end());
    std::vector<std::pair<index_t, std::size_t>> groups;  // (first index, start in pairs)
    for (std::size_t i = 0; i < pairs.size(); ++i)
        if (i == 0 || pairs[i].first != pairs[i - 1].first) groups.emplace_back(pairs[i].second, i);
    std::vector<std::size_t> order(groups.size());
    for (std::size_t g = 0; g < groups.size(); ++g) order[g] = g;
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return groups[a].first < groups[b].first; });
    std::vector<index_t> rank(groups.size());
    for (std::size_t r = 0; r < order.size(); ++r) rank[order[r]] = static_cast<index_t>(r);
    for (std::size_t g = 0; g < groups.size(); ++g) {
        const std::size_t end = g + 1 < groups.size() ? groups[g + 1].second : pairs.size();
        for (std::size_t i = groups[g].second; i < end; ++i) out[static_cast<std::size_t>(pairs[i].second)] = rank[g];
    }
    return static_cast<index_t>(groups.size());
}

template index_t renumber_by_first<std::vector<index_t>>(const index_t*, std::size_t, std::vector<index_t>&);
template index_t renumber_by_first<RawVector<index_t>>(const index_t*, std::size_t, RawVector<index_t>&);

std::vector<index_t> split_components(const index_t* edges, std::size_t e, const index_t* region,
                                      const index_t* label, std::size_t n, int threads) {
    if (n == 0) return {};
    check_edges(edges, e, n);
    // union by size (ties: the smaller root survives)
    UnionFind<index_t> uf(n);
    std::vector<index_t> size(n, 1);
    for (std::size_t k = 0; k < e; ++k) {
        const index_t u = edges[2 * k], v = edges[2 * k + 1];
        if (u == v || region[u] < 0 || region[u] != region[v] || label[u] != label[v]) continue;
        index_t a = uf.find(u), b = uf.find(v);
        if (a == b) continue;
        if (size[a] < size[b] || (size[a] == size[b] && b < a)) std::swap(a, b);
        uf.attach(b, a);
        size[a] += size[b];
    }
    std::vector<index_t> root(n, -1);
    parallel_for(n, threads, [&](std::size_t b, std::size_t f, std::size_t) {
        for (std::size_t i = b; i < f; ++i) {
            if (region[i] < 0) continue;
            root[i] = uf.find_readonly(static_cast<index_t>(i));  // no path compression across threads
        }
    });
    std::vector<index_t> out;
    renumber_by_first(root.data(), n, out);
    return out;
}

std::vector<index_t> merge_small(const index_t* edges, std::size_t e, const index_t* region,
                                 const index_t* label, std::size_t n, index_t min_size, int threads) {
    if (n == 0) return {};
    check_edges(edges, e, n);
    require(n < (std::size_t(1) << 31), "merge_small supports at most 2^31 - 1 nodes");
    std::vector<index_t> rid;
    const index_t r = renumber_by_first(region, n, rid);
    const std::size_t R = static_cast<std::size_t>(r);

    // Sizes and region labels (majority, ties -> smallest label).
    std::vector<index_t> size(R, 0), rlabel(R, 0);
    std::vector<char> seen(R, 0), pure(R, 1);
    for (std::size_t i = 0; i < n; ++i) {
        const index_t a = rid[i];
        if (a < 0) continue;
        ++size[a];
        if (!seen[a]) { seen[a] = 1; rlabel[a] = label[i]; }
        else if (rlabel[a] != label[i]) pure[a] = 0;
    }
    {
        std::vector<std::pair<index_t, index_t>> mixed;  // (region, label) of impure regions
        for (std::size_t i = 0; i < n; ++i)
            if (rid[i] >= 0 && !pure[rid[i]]) mixed.emplace_back(rid[i], label[i]);
        std::sort(mixed.begin(), mixed.end());
        for (std::size_t i = 0; i < mixed.size();) {
            const index_t a = mixed[i].first;
            index_t best = mixed[i].second, best_n = 0;
            std::size_t j = i;
            while (j < mixed.size() && mixed[j].first == a) {
                std::size_t k = j;
                while (k < mixed.size() && mixed[k] == mixed[j]) ++k;
                if (static_cast<index_t>(k - j) > best_n) { best_n = static_cast<index_t>(k - j); best = mixed[j].second; }
                j = k;
            }
            rlabel[a] = best;
            i = j;
        }
    }

    // Same-label region adjacency with edge counts: sort (min, max) region pair keys.
    std::vector<std::uint64_t> keys;
    keys.reserve(e);
    for (std::size_t k = 0; k < e; ++k) {
        index_t a = rid[edges[2 * k]], b = rid[edges[2 * k + 1]];
        if (a < 0 || b < 0 || a == b || rlabel[a] != rlabel[b]) continue;
        if (a > b) std::swap(a, b);
        keys.push_back(static_cast<std::uint64_t>(a) * R + static_cast<std::uint64_t>(b));
    }
    {
        std::vector<std::uint32_t> dummy(keys.size());
        radix_sort_pairs(keys, dummy, bit_width_u64(static_cast<std::uint64_t>(R) * R), threads);
    }
    std::vector<std::vector<std::pair<std::int32_t, index_t>>> adj(R);
    for (std::size_t i = 0; i < keys.size();) {
        std::size_t j = i;
        while (j < keys.size() && keys[j] == keys[i]) ++j;
        const auto a = static_cast<std::int32_t>(keys[i] / R), b = static_cast<std::int32_t>(keys[i] % R);
        const index_t c = static_cast<index_t>(j - i);
        adj[a].emplace_back(b, c);
        adj[b].emplace_back(a, c);
        i = j;
    }
    std::vector<std::uint64_t>().swap(keys);

    UnionFind<index_t> uf(R);

    using Item = std::pair<index_t, index_t>;  // (size, id), min-heap
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
    for (std::size_t a = 0; a < R; ++a)
        if (size[a] < min_size) heap.emplace(size[a], static_cast<index_t>(a));
    std::vector<index_t> acc(R, 0);
    std::vector<std::int32_t> touched;
    while (!heap.empty()) {
        const Item it = heap.top();
        heap.pop();
        const index_t s = it.second;
        if (!uf.is_root(s) || size[s] != it.first) continue;  // merged away or grown since
        // Resolve, deduplicate and compact the adjacency of s.
        touched.clear();
        for (const auto& nb : adj[s]) {
            const index_t t = uf.find(nb.first);
            if (t == s) continue;
            if (acc[t] == 0) touched.push_back(static_cast<std::int32_t>(t));
            acc[t] += nb.second;
        }
        auto& list = adj[s];
        list.clear();
        index_t best = -1, best_c = 0;
        for (const std::int32_t t : touched) {
            const index_t c = acc[t];
            list.emplace_back(t, c);
            acc[t] = 0;
            if (best < 0 || c > best_c || (c == best_c && (size[t] > size[best] || (size[t] == size[best] && t < best)))) {
                best = t;
                best_c = c;
            }
        }
        if (best < 0) continue;  // no same-label neighbour: it can never get one
        uf.attach(s, best);
        size[best] += size[s];
        if (adj[s].size() > adj[best].size()) adj[s].swap(adj[best]);
        adj[best].insert(adj[best].end(), adj[s].begin(), adj[s].end());
        std::vector<std::pair<std::int32_t, index_t>>().swap(adj[s]);
        if (size[best] < min_size) heap.emplace(size[best], best);
    }

    std::vector<index_t> root(n, -1);
    for (std::size_t i = 0; i < n; ++i)
        if (rid[i] >= 0) root[i] = uf.find(rid[i]);
    std::vector<index_t> out;
    renumber_by_first(root.data(), n, out);
    return out;
}

}  // namespace overseg
