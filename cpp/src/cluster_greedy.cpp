#include "overseg/cluster_greedy.hpp"

#include <algorithm>
#include <utility>

#include "overseg/cluster_keys.hpp"
#include "overseg/union_find.hpp"

namespace overseg {
namespace cluster_detail {

namespace {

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

// Exact global greedy on a region adjacency. Region lists live in their row (shrunk in
// place when resolved) until a merged list outgrows it, then in a pooled overflow vector.
template <class T>
class Agglomerator {
public:
    Agglomerator(std::size_t n, std::size_t c, RegionAdjacency&& g, std::vector<T>&& mean, std::vector<double>&& w,
                 const ClusterOptions& opt, double w_ref)
        : n_(n), c_(c), opt_(opt), g_(std::move(g)), mean_(std::move(mean)), w_(std::move(w)), regions_(n),
          len_(n), slot_(n, -1), pos_(n, -1), best_(n, Best{0.0, -1}), heap_(n), w_ref_(w_ref) {
        for (std::size_t i = 0; i < n; ++i) len_[i] = static_cast<std::int32_t>(g_.off[i + 1] - g_.off[i]);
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
        for (std::size_t i = 0; i < n_; ++i) root[i] = regions_.find(static_cast<std::int32_t>(i));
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

    // Resolves stale ids of src[0..len) (duplicates summed, r itself dropped), appending to
    // out at out[base..]; returns the new length. In place when out == src and base == 0.
    std::int32_t resolve_into(std::int32_t r, const Nbr* src, std::int32_t len, Nbr* out, std::int32_t base) {
        std::int32_t k = base;
        for (std::int32_t q = 0; q < len; ++q) {
            const Nbr nb = src[q];
            const std::int32_t x = regions_.find(nb.id);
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
        regions_.attach(b, a);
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
    RegionAdjacency g_;
    std::vector<T> mean_;
    std::vector<double> w_;
    UnionFind<std::int32_t> regions_;  // merged regions point to the region that kept them
    std::vector<std::int32_t> len_, slot_, free_;
    std::vector<std::vector<Nbr>> pool_;
    std::vector<std::int32_t> pos_;
    std::vector<Best> best_;
    std::vector<Nbr> scratch_;
    CandHeap heap_;
    double w_ref_ = 1.0;
};

}  // namespace

template <class T>
std::vector<std::int32_t> greedy_merge(RegionAdjacency&& g, std::vector<T>&& mean, std::vector<double>&& w,
                                       std::size_t c, const ClusterOptions& opt, double w_ref, std::size_t target,
                                       int threads) {
    const std::size_t m = g.off.size() - 1;
    Agglomerator<T> agg(m, c, std::move(g), std::move(mean), std::move(w), opt, w_ref);
    return agg.run(target, threads);
}

template std::vector<std::int32_t> greedy_merge<float>(RegionAdjacency&&, std::vector<float>&&, std::vector<double>&&,
                                                       std::size_t, const ClusterOptions&, double, std::size_t, int);
template std::vector<std::int32_t> greedy_merge<double>(RegionAdjacency&&, std::vector<double>&&,
                                                        std::vector<double>&&, std::size_t, const ClusterOptions&,
                                                        double, std::size_t, int);

}  // namespace cluster_detail
}  // namespace overseg
