#include "overseg/cluster.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "overseg/radix.hpp"
#include "overseg/regions.hpp"

namespace overseg {

namespace {

struct Nbr {
    std::int32_t id;
    float w;  // summed weight of the edges to that region
};

// The best merge of one region (its owner): pair (a, b), a < b, and its key.
struct Cand {
    double key;
    std::int32_t a, b;
    std::int32_t owner;
};

// Total order: key, then (a, b), then owner (two owners may hold the same pair).
inline bool cand_less(const Cand& x, const Cand& y) {
    if (x.key != y.key) return x.key < y.key;
    if (x.a != y.a) return x.a < y.a;
    if (x.b != y.b) return x.b < y.b;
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

template <class T>
class Agglomerator {
public:
    Agglomerator(std::size_t n, std::size_t c, const T* features, const double* weights, const ClusterOptions& opt)
        : n_(n), c_(c), opt_(opt), mean_(features, features + n * c), w_(n, 1.0), parent_(n),
          adj_(n), pos_(n, -1), best_(n, Best{0.0, -1}), heap_(n) {
        if (weights) std::copy(weights, weights + n, w_.begin());
        double total = 0.0;
        for (std::size_t i = 0; i < n; ++i) total += w_[i];
        for (std::size_t i = 0; i < n; ++i) parent_[i] = static_cast<std::int32_t>(i);
        const double parts = opt.n_target > 0 ? static_cast<double>(opt.n_target) : static_cast<double>(n);
        w_ref_ = total / std::max(1.0, parts);
        if (!(w_ref_ > 0)) w_ref_ = 1.0;
    }

    // Unique undirected edges (u < v) with summed weights; builds node adjacency.
    void set_edges(const index_t* edges, std::size_t e, const double* edge_weights, int threads) {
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
        radix_sort_pairs(keys, idx, 32 + bit_width_u64(n_), threads);
        std::vector<std::uint32_t> deg(n_, 0);
        for (std::size_t i = 0; i < keys.size();) {
            std::size_t j = i;
            double s = 0.0;
            while (j < keys.size() && keys[j] == keys[i]) {
                s += edge_weights ? edge_weights[idx[j]] : 1.0;
                ++j;
            }
            const auto u = static_cast<std::int32_t>(keys[i] >> 32), v = static_cast<std::int32_t>(keys[i] & 0xffffffffu);
            eu_.push_back(u);
            ev_.push_back(v);
            ew_.push_back(static_cast<float>(s));
            ++deg[u];
            ++deg[v];
            i = j;
        }
        for (std::size_t i = 0; i < n_; ++i) adj_[i].reserve(deg[i]);
        for (std::size_t k = 0; k < eu_.size(); ++k) {
            adj_[eu_[k]].push_back({ev_[k], ew_[k]});
            adj_[ev_[k]].push_back({eu_[k], ew_[k]});
        }
        std::vector<std::int32_t>().swap(eu_);
        std::vector<std::int32_t>().swap(ev_);
        std::vector<float>().swap(ew_);
    }

    double key(std::int32_t a, std::int32_t b, double shared) const {
        const T* ma = mean_.data() + static_cast<std::size_t>(a) * c_;
        const T* mb = mean_.data() + static_cast<std::size_t>(b) * c_;
        double d2 = 0.0;
        for (std::size_t j = 0; j < c_; ++j) {
            const double d = static_cast<double>(ma[j]) - static_cast<double>(mb[j]);
            d2 += d * d;
        }
        const double wa = w_[a], wb = w_[b], ws = wa + wb;
        double k = wa * wb / ws * d2;
        if (opt_.size_exponent != 0.0) k *= std::pow(ws / w_ref_, opt_.size_exponent);
        if (opt_.boundary_exponent != 0.0) k /= std::pow(std::max(shared, 1e-12), opt_.boundary_exponent);
        if (opt_.boundary_weight != 0.0) k -= opt_.boundary_weight * shared;
        return k;
    }

    std::vector<index_t> run(int threads) {
        // Initial best partner of every node (costs in parallel, independent of threads).
        std::vector<std::vector<Nbr>>& adj = adj_;
        parallel_for(n_, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i) best_of(static_cast<std::int32_t>(i), adj[i]);
        });
        {
            std::vector<Cand> items;
            items.reserve(n_);
            for (std::size_t i = 0; i < n_; ++i)
                if (best_[i].nb >= 0) items.push_back(entry(static_cast<std::int32_t>(i)));
            heap_.build(std::move(items));
        }
        std::size_t regions = n_;
        const std::size_t target = opt_.n_target > 0 ? static_cast<std::size_t>(opt_.n_target) : 1;
        while (regions > target && !heap_.empty()) {
            const Cand cd = heap_.top();
            if (cd.key > opt_.regularization) break;
            merge(cd.a, cd.b);
            --regions;
        }
        std::vector<index_t> root(n_);
        for (std::size_t i = 0; i < n_; ++i) root[i] = find(static_cast<std::int32_t>(i));
        std::vector<index_t> out;
        renumber_by_first(root.data(), n_, out);
        return out;
    }

private:
    struct Best {
        double key;
        std::int32_t nb;  // -1: no neighbour
    };

    // (key, lo, hi) lexicographic order of candidate pairs.
    static bool before(double k1, std::int32_t a1, std::int32_t b1, double k2, std::int32_t a2, std::int32_t b2) {
        if (k1 != k2) return k1 < k2;
        if (a1 != a2) return a1 < a2;
        return b1 < b2;
    }

    Cand entry(std::int32_t r) const {
        const Best& bs = best_[r];
        return {bs.key, std::min(r, bs.nb), std::max(r, bs.nb), r};
    }

    // Best partner of r over a resolved, duplicate-free neighbour list.
    void best_of(std::int32_t r, const std::vector<Nbr>& list) {
        Best bs{0.0, -1};
        for (const Nbr& nb : list) {
            const double k = key(r, nb.id, nb.w);
            if (bs.nb < 0 || before(k, std::min(r, nb.id), std::max(r, nb.id), bs.key, std::min(r, bs.nb),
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

    // Resolves stale ids of r's list, sums duplicates, drops r itself.
    void resolve(std::int32_t r, std::vector<Nbr>& out, const std::vector<Nbr>* extra) {
        out.clear();
        const std::vector<Nbr>* lists[2] = {&adj_[r], extra};
        for (const std::vector<Nbr>* list : lists) {
            if (!list) continue;
            for (const Nbr& nb : *list) {
                const std::int32_t x = find(nb.id);
                if (x == r) continue;
                std::int32_t& p = pos_[x];
                if (p < 0) {
                    p = static_cast<std::int32_t>(out.size());
                    out.push_back({x, nb.w});
                } else {
                    out[static_cast<std::size_t>(p)].w += nb.w;
                }
            }
        }
        for (const Nbr& nb : out) pos_[nb.id] = -1;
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
        resolve(a, scratch_, &adj_[b]);
        adj_[a].swap(scratch_);
        std::vector<Nbr>().swap(adj_[b]);
        // New best of a; neighbours either compare against a or, when their best was a or b, rescan.
        Best bs{0.0, -1};
        for (const Nbr& nb : adj_[a]) {
            const std::int32_t x = nb.id;
            const double k = key(a, x, nb.w);
            const std::int32_t lo = std::min(a, x), hi = std::max(a, x);
            if (bs.nb < 0 || before(k, lo, hi, bs.key, std::min(a, bs.nb), std::max(a, bs.nb))) bs = {k, x};
            Best& bx = best_[x];
            if (bx.nb == a || bx.nb == b) {
                resolve(x, scratch_, nullptr);
                adj_[x].swap(scratch_);
                best_of(x, adj_[x]);
                set_best(x);
            } else if (bx.nb < 0 || before(k, lo, hi, bx.key, std::min(x, bx.nb), std::max(x, bx.nb))) {
                bx = {k, a};
                set_best(x);
            }
        }
        best_[a] = bs;
        set_best(a);
    }

    std::size_t n_, c_;
    ClusterOptions opt_;
    std::vector<T> mean_;
    std::vector<double> w_;
    std::vector<std::int32_t> parent_;
    std::vector<std::vector<Nbr>> adj_;
    std::vector<std::int32_t> pos_;
    std::vector<Best> best_;
    std::vector<Nbr> scratch_;
    std::vector<std::int32_t> eu_, ev_;
    std::vector<float> ew_;
    CandHeap heap_;
    double w_ref_ = 1.0;
};

}  // namespace

template <class T>
std::vector<index_t> cluster_superpoints(const index_t* edges, std::size_t e, const T* features, std::size_t n,
                                         std::size_t c, const double* weights, const double* edge_weights,
                                         const ClusterOptions& opt, int threads) {
    if (n == 0) return {};
    require(n < (std::size_t(1) << 31), "cluster_superpoints supports at most 2^31 - 1 nodes");
    require(e < (std::size_t(1) << 32), "cluster_superpoints supports at most 2^32 - 1 edges");
    require(opt.n_target > 0 || std::isfinite(opt.regularization), "give n_superpoints or a finite regularization");
    for (std::size_t i = 0; i < 2 * e; ++i)
        require(edges[i] >= 0 && static_cast<std::size_t>(edges[i]) < n, "edge node id out of range [0, n)");
    Agglomerator<T> agg(n, c, features, weights, opt);
    agg.set_edges(edges, e, edge_weights, threads);
    return agg.run(threads);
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
    std::vector<index_t> edges;
    edges.reserve(4 * n);
    for (std::size_t y = 0; y < h; ++y)
        for (std::size_t x = 0; x < w; ++x) {
            const std::size_t p = y * w + x;
            const index_t u = node[p];
            if (u < 0) continue;
            std::copy(image + p * c, image + (p + 1) * c, feats.begin() + static_cast<std::size_t>(u) * c);
            if (x + 1 < w && node[p + 1] >= 0) { edges.push_back(u); edges.push_back(node[p + 1]); }
            if (y + 1 < h && node[p + w] >= 0) { edges.push_back(u); edges.push_back(node[p + w]); }
        }
    std::vector<index_t> lab = cluster_superpoints<T>(edges.data(), edges.size() / 2, feats.data(), n, c, nullptr,
                                                      nullptr, opt, threads);
    for (std::size_t p = 0; p < hw; ++p)
        if (node[p] >= 0) out[p] = lab[static_cast<std::size_t>(node[p])];
    return out;
}

template std::vector<index_t> cluster_superpoints<float>(const index_t*, std::size_t, const float*, std::size_t,
                                                         std::size_t, const double*, const double*,
                                                         const ClusterOptions&, int);
template std::vector<index_t> cluster_superpoints<double>(const index_t*, std::size_t, const double*, std::size_t,
                                                          std::size_t, const double*, const double*,
                                                          const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<float>(const float*, std::size_t, std::size_t, std::size_t,
                                                  const std::uint8_t*, const ClusterOptions&, int);
template std::vector<index_t> cluster_grid<double>(const double*, std::size_t, std::size_t, std::size_t,
                                                   const std::uint8_t*, const ClusterOptions&, int);

}  // namespace overseg
