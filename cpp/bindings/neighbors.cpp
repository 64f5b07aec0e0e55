// Bindings of the kNN kernels (overseg/neighbors.hpp).
#include "arrays.hpp"

#include "overseg/features.hpp"
#include "overseg/neighbors.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

// (indices int64 or int32, distances float32 or None)
nb::tuple knn_out(overseg::KnnResult&& r, std::size_t n, std::size_t k, const overseg::KnnOptions& opt) {
    nb::object idx = opt.int32 ? nb::cast(to_numpy(std::move(r.indices32), {n, k}))
                               : nb::cast(to_numpy(std::move(r.indices), {n, k}));
    nb::object dist = opt.distances ? nb::cast(to_numpy(std::move(r.distances), {n, k})) : nb::none();
    return nb::make_tuple(idx, dist);
}

overseg::KnnOptions knn_options(bool distances, bool int32, int algorithm, double cell_target) {
    overseg::KnnOptions opt;
    opt.distances = distances;
    opt.int32 = int32;
    opt.algorithm = algorithm;
    opt.cell_target = cell_target;
    return opt;
}

template <class T>
nb::tuple knn_impl(In2<T> xyz, std::size_t k, double max_radius, nb::object origin_obj, int threads, bool distances,
                   bool int32, int algorithm, double cell_target) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    double origin[3];
    const double* o = read_origin(origin_obj, origin) ? origin : nullptr;
    const std::size_t n = xyz.shape(0);
    const overseg::KnnOptions opt = knn_options(distances, int32, algorithm, cell_target);
    overseg::KnnResult r;
    {
        nb::gil_scoped_release release;
        r = overseg::knn<T>(xyz.data(), n, k, max_radius, o, threads, opt);
    }
    return knn_out(std::move(r), n, k, opt);
}

template <class T>
nb::tuple knn_query_impl(In2<T> ref, In2<T> query, std::size_t k, double max_radius, nb::object origin_obj,
                         int threads, bool distances, bool int32) {
    if (ref.shape(1) != 3 || query.shape(1) != 3) throw std::invalid_argument("points must have shape (N, 3)");
    double origin[3];
    const double* o = read_origin(origin_obj, origin) ? origin : nullptr;
    const std::size_t nq = query.shape(0);
    const overseg::KnnOptions opt = knn_options(distances, int32, 0, 0.0);
    overseg::KnnResult r;
    {
        nb::gil_scoped_release release;
        r = overseg::knn_query<T>(ref.data(), ref.shape(0), query.data(), nq, k, max_radius, o, threads, opt);
    }
    return knn_out(std::move(r), nq, k, opt);
}

template <class T>
nb::tuple knn_graph_impl(In2<T> xyz, std::size_t k, std::size_t k_graph, double max_radius, nb::object origin_obj,
                         int threads, bool int32, bool features, bool edges32) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    double origin[3];
    const double* o = read_origin(origin_obj, origin) ? origin : nullptr;
    const std::size_t n = xyz.shape(0);
    overseg::KnnOptions opt = knn_options(false, int32, 0, 0.0);
    opt.features = features;
    opt.edges32 = edges32;
    overseg::KnnGraph g;
    {
        nb::gil_scoped_release release;
        g = overseg::knn_graph<T>(xyz.data(), n, k, k_graph, max_radius, o, threads, opt);
    }
    nb::object idx = knn_out(std::move(g.knn), n, k, opt)[0];
    const std::size_t m = (edges32 ? g.edges32.size() : g.edges.size()) / 2;
    nb::object edges = edges32 ? nb::cast(to_numpy(std::move(g.edges32), {m, 2}))
                               : nb::cast(to_numpy(std::move(g.edges), {m, 2}));
    if (!features) return nb::make_tuple(idx, edges);
    overseg::GeometricFeatures& f = g.features;
    return nb::make_tuple(idx, edges, to_numpy(std::move(f.linearity), {n}), to_numpy(std::move(f.planarity), {n}),
                          to_numpy(std::move(f.scattering), {n}), to_numpy(std::move(f.verticality), {n}),
                          to_numpy(std::move(f.normals), {n, 3}), to_numpy(std::move(f.eigenvalues), {n, 3}));
}

template <class I>
Out<index_t> knn_edges_impl(In2<I> indices, int threads) {
    const std::size_t n = indices.shape(0), k = indices.shape(1);
    overseg::RawVector<index_t> e;
    {
        nb::gil_scoped_release release;
        e = overseg::knn_edges<I>(indices.data(), n, k, threads);
    }
    const std::size_t m = e.size() / 2;
    return to_numpy(std::move(e), {m, 2});
}

}  // namespace

void bind_neighbors(nb::module_& m) {
    const char* const knn_doc =
        "Exact k nearest neighbours of every point among the others (ties: smaller index): (indices (n, k) int64, "
        "or int32 with int32=True, -1 padded; distances (n, k) float32, +inf padded, or None). algorithm: 0 auto, "
        "1 kd-tree, 2 grid.";
    const char* const knn_query_doc =
        "Exact k nearest reference points of every query point: (indices (q, k) int64 or int32, -1 padded; "
        "distances (q, k) float32 or None).";
    const char* const knn_graph_doc =
        "One knn pass and the symmetric edges of its first k_graph columns: (indices (n, k), edges (E, 2) int64, "
        "or int32 with edges32=True); "
        "with features=True also linearity, planarity, scattering, verticality (n,), normals (n, 3) and "
        "eigenvalues (n, 3), float32.";
    const char* const knn_edges_doc =
        "Unique undirected edges (E, 2) int64 (i < j, lexicographic order) of an (n, k) neighbour table; entries < "
        "0 or equal to the row are ignored.";
    m.def("knn_f32", &knn_impl<float>, "xyz"_a.noconvert(), "k"_a, "max_radius"_a, "origin"_a.none(), "threads"_a,
          "distances"_a = true, "int32"_a = false, "algorithm"_a = 0, "cell_target"_a = 0.0, knn_doc);
    m.def("knn_f64", &knn_impl<double>, "xyz"_a.noconvert(), "k"_a, "max_radius"_a, "origin"_a.none(),
          "threads"_a, "distances"_a = true, "int32"_a = false, "algorithm"_a = 0, "cell_target"_a = 0.0, knn_doc);
    m.def("knn_query_f32", &knn_query_impl<float>, "ref"_a.noconvert(), "query"_a.noconvert(), "k"_a,
          "max_radius"_a, "origin"_a.none(), "threads"_a, "distances"_a = true, "int32"_a = false, knn_query_doc);
    m.def("knn_query_f64", &knn_query_impl<double>, "ref"_a.noconvert(), "query"_a.noconvert(), "k"_a,
          "max_radius"_a, "origin"_a.none(), "threads"_a, "distances"_a = true, "int32"_a = false, knn_query_doc);
    m.def("knn_graph_f32", &knn_graph_impl<float>, "xyz"_a.noconvert(), "k"_a, "k_graph"_a, "max_radius"_a,
          "origin"_a.none(), "threads"_a, "int32"_a, "features"_a = false, "edges32"_a = false, knn_graph_doc);
    m.def("knn_graph_f64", &knn_graph_impl<double>, "xyz"_a.noconvert(), "k"_a, "k_graph"_a, "max_radius"_a,
          "origin"_a.none(), "threads"_a, "int32"_a, "features"_a = false, "edges32"_a = false, knn_graph_doc);
    m.def("knn_edges", &knn_edges_impl<index_t>, "indices"_a.noconvert(), "threads"_a, knn_edges_doc);
    m.def("knn_edges_i32", &knn_edges_impl<std::int32_t>, "indices"_a.noconvert(), "threads"_a, knn_edges_doc);
}

}  // namespace overseg_bindings
