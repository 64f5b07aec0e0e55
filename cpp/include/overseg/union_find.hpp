// Disjoint-set forest (union-find) over the ids 0..n-1, the one used by every kernel.
// Algorithm: each set is a tree of parent links whose root names the set; find walks to the
// root with path halving (every visited node is re-linked to its grandparent), which keeps
// the trees shallow without recursion. Union is left to the caller (attach one root under
// another): kernels choose the surviving root by their own rule (smaller id, larger set,
// the region a merge keeps), so results stay deterministic. Cost: O(alpha(n)) amortised per
// find with union by size or rank, O(log n) amortised with path halving alone; O(n) memory.
#pragma once

#include <cstddef>
#include <vector>

namespace overseg {

template <class I>
class UnionFind {
public:
    UnionFind() = default;
    explicit UnionFind(std::size_t n) : parent_(n) {
        for (std::size_t i = 0; i < n; ++i) parent_[i] = static_cast<I>(i);
    }

    // Root of x, halving the path on the way.
    I find(I x) {
        while (parent_[x] != x) {
            parent_[x] = parent_[parent_[x]];
            x = parent_[x];
        }
        return x;
    }

    // Root of x without modifying the forest (safe from several threads at once).
    I find_readonly(I x) const {
        while (parent_[x] != x) x = parent_[x];
        return x;
    }

    bool is_root(I x) const { return parent_[x] == x; }

    // Links the root `root` under `to` (the set of `root` joins the set of `to`).
    void attach(I root, I to) { parent_[root] = to; }

    std::size_t size() const { return parent_.size(); }

private:
    std::vector<I> parent_;
};

}  // namespace overseg
