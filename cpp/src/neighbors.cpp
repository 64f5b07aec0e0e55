#include "overseg/neighbors.hpp"

#include "overseg/features.hpp"
#include "overseg/radix.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <thread>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__) && \
    !defined(OVERSEG_NO_CLONES)
#include <immintrin.h>
#endif

namespace overseg {

namespace {


constexpr std::size_t kLeafSize = 16;
constexpr std::uint32_t kNoId = 0xFFFFFFFFu;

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
inline T stored(const T* xyz, std::size_t i, int a, const double* origin) {
    return origin ? static_cast<T>(static_cast<double>(xyz[i * 3 + a]) - origin[a]) : xyz[i * 3 + a];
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

struct Cand {
    double d2;
    std::uint32_t id;
    std::uint32_t pos = 0;  // grid: the point's position in cell order (fused features)
};

// (d2, id) < (w.d2, w.id)
inline bool better(double d2, std::uint32_t id, const Cand& w) {
    return d2 < w.d2 || (d2 == w.d2 && id < w.id);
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

template <class I>
inline void write_row(const Cand* buf, std::size_t k, I* oi, float* od) {
    for (std::size_t j = 0; j < k; ++j) {
        const bool none = buf[j].id == kNoId;
        oi[j] = none ? I(-1) : static_cast<I>(buf[j].id);
        if (od) od[j] = none ? std::numeric_limits<float>::infinity() : static_cast<float>(std::sqrt(buf[j].d2));
    }
}

// Output rows of a KnnResult: int64 or int32 indices, distances optional.
struct RowWriter {
    index_t* i64 = nullptr;
    std::int32_t* i32 = nullptr;
    float* dist = nullptr;
    std::size_t k = 0;
    void operator()(std::size_t row, const Cand* buf) const {
        float* od = dist ? dist + row * k : nullptr;
        if (i32)
            write_row(buf, k, i32 + row * k, od);
        else
            write_row(buf, k, i64 + row * k, od);
    }
};

RowWriter make_result(KnnResult& r, std::size_t n, std::size_t k, const KnnOptions& opt) {
    RowWriter w;
    w.k = k;
    if (opt.int32) {
        require(n <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()),
                "int32 indices need fewer than 2^31 points");
        assign_big(r.indices32, n * k, -1);
        w.i32 = r.indices32.data();
    } else {
        assign_big(r.indices, n * k, -1);
        w.i64 = r.indices.data();
    }
    if (opt.distances) {
        assign_big(r.distances, n * k, std::numeric_limits<float>::infinity());
        w.dist = r.distances.data();
    }
    return w;
}

void check_args(std::size_t n, std::size_t k, double max_radius) {
    require(k > 0, "k must be positive");
    require(!(max_radius < 0) && !std::isnan(max_radius), "max_radius must be >= 0");
    require(n < static_cast<std::size_t>(kNoId), "knn supports at most 2^32 - 2 points");
}

inline double radius_sq(double max_radius) {
    return std::isinf(max_radius) ? std::numeric_limits<double>::infinity() : max_radius * max_radius;
}

// ------------------------------------------------------------ grid self-kNN
// Points bucketed into cubic cells of side s (sorted by cell key); cells of one (x, y)
// column are contiguous and found through an open-addressing hash of the column.

struct ColSlot {
    std::uint64_t col;  // kEmptyCol: free
    std::uint32_t cb, ce;  // cell range of the column
};
constexpr std::uint64_t kEmptyCol = ~std::uint64_t(0);

inline std::uint64_t mix64(std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

template <class T>
struct Grid {
    double lo[3] = {0, 0, 0};
    double s = 1.0, inv = 1.0, margin = 0.0;
    std::int64_t dim[3] = {1, 1, 1};
    std::vector<T> px, py, pz;           // coordinates in cell order
    std::vector<std::uint32_t> ids;      // point id in cell order
    std::vector<std::uint64_t> cell_key; // sorted unique keys (col * dim[2] + iz)
    std::vector<std::uint32_t> cell_begin;  // (cells + 1) offsets into px/ids
    std::vector<std::uint32_t> col_first;  // dense (dim0 * dim1 + 1) column -> first cell, or empty
    std::vector<ColSlot> table;            // else: hash of the occupied columns
    std::uint64_t mask = 0;

    std::int64_t cell_of(double x, int a) const {
        const double f = std::floor((x - lo[a]) * inv);
        if (!(f > 0)) return 0;
        return std::min<std::int64_t>(static_cast<std::int64_t>(std::min(f, 9.0e18)), dim[a] - 1);
    }
    const ColSlot* find_col(std::uint64_t col) const {
        for (std::uint64_t h = mix64(col) & mask;; h = (h + 1) & mask) {
            const ColSlot& sl = table[h];
            if (sl.col == col) return &sl;
            if (sl.col == kEmptyCol) return nullptr;
        }
    }
    // Point range [pb, pe) of the cells of column (cx, cy) with z cell in [z0, z1].
    bool range(std::int64_t cx, std::int64_t cy, std::int64_t z0, std::int64_t z1, std::uint32_t& pb,
               std::uint32_t& pe) const {
        if (cx < 0 || cx >= dim[0] || cy < 0 || cy >= dim[1]) return false;
        z0 = std::max<std::int64_t>(z0, 0);
        z1 = std::min<std::int64_t>(z1, dim[2] - 1);
        if (z0 > z1) return false;
        const std::uint64_t col = static_cast<std::uint64_t>(cx * dim[1] + cy);
        std::uint32_t cb, ce;
        if (!col_first.empty()) {
            cb = col_first[col];
            ce = col_first[col + 1];
            if (cb == ce) return false;
        } else {
            const ColSlot* sl = find_col(col);
            if (!sl) return false;
            cb = sl->cb;
            ce = sl->ce;
        }
        const std::uint64_t* kb = cell_key.data() + cb;
        const std::uint64_t* ke = cell_key.data() + ce;
        const std::uint64_t base = col * static_cast<std::uint64_t>(dim[2]);
        const std::uint64_t k0 = base + static_cast<std::uint64_t>(z0), k1 = base + static_cast<std::uint64_t>(z1);
        const std::uint64_t* c0 = kb;
        const std::uint64_t* c1;
        if (ke - kb <= 8) {  // short column: linear
            while (c0 < ke && *c0 < k0) ++c0;
            c1 = c0;
            while (c1 < ke && *c1 <= k1) ++c1;
        } else {
            c0 = std::lower_bound(kb, ke, k0);
            c1 = std::upper_bound(c0, ke, k1);
        }
        if (c0 >= c1) return false;
        pb = cell_begin[static_cast<std::size_t>(c0 - cell_key.data())];
        pe = cell_begin[static_cast<std::size_t>(c1 - cell_key.data())];
        return true;
    }
    // Distance from q (in cell c) to the nearest point outside the block of cells within
    // Chebyshev distance r of c (infinity where the block covers the grid on every side).
    double coverage(const double q[3], const std::int64_t c[3], std::int64_t r) const {
        double cov = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) {
            if (c[a] - r > 0) cov = std::min(cov, q[a] - (lo[a] + static_cast<double>(c[a] - r) * s));
            if (c[a] + r < dim[a] - 1) cov = std::min(cov, (lo[a] + static_cast<double>(c[a] + r + 1) * s) - q[a]);
        }
        return cov - margin;
    }
};

// Point-weighted mean cell occupancy (sum over cells of count^2 / N) for cell side s,
// estimated on the subsample sub (fraction p of the points).
inline double occupancy(const std::vector<double>& sub, double p, const double lo[3], double s) {
    const std::size_t m = sub.size() / 3;
    if (m == 0) return 0.0;
    const double inv = 1.0 / s;
    std::vector<std::uint64_t> keys(m);
    for (std::size_t i = 0; i < m; ++i) {
        std::uint64_t key = 0;
        for (int a = 0; a < 3; ++a) {
            const double f = std::floor((sub[i * 3 + a] - lo[a]) * inv);
            key = key * 2097152u + static_cast<std::uint64_t>(std::min(std::max(f, 0.0), 2097151.0));
        }
        keys[i] = key;
    }
    std::sort(keys.begin(), keys.end());
    double sq = 0.0;
    for (std::size_t i = 0, j; i < m; i = j) {
        for (j = i + 1; j < m && keys[j] == keys[i];) ++j;
        const double c = static_cast<double>(j - i);
        sq += c * c;
    }
    const double ms = static_cast<double>(m);
    return std::max(0.0, sq - (1.0 - p) * ms) / (p * ms);
}

// Cell side giving about `target` points in the cell of an average point.
template <class T>
double choose_cell(const T* xyz, std::size_t n, const double* origin, const double lo[3], const double hi[3],
                   double target) {
    double ext = 0.0, vol = 1.0;
    for (int a = 0; a < 3; ++a) ext = std::max(ext, hi[a] - lo[a]);
    if (!(ext > 0)) return 1.0;
    for (int a = 0; a < 3; ++a) vol *= std::max(hi[a] - lo[a], ext * 1e-3);
    const std::size_t kSub = 1u << 17;
    const double p = n <= kSub ? 1.0 : static_cast<double>(kSub) / static_cast<double>(n);
    const std::uint64_t thr = p >= 1.0 ? ~std::uint64_t(0) : static_cast<std::uint64_t>(p * 18446744073709551615.0);
    std::vector<double> sub;
    sub.reserve(static_cast<std::size_t>(p * static_cast<double>(n) * 1.1 + 16) * 3);
    for (std::size_t i = 0; i < n; ++i)
        if (p >= 1.0 || mix64(i) <= thr)
            for (int a = 0; a < 3; ++a) sub.push_back(static_cast<double>(stored(xyz, i, a, origin)));
    const double s_min = ext / 1048576.0, s_max = ext * 2.0;
    double s = std::min(std::max(std::cbrt(vol * target / static_cast<double>(n)), s_min), s_max);
    double o = occupancy(sub, p, lo, s);
    double dimx = 2.0;  // occupancy ~ s^dimx (2 for surfaces)
    for (int it = 0; it < 6; ++it) {
        if (o > 0.7 * target && o < 1.4 * target) break;
        const double ratio = o > 0 ? target / o : 8.0;
        double s2 = s * std::min(8.0, std::max(0.125, std::pow(ratio, 1.0 / dimx)));
        s2 = std::min(std::max(s2, s_min), s_max);
        if (s2 == s) break;
        const double o2 = occupancy(sub, p, lo, s2);
        if (o2 > 0 && o > 0 && o2 != o) dimx = std::min(3.0, std::max(1.0, std::log(o2 / o) / std::log(s2 / s)));
        s = s2;
        o = o2;
    }
    return s;
}

template <class T>
Grid<T> build_grid(const T* xyz, std::size_t n, const double* origin, double target, int threads) {
    Grid<T> g;
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
        lo[a] = std::numeric_limits<double>::infinity();
        hi[a] = -std::numeric_limits<double>::infinity();
    }
    for (std::size_t i = 0; i < n; ++i)
        for (int a = 0; a < 3; ++a) {
            const double v = static_cast<double>(stored(xyz, i, a, origin));
            lo[a] = std::min(lo[a], v);
            hi[a] = std::max(hi[a], v);
        }
    g.s = choose_cell(xyz, n, origin, lo, hi, target);
    g.inv = 1.0 / g.s;
    double mag = 0.0;
    for (int a = 0; a < 3; ++a) {
        g.lo[a] = lo[a];
        g.dim[a] = static_cast<std::int64_t>(std::floor((hi[a] - lo[a]) * g.inv)) + 1;
        mag = std::max({mag, std::abs(lo[a]), std::abs(hi[a])});
    }
    // Cell bounds are computed with a few roundings: shrink the covered radius by far more.
    g.margin = 1e-9 * (mag + g.s);
    const std::uint64_t d1 = static_cast<std::uint64_t>(g.dim[1]), d2 = static_cast<std::uint64_t>(g.dim[2]);
    const std::uint64_t max_key = (static_cast<std::uint64_t>(g.dim[0]) * d1) * d2;
    std::vector<std::uint64_t> keys;
    resize_big(keys, n);
    resize_big(g.ids, n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            std::uint64_t c[3];
            for (int a = 0; a < 3; ++a)
                c[a] = static_cast<std::uint64_t>(g.cell_of(static_cast<double>(stored(xyz, i, a, origin)), a));
            keys[i] = (c[0] * d1 + c[1]) * d2 + c[2];
            g.ids[i] = static_cast<std::uint32_t>(i);
        }
    });
    radix_sort_pairs(keys, g.ids, bit_width_u64(max_key), threads);
    for (auto* v : {&g.px, &g.py, &g.pz}) resize_big(*v, n);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const std::size_t id = g.ids[i];
            g.px[i] = stored(xyz, id, 0, origin);
            g.py[i] = stored(xyz, id, 1, origin);
            g.pz[i] = stored(xyz, id, 2, origin);
        }
    });
    for (std::size_t i = 0; i < n; ++i)
        if (i == 0 || keys[i] != keys[i - 1]) {
            g.cell_key.push_back(keys[i]);
            g.cell_begin.push_back(static_cast<std::uint32_t>(i));
        }
    g.cell_begin.push_back(static_cast<std::uint32_t>(n));
    std::vector<std::uint64_t>().swap(keys);
    const std::size_t cells = g.cell_key.size();
    const std::uint64_t ncols = static_cast<std::uint64_t>(g.dim[0]) * d1;
    if (ncols <= 4 * static_cast<std::uint64_t>(n) + 4096) {  // dense column table
        g.col_first.assign(ncols + 1, 0);
        std::size_t c = 0;
        for (std::uint64_t col = 0; col <= ncols; ++col) {
            while (c < cells && g.cell_key[c] / d2 < col) ++c;
            g.col_first[col] = static_cast<std::uint32_t>(c);
        }
        return g;
    }
    std::size_t cols = 0;
    for (std::size_t c = 0; c < cells; ++c) cols += (c == 0 || g.cell_key[c] / d2 != g.cell_key[c - 1] / d2);
    std::size_t size = 16;
    while (size < 2 * cols) size <<= 1;
    g.table.assign(size, ColSlot{kEmptyCol, 0, 0});
    g.mask = size - 1;
    for (std::size_t c = 0, e; c < cells; c = e) {
        const std::uint64_t col = g.cell_key[c] / d2;
        for (e = c + 1; e < cells && g.cell_key[e] / d2 == col;) ++e;
        std::uint64_t h = mix64(col) & g.mask;
        while (g.table[h].col != kEmptyCol) h = (h + 1) & g.mask;
        g.table[h] = ColSlot{col, static_cast<std::uint32_t>(c), static_cast<std::uint32_t>(e)};
    }
    return g;
}

inline void insert_cand(Cand* buf, std::size_t k, double d2, std::uint32_t id, std::uint32_t at) {
    std::size_t pos = k - 1;
    while (pos > 0 && better(d2, id, buf[pos - 1])) {
        buf[pos] = buf[pos - 1];
        --pos;
    }
    buf[pos] = Cand{d2, id, at};
}

// Per-query kernels of grid_knn. The distance loop is compiled for AVX2 and the baseline
// target (GCC function multiversioning, chosen at load time), without FMA: AVX2 gives the
// same bits as the baseline for dx*dx + dy*dy + dz*dz (AVX-512 would enable FMA
// contraction). The rank count uses GCC vector types at the native width of AVX-512, AVX2
// or the baseline (a wider type would be split into scalar code), picked at run time;
// other compilers keep the insertion.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__) && \
    !defined(OVERSEG_NO_CLONES)
#define OVERSEG_KNN_X86 1
#define OVERSEG_KNN_CLONES_NOFMA __attribute__((target_clones("avx2", "default")))
#else
#define OVERSEG_KNN_CLONES_NOFMA
#endif

// d[j] = squared distance from q to candidate j.
OVERSEG_KNN_CLONES_NOFMA
void block_d2(const double* __restrict x, const double* __restrict y, const double* __restrict z, std::size_t nc,
              double qx, double qy, double qz, double* __restrict d) {
    for (std::size_t j = 0; j < nc; ++j) {
        const double ex = qx - x[j];
        const double ey = qy - y[j];
        const double ez = qz - z[j];
        d[j] = ex * ex + ey * ey + ez * ez;
    }
}

// Ranks of m values by a branch-free count (8 values at a time against every value): the
// value of rank r is pd[sel[r]] (sel: room for m entries). pd holds m values followed by
// +inf up to a multiple of 8. Returns false when two values are equal (the ranks are then
// not a permutation; the caller breaks the ties by id instead): the ranks sum to
// m (m - 1) / 2 exactly when all values differ.
using RankFn = bool (*)(const double*, std::size_t, std::uint32_t*);

#if defined(__GNUC__) && !defined(__clang__)
template <class VD, class VI>
__attribute__((always_inline)) inline bool rank_select_v(const double* __restrict pd, std::size_t m,
                                                         std::uint32_t* __restrict sel) {
    constexpr std::size_t W = sizeof(VD) / sizeof(double), NV = 8 / W;
    const std::size_t mp = (m + 7) & ~std::size_t(7);
    std::size_t total = 0;
    for (std::size_t i0 = 0; i0 < mp; i0 += 8) {
        VD di[NV];
        VI acc[NV];
        for (std::size_t q = 0; q < NV; ++q) {
            std::memcpy(&di[q], pd + i0 + q * W, sizeof(VD));
            acc[q] = VI{};
        }
        for (std::size_t j = 0; j < m; ++j) {
            const VD dj = VD{} + pd[j];
            for (std::size_t q = 0; q < NV; ++q) acc[q] -= (VI)(dj < di[q]);
        }
        std::int64_t lt[8];
        std::memcpy(lt, acc, sizeof(lt));
        const std::size_t le = std::min<std::size_t>(8, m - i0);
        for (std::size_t l = 0; l < le; ++l) {
            const std::size_t r = static_cast<std::size_t>(lt[l]);
            total += r;
            sel[r] = static_cast<std::uint32_t>(i0 + l);
        }
    }
    return total == m * (m - 1) / 2;
}

typedef double v2d __attribute__((vector_size(16)));
typedef std::int64_t v2i __attribute__((vector_size(16)));
bool rank_select_base(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v2d, v2i>(pd, m, sel);
}
#if defined(OVERSEG_KNN_X86)
typedef double v4d __attribute__((vector_size(32)));
typedef std::int64_t v4i __attribute__((vector_size(32)));
typedef double v8d __attribute__((vector_size(64)));
typedef std::int64_t v8i __attribute__((vector_size(64)));
__attribute__((target("avx2"))) bool rank_select_avx2(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v4d, v4i>(pd, m, sel);
}
__attribute__((target("avx512f"))) bool rank_select_avx512(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v8d, v8i>(pd, m, sel);
}
#endif
RankFn pick_rank_select() {
#if defined(OVERSEG_KNN_X86)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return rank_select_avx512;
    if (__builtin_cpu_supports("avx2")) return rank_select_avx2;
#endif
    return rank_select_base;
}
#endif

// Compaction of the candidates within bound: pass[0, m) = the j < nc with d[j] <= bound
// (in order), pd[0, m) = their d[j]; returns m. d[nc, nc + 4) must be NaN; pass and pd
// need room for nc + 4 entries.
using CompactFn = std::size_t (*)(const double*, std::size_t, double, std::uint32_t*, double*);

std::size_t compact_base(const double* d, std::size_t nc, double bound, std::uint32_t* pass, double* pd) {
    std::size_t m = 0;
    for (std::size_t j = 0; j < nc; ++j) {
        pass[m] = static_cast<std::uint32_t>(j);
        pd[m] = d[j];
        m += static_cast<std::size_t>(d[j] <= bound);
    }
    return m;
}

#if defined(OVERSEG_KNN_X86)
// For each 4-bit mask, the set lanes first: as pairs of float lanes (a double each) and as
// lane numbers.
struct CompactLut {
    alignas(32) std::int32_t perm[16][8];
    alignas(16) std::int32_t lane[16][4];
    CompactLut() {
        for (int mk = 0; mk < 16; ++mk) {
            int c = 0;
            for (int l = 0; l < 4; ++l)
                if (mk >> l & 1) {
                    perm[mk][2 * c] = 2 * l;
                    perm[mk][2 * c + 1] = 2 * l + 1;
                    lane[mk][c++] = l;
                }
            for (; c < 4; ++c) {
                perm[mk][2 * c] = perm[mk][2 * c + 1] = 0;
                lane[mk][c] = 0;
            }
        }
    }
};
const CompactLut kCompactLut;

__attribute__((target("avx2"))) std::size_t compact_avx2(const double* d, std::size_t nc, double bound,
                                                         std::uint32_t* pass, double* pd) {
    const __m256d bv = _mm256_set1_pd(bound);
    std::size_t m = 0;
    for (std::size_t j = 0; j < nc; j += 4) {
        const __m256d v = _mm256_loadu_pd(d + j);
        const int mk = _mm256_movemask_pd(_mm256_cmp_pd(v, bv, _CMP_LE_OQ));
        const __m256i perm = _mm256_load_si256(reinterpret_cast<const __m256i*>(kCompactLut.perm[mk]));
        _mm256_storeu_pd(pd + m, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), perm)));
        const __m128i lane = _mm_load_si128(reinterpret_cast<const __m128i*>(kCompactLut.lane[mk]));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(pass + m),
                         _mm_add_epi32(lane, _mm_set1_epi32(static_cast<int>(j))));
        m += static_cast<std::size_t>(__builtin_popcount(static_cast<unsigned>(mk)));
    }
    return m;
}
#endif

CompactFn pick_compact() {
#if defined(OVERSEG_KNN_X86)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx2")) return compact_avx2;
#endif
    return compact_base;
}

#if !(defined(__GNUC__) && !defined(__clang__))
// Without vector types: always the insertion under (d^2, id).
bool rank_select_none(const double*, std::size_t, std::uint32_t*) { return false; }
RankFn pick_rank_select() { return rank_select_none; }
#endif

template <class T>
inline void scan_points(const Grid<T>& g, std::uint32_t b, std::uint32_t e, const double q[3], std::uint32_t self,
                        Cand* buf, std::size_t k) {
    for (std::uint32_t i = b; i < e; ++i) {
        const double dx = q[0] - static_cast<double>(g.px[i]);
        const double dy = q[1] - static_cast<double>(g.py[i]);
        const double dz = q[2] - static_cast<double>(g.pz[i]);
        const double d2 = dx * dx + dy * dy + dz * dz;
        const std::uint32_t id = g.ids[i];
        if (better(d2, id, buf[k - 1]) && id != self) insert_cand(buf, k, d2, id, i);
    }
}

// Cells at Chebyshev distance exactly r from c.
template <class T>
inline void scan_shell(const Grid<T>& g, const std::int64_t c[3], std::int64_t r, const double q[3],
                       std::uint32_t self, Cand* buf, std::size_t k) {
    std::uint32_t pb, pe;
    for (std::int64_t dx = -r; dx <= r; ++dx)
        for (std::int64_t dy = -r; dy <= r; ++dy) {
            if (dx == -r || dx == r || dy == -r || dy == r) {
                if (g.range(c[0] + dx, c[1] + dy, c[2] - r, c[2] + r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
            } else {
                if (g.range(c[0] + dx, c[1] + dy, c[2] - r, c[2] - r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
                if (g.range(c[0] + dx, c[1] + dy, c[2] + r, c[2] + r, pb, pe)) scan_points(g, pb, pe, q, self, buf, k);
            }
        }
}

constexpr std::int64_t kMaxRing = 16;
constexpr std::size_t kRankMax = 64;  // rank selection for at most this many passing candidates

// Fused geometric features: row i from its final neighbour list (buf, k entries sorted by
// (d2, id), kNoId at the end), offsets in double from p_i in table order as in
// geometric_features. Grid rows read the coordinates in cell order (the candidates just
// scanned, in cache) when the stored coordinates are the input's (no origin); else xyz.
template <class T>
struct FeatureSink {
    GeometricFeatures* f = nullptr;
    const T* xyz = nullptr;  // set: gather from the input by id
    std::size_t k = 0;
    void row(std::uint32_t self, const Cand* buf, double* d) const {
        const double px = static_cast<double>(xyz[std::size_t(self) * 3 + 0]);
        const double py = static_cast<double>(xyz[std::size_t(self) * 3 + 1]);
        const double pz = static_cast<double>(xyz[std::size_t(self) * 3 + 2]);
        std::size_t m = 1;
        d[0] = d[1] = d[2] = 0.0;
        for (std::size_t j = 0; j < k && buf[j].id != kNoId; ++j, ++m) {
            const std::size_t q = buf[j].id;
            d[m * 3 + 0] = static_cast<double>(xyz[q * 3 + 0]) - px;
            d[m * 3 + 1] = static_cast<double>(xyz[q * 3 + 1]) - py;
            d[m * 3 + 2] = static_cast<double>(xyz[q * 3 + 2]) - pz;
        }
        features_from_offsets(d, m, *f, self);
    }
    void row_grid(const Grid<T>& g, std::uint32_t s, std::uint32_t self, const Cand* buf, double* d) const {
        const double px = static_cast<double>(g.px[s]);
        const double py = static_cast<double>(g.py[s]);
        const double pz = static_cast<double>(g.pz[s]);
        std::size_t m = 1;
        d[0] = d[1] = d[2] = 0.0;
        for (std::size_t j = 0; j < k && buf[j].id != kNoId; ++j, ++m) {
            const std::uint32_t q = buf[j].pos;
            d[m * 3 + 0] = static_cast<double>(g.px[q]) - px;
            d[m * 3 + 1] = static_cast<double>(g.py[q]) - py;
            d[m * 3 + 2] = static_cast<double>(g.pz[q]) - pz;
        }
        features_from_offsets(d, m, *f, self);
    }
};

// Self kNN on the grid: queries cell by cell, the candidates of the 3x3x3 block around a
// cell gathered once for all its points; a query is final when its k-th candidate is
// strictly nearer than anything outside the searched block (else the block grows, up to
// kMaxRing rings; queries still open are returned for the kd-tree).
template <class T>
std::vector<std::uint32_t> grid_knn(const Grid<T>& g, std::size_t k, double r2, const RowWriter& out, int threads,
                                    const FeatureSink<T>* feat) {
    const std::size_t cells = g.cell_key.size();
    const int workers = resolve_threads(threads);
    const std::size_t chunks = std::min<std::size_t>(cells, static_cast<std::size_t>(workers) * 64);
    std::vector<std::vector<std::uint32_t>> open(chunks);
    const std::uint64_t d1 = static_cast<std::uint64_t>(g.dim[1]), d2 = static_cast<std::uint64_t>(g.dim[2]);
    const RankFn rank_select = pick_rank_select();
    const CompactFn compact = pick_compact();
    parallel_chunks(cells, chunks, workers, [&](std::size_t cb, std::size_t ce, std::size_t chunk) {
        std::vector<Cand> buf(k);
        std::vector<double> gx, gy, gz, dd, pd_buf;
        std::vector<std::uint32_t> gid, gpos, pass_buf, sel(kRankMax);
        std::vector<double> off(feat ? 3 * (k + 1) : 0);
        double guess = std::numeric_limits<double>::infinity(), guess_hi = guess;
        constexpr double kGuessLo = 1.5;
        for (std::size_t ci = cb; ci < ce; ++ci) {
            const std::uint64_t key = g.cell_key[ci];
            const std::int64_t c[3] = {static_cast<std::int64_t>(key / d2 / d1),
                                       static_cast<std::int64_t>((key / d2) % d1),
                                       static_cast<std::int64_t>(key % d2)};
            std::uint32_t pb, pe, rb[9], re[9];
            std::size_t nr = 0, nc = 0, self_base = 0;
            for (std::int64_t dx = -1; dx <= 1; ++dx)
                for (std::int64_t dy = -1; dy <= 1; ++dy)
                    if (g.range(c[0] + dx, c[1] + dy, c[2] - 1, c[2] + 1, pb, pe)) {
                        if (dx == 0 && dy == 0) self_base = nc - pb;  // this cell's column
                        rb[nr] = pb;
                        re[nr++] = pe;
                        nc += pe - pb;
                    }
            gx.resize(nc);
            gy.resize(nc);
            gz.resize(nc);
            gid.resize(nc);
            gpos.resize(nc);
            for (std::size_t t = 0, o = 0; t < nr; ++t)
                for (std::uint32_t i = rb[t]; i < re[t]; ++i, ++o) {
                    gx[o] = static_cast<double>(g.px[i]);
                    gy[o] = static_cast<double>(g.py[i]);
                    gz[o] = static_cast<double>(g.pz[i]);
                    gid[o] = g.ids[i];
                    gpos[o] = i;
                }
            dd.resize(nc + 4);
            for (std::size_t t = nc; t < nc + 4; ++t) dd[t] = std::numeric_limits<double>::quiet_NaN();
            pass_buf.resize(nc + 8);
            pd_buf.resize(nc + 8);
            std::uint32_t* pass = pass_buf.data();
            double* pd = pd_buf.data();
            const double* x = gx.data();
            const double* y = gy.data();
            const double* z = gz.data();
            double* d = dd.data();
            for (std::uint32_t s = g.cell_begin[ci]; s < g.cell_begin[ci + 1]; ++s) {
                const double q[3] = {static_cast<double>(g.px[s]), static_cast<double>(g.py[s]),
                                     static_cast<double>(g.pz[s])};
                const std::uint32_t self = g.ids[s];
                block_d2(x, y, z, nc, q[0], q[1], q[2], d);
                d[self_base + s] = std::numeric_limits<double>::quiet_NaN();  // never within a bound
                // Select under a guessed bound (1.5x the previous query's k-th d^2): when k
                // candidates pass it they include the top k; otherwise (counted before any
                // insertion) select again under 3x, then unbounded.
                double bound = std::min(r2, guess);
                for (;;) {
                    const std::size_t m = compact(d, nc, bound, pass, pd);
                    if (m < k && bound < r2) {
                        bound = bound < guess_hi ? std::min(r2, guess_hi) : r2;
                        continue;
                    }
                    // Distinct d^2 (the usual case): the order (d^2, id) is the order of d^2,
                    // taken from the ranks; else insertion under (d^2, id).
                    bool ranked = false;
                    if (m <= kRankMax) {
                        for (std::size_t t = m; t < ((m + 7) & ~std::size_t(7)); ++t)
                            pd[t] = std::numeric_limits<double>::infinity();
                        ranked = rank_select(pd, m, sel.data());
                    }
                    if (ranked) {
                        const std::size_t top = std::min(m, k);
                        for (std::size_t t = 0; t < top; ++t) {
                            const std::uint32_t j = pass[sel[t]];
                            buf[t] = Cand{d[j], gid[j], gpos[j]};
                        }
                        for (std::size_t t = top; t < k; ++t) buf[t] = Cand{bound, kNoId};
                        break;
                    }
                    for (std::size_t j = 0; j < k; ++j) buf[j] = Cand{bound, kNoId};
                    for (std::size_t t = 0; t < m; ++t) {
                        const std::uint32_t j = pass[t];
                        if (better(d[j], gid[j], buf[k - 1])) insert_cand(buf.data(), k, d[j], gid[j], gpos[j]);
                    }
                    break;
                }
                if (buf[k - 1].id != kNoId) {
                    guess = kGuessLo * buf[k - 1].d2;
                    guess_hi = 3.0 * buf[k - 1].d2;
                }
                bool done = false;
                for (std::int64_t r = 1;; ++r) {
                    const double cov = g.coverage(q, c, r);
                    if (cov > 0 && buf[k - 1].d2 < cov * cov) {
                        done = true;
                        break;
                    }
                    if (r == kMaxRing) break;
                    scan_shell(g, c, r + 1, q, self, buf.data(), k);
                }
                if (done) {
                    out(self, buf.data());
                    if (feat) {
                        if (feat->xyz)
                            feat->row(self, buf.data(), off.data());
                        else
                            feat->row_grid(g, s, self, buf.data(), off.data());
                    }
                } else
                    open[chunk].push_back(self);
            }
        }
    });
    std::vector<std::uint32_t> all;
    for (auto& v : open) all.insert(all.end(), v.begin(), v.end());
    return all;
}

}  // namespace

namespace {

// knn, plus the geometric features of every row when features is set.
template <class T>
KnnResult knn_run(const T* xyz, std::size_t n, std::size_t k, double max_radius, const double* origin, int threads,
                  const KnnOptions& opt, GeometricFeatures* features) {
    check_args(n, k, max_radius);
    require(opt.algorithm >= 0 && opt.algorithm <= 2, "algorithm must be 0 (auto), 1 (kd-tree) or 2 (grid)");
    KnnResult r;
    const RowWriter out = make_result(r, n, k, opt);
    FeatureSink<T> sink;
    const FeatureSink<T>* feat = nullptr;
    if (features) {
        init_features(*features, n);
        sink.f = features;
        sink.k = k;
        sink.xyz = origin ? xyz : nullptr;
        feat = &sink;
    }
    if (n < 2) {  // a lone point: no neighbours, the no-extent defaults
        if (features && n == 1) features->normals[2] = 1.0f;
        return r;
    }
    const double r2 = radius_sq(max_radius);
    const int workers = resolve_threads(threads);
    std::vector<std::uint32_t> open;
    const bool use_grid = opt.algorithm == 2 || (opt.algorithm == 0 && n >= 64);
    if (use_grid) {
        const double target = opt.cell_target > 0 ? opt.cell_target : std::max(4.0, 0.5 * static_cast<double>(k));
        const Grid<T> g = build_grid(xyz, n, origin, target, threads);
        open = grid_knn(g, k, r2, out, threads, feat);
        if (open.empty()) return r;
    }
    const Tree<T> t = build_tree(xyz, n, origin, threads);
    if (use_grid) {  // the queries the grid left open, from the root
        parallel_chunks(open.size(), static_cast<std::size_t>(workers) * 16, workers,
                        [&](std::size_t b, std::size_t e, std::size_t) {
                            std::vector<Cand> buf(k);
                            std::vector<double> off(3 * (k + 1));
                            FeatureSink<T> fs = sink;
                            fs.xyz = xyz;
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
        return r;
    }
    const std::size_t nl = t.leaves.size();
    parallel_chunks(nl, static_cast<std::size_t>(workers) * 16, workers,
                    [&](std::size_t lb, std::size_t le, std::size_t) {
                        std::vector<Cand> buf(k);
                        std::vector<double> off(3 * (k + 1));
                        FeatureSink<T> fs = sink;
                        fs.xyz = xyz;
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
    return r;
}

}  // namespace

template <class T>
KnnResult knn(const T* xyz, std::size_t n, std::size_t k, double max_radius, const double* origin, int threads,
              const KnnOptions& opt) {
    return knn_run(xyz, n, k, max_radius, origin, threads, opt, nullptr);
}

template <class T>
KnnResult knn_query(const T* ref, std::size_t n_ref, const T* query, std::size_t n_query, std::size_t k,
                    double max_radius, const double* origin, int threads, const KnnOptions& opt) {
    check_args(n_ref, k, max_radius);
    KnnResult r;
    const RowWriter out = make_result(r, n_query, k, opt);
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

namespace {

inline void cas(std::uint32_t& a, std::uint32_t& b) {
    const std::uint32_t lo = std::min(a, b), hi = std::max(a, b);
    a = lo;
    b = hi;
}

// Sorts v[0, 8) (branch-free network of 19 compare-exchanges).
inline void sort8(std::uint32_t* v) {
    cas(v[0], v[2]), cas(v[1], v[3]), cas(v[4], v[6]), cas(v[5], v[7]);
    cas(v[0], v[4]), cas(v[1], v[5]), cas(v[2], v[6]), cas(v[3], v[7]);
    cas(v[0], v[1]), cas(v[2], v[3]), cas(v[4], v[5]), cas(v[6], v[7]);
    cas(v[2], v[4]), cas(v[3], v[5]);
    cas(v[1], v[4]), cas(v[3], v[6]);
    cas(v[1], v[2]), cas(v[3], v[4]), cas(v[5], v[6]);
}

// Pass 1 of knn_edges over rows [b, e): returns the number of entries v > i of the rows
// (repeats included) and appends the pairs (u, i) of entries u < i whose row u does not
// list i. K: the row length when fixed at compile time (0: k).
template <std::size_t K, class I>
std::size_t edges_scan(const I* tab, std::size_t n, std::size_t k, std::size_t st, std::size_t b, std::size_t e,
                       std::vector<std::uint32_t>& rev) {
    const std::size_t kk = K ? K : k;
    std::vector<std::uint32_t> low_buf(kk);
    std::uint32_t* low = low_buf.data();
    std::size_t own_n = 0;
    for (std::size_t i = b; i < e; ++i) {
        const I* row = tab + i * st;
        const I self = static_cast<I>(i);
        bool bad = false;
        for (std::size_t j = 0; j < kk; ++j) {
            own_n += row[j] > self;
            bad |= row[j] >= static_cast<I>(n);
        }
        if (bad) throw std::invalid_argument("neighbour index out of range");
        // The entries 0 <= v < i (a coin flip each) compacted first without branches, then
        // searched; only the rare unlisted pairs branch.
        std::size_t nl = 0;
        for (std::size_t j = 0; j < kk; ++j) {
            const I v = row[j];
            low[nl] = static_cast<std::uint32_t>(v);
            nl += static_cast<std::size_t>((v >= 0) & (v < self));
        }
        for (std::size_t t = 0; t < nl; ++t) {
            const I* urow = tab + static_cast<std::size_t>(low[t]) * st;
            I hit = 0;
            for (std::size_t x = 0; x < kk; ++x) hit |= static_cast<I>(urow[x] == self);
            if (hit) continue;
            rev.push_back(low[t]);
            rev.push_back(static_cast<std::uint32_t>(i));
        }
    }
    return own_n;
}

// Pass 2 over rows [b, e): writes the sorted unique partners of every node (its entries
// v > i merged with its pairs rkey/rval[r, re), sorted by partner) from o; returns the end.
template <std::size_t K, class I>
index_t* edges_write(const I* tab, std::size_t k, std::size_t st, std::size_t b, std::size_t e,
                     const std::uint64_t* rkey, const std::uint32_t* rval, std::size_t r, std::size_t re, index_t* o) {
    const std::size_t kk = K ? K : k;
    std::vector<std::uint32_t> own_buf(std::max<std::size_t>(kk, 8));
    std::uint32_t* own = own_buf.data();
    for (std::size_t i = b; i < e; ++i) {
        const I* row = tab + i * st;
        const I self = static_cast<I>(i);
        std::size_t m = 0;
        for (std::size_t j = 0; j < kk; ++j) {  // branch-free compaction of the entries v > i
            own[m] = static_cast<std::uint32_t>(row[j]);
            m += row[j] > self;
        }
        if (kk <= 8) {
            for (std::size_t x = m; x < 8; ++x) own[x] = kNoId;
            sort8(own);
        } else if (m > 16) {
            std::sort(own, own + m);
        } else {
            for (std::size_t x = 1; x < m; ++x) {
                const std::uint32_t v = own[x];
                std::size_t y = x;
                for (; y > 0 && own[y - 1] > v; --y) own[y] = own[y - 1];
                own[y] = v;
            }
        }
        const index_t a = static_cast<index_t>(i);
        std::uint32_t last = kNoId;
        if (r == re || rkey[r] != i) {  // no pairs: the sorted entries, repeats skipped
            for (std::size_t x = 0; x < m; ++x) {
                const std::uint32_t v = own[x];
                o[0] = a;
                o[1] = static_cast<index_t>(v);
                o += 2 * static_cast<std::size_t>(v != last);
                last = v;
            }
            continue;
        }
        std::size_t x = 0;
        while (x < m || (r < re && rkey[r] == i)) {
            std::uint32_t v;
            if (x < m && (!(r < re && rkey[r] == i) || own[x] < rval[r]))
                v = own[x++];
            else
                v = rval[r++];
            if (v == last) continue;
            last = v;
            *o++ = a;
            *o++ = static_cast<index_t>(v);
        }
    }
    return o;
}

}  // namespace

template <class I>
std::vector<index_t> knn_edges(const I* indices, std::size_t n, std::size_t k, int threads, std::size_t stride) {
    std::vector<index_t> out;
    if (n == 0 || k == 0) return out;
    if (stride == 0) stride = k;
    require(stride >= k, "knn_edges: row stride smaller than k");
    require(n < static_cast<std::size_t>(kNoId), "knn_edges supports at most 2^32 - 2 nodes");
    const int workers = resolve_threads(threads);
    const std::size_t chunks = fixed_chunks(n, 16384, 1024);
    // The partners b > a of node a are (1) the entries b > a of row a and (2) the rows b > a
    // that list a while row a does not list b. Part (1) needs no search; part (2) is found
    // from row b (entry a < b, row a searched for b) and kept as pairs (a, b), produced in
    // increasing b per chunk and stably sorted by a, so every node's part (2) is sorted.
    // The parts are disjoint; part (1) is sorted per row and both are merged in place.
    std::vector<std::vector<std::uint32_t>> rev_part(chunks);  // (a, b) pairs, interleaved
    std::vector<std::size_t> own_total(chunks + 1, 0);
    parallel_chunks(n, chunks, workers, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::vector<std::uint32_t>& rev = rev_part[c];
        if (k == 8)
            own_total[c + 1] = edges_scan<8>(indices, n, k, stride, b, e, rev);
        else if (k == 16)
            own_total[c + 1] = edges_scan<16>(indices, n, k, stride, b, e, rev);
        else
            own_total[c + 1] = edges_scan<0>(indices, n, k, stride, b, e, rev);
    });
    // Part (2) of all nodes: stable sort by a of the pairs in chunk (= b) order, repeats
    // (a row listing a node twice) dropped.
    std::size_t nrev = 0;
    for (const auto& v : rev_part) nrev += v.size() / 2;
    std::vector<std::uint64_t> rkey(nrev);
    std::vector<std::uint32_t> rval(nrev);
    {
        std::size_t o = 0;
        for (auto& v : rev_part) {
            for (std::size_t x = 0; x < v.size(); x += 2, ++o) {
                rkey[o] = v[x];
                rval[o] = v[x + 1];
            }
            std::vector<std::uint32_t>().swap(v);
        }
    }
    radix_sort_pairs(rkey, rval, bit_width_u64(n), threads);
    {
        std::size_t u = 0;
        for (std::size_t x = 0; x < nrev; ++x)
            if (u == 0 || rkey[x] != rkey[u - 1] || rval[x] != rval[u - 1]) {
                rkey[u] = rkey[x];
                rval[u] = rval[x];
                ++u;
            }
        nrev = u;
    }
    // Room per chunk: its part (1) entries (repeats included) plus its nodes' part (2).
    std::vector<std::size_t> rev_begin(chunks + 1), offset(chunks + 1, 0), written(chunks, 0);
    for (std::size_t c = 0; c <= chunks; ++c)
        rev_begin[c] = static_cast<std::size_t>(
            std::lower_bound(rkey.begin(), rkey.begin() + static_cast<std::ptrdiff_t>(nrev),
                             static_cast<std::uint64_t>(n * c / chunks)) - rkey.begin());
    for (std::size_t c = 0; c < chunks; ++c)
        offset[c + 1] = offset[c] + own_total[c + 1] + (rev_begin[c + 1] - rev_begin[c]);
    resize_big(out, offset[chunks] * 2);
    parallel_chunks(n, chunks, workers, [&](std::size_t b, std::size_t e, std::size_t c) {
        index_t* o = out.data() + offset[c] * 2;
        index_t* end;
        if (k == 8)
            end = edges_write<8>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        else if (k == 16)
            end = edges_write<16>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        else
            end = edges_write<0>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        written[c] = static_cast<std::size_t>(end - o) / 2;
    });
    // Rows with repeated entries leave gaps: close them (in order).
    std::size_t total = 0;
    for (std::size_t c = 0; c < chunks; ++c) {
        if (total != offset[c] && written[c])
            std::memmove(out.data() + total * 2, out.data() + offset[c] * 2, written[c] * 2 * sizeof(index_t));
        total += written[c];
    }
    out.resize(total * 2);
    return out;
}

template std::vector<index_t> knn_edges<index_t>(const index_t*, std::size_t, std::size_t, int, std::size_t);
template std::vector<index_t> knn_edges<std::int32_t>(const std::int32_t*, std::size_t, std::size_t, int,
                                                      std::size_t);

template <class T>
KnnGraph knn_graph(const T* xyz, std::size_t n, std::size_t k, std::size_t k_graph, double max_radius,
                   const double* origin, int threads, const KnnOptions& opt) {
    require(k_graph <= k, "k_graph must be <= k");
    KnnGraph g;
    g.knn = knn_run(xyz, n, k, max_radius, origin, threads, opt, opt.features ? &g.features : nullptr);
    if (k_graph == 0) return g;
    if (opt.int32)
        g.edges = knn_edges(g.knn.indices32.data(), n, k_graph, threads, k);
    else
        g.edges = knn_edges(g.knn.indices.data(), n, k_graph, threads, k);
    return g;
}

template KnnGraph knn_graph<float>(const float*, std::size_t, std::size_t, std::size_t, double, const double*, int,
                                   const KnnOptions&);
template KnnGraph knn_graph<double>(const double*, std::size_t, std::size_t, std::size_t, double, const double*,
                                    int, const KnnOptions&);

template KnnResult knn<float>(const float*, std::size_t, std::size_t, double, const double*, int,
                              const KnnOptions&);
template KnnResult knn<double>(const double*, std::size_t, std::size_t, double, const double*, int,
                               const KnnOptions&);
template KnnResult knn_query<float>(const float*, std::size_t, const float*, std::size_t, std::size_t, double,
                                    const double*, int, const KnnOptions&);
template KnnResult knn_query<double>(const double*, std::size_t, const double*, std::size_t, std::size_t, double,
                                     const double*, int, const KnnOptions&);

}  // namespace overseg
