#include "overseg/kdtree.hpp"

#include <algorithm>
#include <limits>
#include <map>
#include <thread>

#include "overseg/neighbors.hpp"

namespace overseg {
namespace knn_detail {

namespace {

constexpr std::size_t kLeafSize = 16;

template <class T>
struct Pt {
    T x[3];
    std::uint32_t id;
};

template <class T>
struct Node {
    T lo[3], hi[3];        // tight bounding box of the node's points
    std::uint32_t begin, end;  // range in Tree::pts
    std::uint32_t min_id;  // smallest point id in the subtree
    std::int32_t right;    // right child (the left child is the next node); -1 for a leaf
};

template <class T>
struct Tree {
    std::vector<Pt<T>> pts;
    std::vector<Node<T>> nodes;           // preorder
    std::vector<std::uint32_t> leaves;    // leaf node ids in tree order
    std::vector<std::uint32_t> parent;    // parent node id (root: itself)
};

// Node count of a subtree over n points; the shape depends on n only, so children's
// slots in the preorder array are known before they are built (parallel build).
class ShapeTable {
   public:
    explicit ShapeTable(std::size_t n) { count(n); }
    std::size_t at(std::size_t n) const { return n <= kLeafSize ? 1 : memo_.at(n); }

   private:
    std::size_t count(std::size_t n) {
        if (n <= kLeafSize) return 1;
        auto it = memo_.find(n);
        if (it != memo_.end()) return it->second;
        const std::size_t c = 1 + count(n / 2) + count(n - n / 2);
        memo_.emplace(n, c);
        return c;
    }
    std::map<std::size_t, std::size_t> memo_;
};

template <class T>
void build_node(Tree<T>& t, const ShapeTable& shape, std::size_t node, std::size_t b, std::size_t e,
                const double box_lo[3], const double box_hi[3], int spawn_levels) {
    Pt<T>* pts = t.pts.data();
    Node<T>& nd = t.nodes[node];
    nd.begin = static_cast<std::uint32_t>(b);
    nd.end = static_cast<std::uint32_t>(e);
    const std::size_t n = e - b;
    if (n <= kLeafSize) {
        nd.right = -1;
        std::uint32_t mid = kNoId;
        for (int a = 0; a < 3; ++a) nd.lo[a] = nd.hi[a] = pts[b].x[a];
        for (std::size_t i = b; i < e; ++i) {
            for (int a = 0; a < 3; ++a) {
                nd.lo[a] = std::min(nd.lo[a], pts[i].x[a]);
                nd.hi[a] = std::max(nd.hi[a], pts[i].x[a]);
            }
            mid = std::min(mid, pts[i].id);
        }
        nd.min_id = mid;
        return;
    }
    int axis = 0;
    double width = box_hi[0] - box_lo[0];
    for (int a = 1; a < 3; ++a)
        if (box_hi[a] - box_lo[a] > width) {
            width = box_hi[a] - box_lo[a];
            axis = a;
        }
    const std::size_t half = n / 2;
    const std::size_t mid = b + half;
    std::nth_element(pts + b, pts + mid, pts + e, [axis](const Pt<T>& p, const Pt<T>& q) {
        return p.x[axis] < q.x[axis] || (p.x[axis] == q.x[axis] && p.id < q.id);
    });
    const double split = static_cast<double>(pts[mid].x[axis]);
    double left_hi[3] = {box_hi[0], box_hi[1], box_hi[2]};
    double right_lo[3] = {box_lo[0], box_lo[1], box_lo[2]};
    left_hi[axis] = split;
    right_lo[axis] = split;
    const std::size_t left = node + 1;
    const std::size_t right = node + 1 + shape.at(half);
    nd.right = static_cast<std::int32_t>(right);
    if (spawn_levels > 0) {
        std::thread worker(
            [&]() { build_node(t, shape, right, mid, e, right_lo, box_hi, spawn_levels - 1); });
        build_node(t, shape, left, b, mid, box_lo, left_hi, spawn_levels - 1);
        worker.join();
    } else {
        build_node(t, shape, left, b, mid, box_lo, left_hi, 0);
        build_node(t, shape, right, mid, e, right_lo, box_hi, 0);
    }
    const Node<T>& l = t.nodes[left];
    const Node<T>& r = t.nodes[right];
    Node<T>& me = t.nodes[node];
    for (int a = 0; a < 3; ++a) {
        me.lo[a] = std::min(l.lo[a], r.lo[a]);
        me.hi[a] = std::max(l.hi[a], r.hi[a]);
    }
    me.min_id = std::min(l.min_id, r.min_id);
}

template <class T>
Tree<T> build_tree(const T* xyz, std::size_t n, const double* origin, int threads) {
    Tree<T> t;
    t.pts.resize(n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            for (int a = 0; a < 3; ++a) t.pts[i].x[a] = stored(xyz, i, a, origin);
            t.pts[i].id = static_cast<std::uint32_t>(i);
        }
    });
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
        lo[a] = std::numeric_limits<double>::infinity();
        hi[a] = -std::numeric_limits<double>::infinity();
    }
    for (const Pt<T>& p : t.pts)
        for (int a = 0; a < 3; ++a) {
            lo[a] = std::min(lo[a], static_cast<double>(p.x[a]));
            hi[a] = std::max(hi[a], static_cast<double>(p.x[a]));
        }
    ShapeTable shape(n);
    const std::size_t m = shape.at(n);
    require(m < static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()), "too many points for knn");
    t.nodes.resize(m);
    const int workers = resolve_threads(threads);
    int levels = 0;
    if (workers > 1)
        while ((1 << (levels + 1)) <= workers && levels < 8) ++levels;
    if (n < 100000) levels = 0;
    build_node(t, shape, 0, 0, n, lo, hi, levels);
    t.parent.assign(m, 0);
    for (std::size_t i = 0; i < m; ++i) {
        if (t.nodes[i].right < 0) {
            t.leaves.push_back(static_cast<std::uint32_t>(i));
        } else {
            t.parent[i + 1] = static_cast<std::uint32_t>(i);
            t.parent[static_cast<std::size_t>(t.nodes[i].right)] = static_cast<std::uint32_t>(i);
        }
    }
    return t;
}

template <class T>
inline double box_d2(const Node<T>& nd, const double q[3]) {
    double s = 0.0;
    for (int a = 0; a < 3; ++a) {
        const double lo = static_cast<double>(nd.lo[a]);
        const double hi = static_cast<double>(nd.hi[a]);
        const double d = q[a] < lo ? lo - q[a] : (q[a] > hi ? q[a] - hi : 0.0);
        s += d * d;
    }
    return s;
}

template <class T>
inline void scan_leaf(const Pt<T>* pts, const Node<T>& nd, const double q[3], std::uint32_t self, Cand* buf,
                      std::size_t k) {
    for (std::uint32_t i = nd.begin; i < nd.end; ++i) {
        const Pt<T>& p = pts[i];
        const double dx = q[0] - static_cast<double>(p.x[0]);
        const double dy = q[1] - static_cast<double>(p.x[1]);
        const double dz = q[2] - static_cast<double>(p.x[2]);
        const double d2 = dx * dx + dy * dy + dz * dz;
        if (!better(d2, p.id, buf[k - 1]) || p.id == self) continue;
        std::size_t pos = k - 1;
        while (pos > 0 && better(d2, p.id, buf[pos - 1])) {
            buf[pos] = buf[pos - 1];
            --pos;
        }
        buf[pos] = Cand{d2, p.id};
    }
}

template <class T>
inline void descend(const Tree<T>& t, std::uint32_t start, double start_d2, const double q[3], std::uint32_t self,
                    Cand* buf, std::size_t k) {
    const Node<T>* nodes = t.nodes.data();
    const Pt<T>* pts = t.pts.data();
    struct Item {
        double d2;
        std::uint32_t node;
    };
    Item stack[192];
    int sp = 0;
    stack[sp++] = Item{start_d2, start};
    while (sp > 0) {
        const Item it = stack[--sp];
        const Node<T>& nd = nodes[it.node];
        if (!better(it.d2, nd.min_id, buf[k - 1])) continue;
        if (nd.right < 0) {
            scan_leaf(pts, nd, q, self, buf, k);
            continue;
        }
        const std::uint32_t l = it.node + 1;
        const std::uint32_t r = static_cast<std::uint32_t>(nd.right);
        const double dl = box_d2(nodes[l], q);
        const double dr = box_d2(nodes[r], q);
        const Cand& w = buf[k - 1];
        if (dl <= dr) {
            if (better(dr, nodes[r].min_id, w)) stack[sp++] = Item{dr, r};
            if (better(dl, nodes[l].min_id, w)) stack[sp++] = Item{dl, l};
        } else {
            if (better(dl, nodes[l].min_id, w)) stack[sp++] = Item{dl, l};
            if (better(dr, nodes[r].min_id, w)) stack[sp++] = Item{dr, r};
        }
    }
}

// Query from the root (knn_query). buf (k entries) ends sorted by (d2, id); unfilled
// entries keep id == kNoId.
template <class T>
void search(const Tree<T>& t, const double q[3], double r2, Cand* buf, std::size_t k) {
    for (std::size_t j = 0; j < k; ++j) buf[j] = Cand{r2, kNoId};
    descend(t, 0, box_d2(t.nodes[0], q), q, kNoId, buf, k);
}

// Self query from its own leaf upwards: scan the leaf, then at each ancestor search the
// sibling subtree (pruned by its box).
template <class T>
void search_up(const Tree<T>& t, const double q[3], std::uint32_t self, std::uint32_t leaf, double r2, Cand* buf,
               std::size_t k) {
    for (std::size_t j = 0; j < k; ++j) buf[j] = Cand{r2, kNoId};
    const Node<T>* nodes = t.nodes.data();
    scan_leaf(t.pts.data(), nodes[leaf], q, self, buf, k);
    std::uint32_t node = leaf;
    while (node != 0) {
        const std::uint32_t p = t.parent[node];
        const std::uint32_t sib = (node == p + 1) ? static_cast<std::uint32_t>(nodes[p].right) : p + 1;
        const double d = box_d2(nodes[sib], q);
        if (better(d, nodes[sib].min_id, buf[k - 1])) descend(t, sib, d, q, self, buf, k);
        node = p;
    }
}

}  // namespace

template <class T>
void kdtree_self_knn(const T* xyz, std::size_t n, const double* origin, std::size_t k, double r2,
                     const RowWriter& out, int threads, const FeatureSink<T>* feat) {
    const Tree<T> t = build_tree(xyz, n, origin, threads);
    const int workers = resolve_threads(threads);
    FeatureSink<T> sink = feat ? *feat : FeatureSink<T>{};
    sink.xyz = xyz;  // tree rows gather from the input
    const std::size_t nl = t.leaves.size();
    parallel_chunks(nl, static_cast<std::size_t>(workers) * 16, workers,
                    [&](std::size_t lb, std::size_t le, std::size_t) {
                        std::vector<Cand> buf(k);
                        std::vector<double> off(3 * (k + 1));
                        const FeatureSink<T> fs = sink;
                        for (std::size_t li = lb; li < le; ++li) {
                            const std::uint32_t leaf = t.leaves[li];
                            const Node<T>& nd = t.nodes[leaf];
                            for (std::uint32_t s = nd.begin; s < nd.end; ++s) {
                                const Pt<T>& p = t.pts[s];
                                const double q[3] = {static_cast<double>(p.x[0]), static_cast<double>(p.x[1]),
                                                     static_cast<double>(p.x[2])};
                                search_up(t, q, p.id, leaf, r2, buf.data(), k);
                                out(p.id, buf.data());
                                if (feat) fs.row(p.id, buf.data(), off.data());
                            }
                        }
                    });
}

template <class T>
void kdtree_finish_open(const T* xyz, std::size_t n, const double* origin, const std::vector<std::uint32_t>& open,
                        std::size_t k, double r2, const RowWriter& out, int threads, const FeatureSink<T>* feat) {
    const Tree<T> t = build_tree(xyz, n, origin, threads);
    const int workers = resolve_threads(threads);
    FeatureSink<T> sink = feat ? *feat : FeatureSink<T>{};
    sink.xyz = xyz;  // tree rows gather from the input
    parallel_chunks(open.size(), static_cast<std::size_t>(workers) * 16, workers,
                    [&](std::size_t b, std::size_t e, std::size_t) {
                        std::vector<Cand> buf(k);
                        std::vector<double> off(3 * (k + 1));
                        const FeatureSink<T> fs = sink;
                        for (std::size_t i = b; i < e; ++i) {
                            const std::uint32_t id = open[i];
                            double q[3];
                            for (int a = 0; a < 3; ++a) q[a] = static_cast<double>(stored(xyz, id, a, origin));
                            for (std::size_t j = 0; j < k; ++j) buf[j] = Cand{r2, kNoId};
                            descend(t, 0, box_d2(t.nodes[0], q), q, id, buf.data(), k);
                            out(id, buf.data());
                            if (feat) fs.row(id, buf.data(), off.data());
                        }
                    });
}

template void kdtree_self_knn<float>(const float*, std::size_t, const double*, std::size_t, double, const RowWriter&,
                                     int, const FeatureSink<float>*);
template void kdtree_self_knn<double>(const double*, std::size_t, const double*, std::size_t, double,
                                      const RowWriter&, int, const FeatureSink<double>*);
template void kdtree_finish_open<float>(const float*, std::size_t, const double*, const std::vector<std::uint32_t>&,
                                        std::size_t, double, const RowWriter&, int, const FeatureSink<float>*);
template void kdtree_finish_open<double>(const double*, std::size_t, const double*,
                                         const std::vector<std::uint32_t>&, std::size_t, double, const RowWriter&,
                                         int, const FeatureSink<double>*);

}  // namespace knn_detail

using namespace knn_detail;

template <class T>
KnnResult knn_query(const T* ref, std::size_t n_ref, const T* query, std::size_t n_query, std::size_t k,
                    double max_radius, const double* origin, int threads, const KnnOptions& opt) {
    check_args(n_ref, k, max_radius);
    KnnResult r;
    const RowWriter out = make_result(r, n_query, k, opt, threads);
    if (n_ref == 0 || n_query == 0) return r;
    const Tree<T> t = build_tree(ref, n_ref, origin, threads);
    const double r2 = radius_sq(max_radius);
    const int workers = resolve_threads(threads);
    parallel_chunks(n_query, static_cast<std::size_t>(workers) * 16, workers,
                    [&](std::size_t b, std::size_t e, std::size_t) {
                        std::vector<Cand> buf(k);
                        for (std::size_t i = b; i < e; ++i) {
                            double q[3];
                            for (int a = 0; a < 3; ++a) q[a] = static_cast<double>(stored(query, i, a, origin));
                            search(t, q, r2, buf.data(), k);
                            out(i, buf.data());
                        }
                    });
    return r;
}

template KnnResult knn_query<float>(const float*, std::size_t, const float*, std::size_t, std::size_t, double,
                                    const double*, int, const KnnOptions&);
template KnnResult knn_query<double>(const double*, std::size_t, const double*, std::size_t, std::size_t, double,
                                     const double*, int, const KnnOptions&);

}  // namespace overseg
