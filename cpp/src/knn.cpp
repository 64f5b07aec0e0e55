// Self kNN and the fused kNN graph: picks the grid (knn_grid.hpp) or the kd-tree
// (kdtree.hpp), finishes the grid's open queries on the tree, computes the row features on
// the fly when asked (knn_features.hpp) and symmetrises the table (knn_edges.hpp).
#include "overseg/neighbors.hpp"

#include <algorithm>

#include "overseg/kdtree.hpp"
#include "overseg/knn_features.hpp"
#include "overseg/knn_grid.hpp"
#include "overseg/knn_rows.hpp"

namespace overseg {

namespace {

using namespace knn_detail;

// knn, plus the geometric features of every row when features is set.
template <class T>
KnnResult knn_run(const T* xyz, std::size_t n, std::size_t k, double max_radius, const double* origin, int threads,
                  const KnnOptions& opt, GeometricFeatures* features) {
    check_args(n, k, max_radius);
    require(opt.algorithm >= 0 && opt.algorithm <= 2, "algorithm must be 0 (auto), 1 (kd-tree) or 2 (grid)");
    KnnResult r;
    const RowWriter out = make_result(r, n, k, opt, threads);
    FeatureSink<T> sink;
    const FeatureSink<T>* feat = nullptr;
    if (features) {
        init_features(*features, n, threads);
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
    const bool use_grid = opt.algorithm == 2 || (opt.algorithm == 0 && n >= 64);
    if (!use_grid) {
        kdtree_self_knn(xyz, n, origin, k, r2, out, threads, feat);
        return r;
    }
    const double target = opt.cell_target > 0 ? opt.cell_target : std::max(4.0, 0.5 * static_cast<double>(k));
    const std::vector<std::uint32_t> open = grid_self_knn(xyz, n, origin, target, k, r2, out, threads, feat);
    if (!open.empty()) kdtree_finish_open(xyz, n, origin, open, k, r2, out, threads, feat);  // from the root
    return r;
}

}  // namespace

template <class T>
KnnResult knn(const T* xyz, std::size_t n, std::size_t k, double max_radius, const double* origin, int threads,
              const KnnOptions& opt) {
    return knn_run(xyz, n, k, max_radius, origin, threads, opt, nullptr);
}

template <class T>
KnnGraph knn_graph(const T* xyz, std::size_t n, std::size_t k, std::size_t k_graph, double max_radius,
                   const double* origin, int threads, const KnnOptions& opt) {
    require(k_graph <= k, "k_graph must be <= k");
    KnnGraph g;
    g.knn = knn_run(xyz, n, k, max_radius, origin, threads, opt, opt.features ? &g.features : nullptr);
    if (k_graph == 0) return g;
    if (opt.int32 && opt.edges32)
        g.edges32 = knn_edges32(g.knn.indices32.data(), n, k_graph, threads, k);
    else if (opt.int32)
        g.edges = knn_edges(g.knn.indices32.data(), n, k_graph, threads, k);
    else if (opt.edges32)
        g.edges32 = knn_edges32(g.knn.indices.data(), n, k_graph, threads, k);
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

}  // namespace overseg
