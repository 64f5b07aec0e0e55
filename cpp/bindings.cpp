// The only file that knows about Python. Each binding takes C-contiguous CPU arrays
// without conversion (ops.py converts and validates), releases the GIL for the whole
// kernel, and hands result vectors to numpy without a copy.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <cstdint>
#include <utility>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/voxel.hpp"
// [headers] one include per kernel family, added with its section below.
#include "overseg/features.hpp"
#include "overseg/metrics.hpp"
#include "overseg/neighbors.hpp"
#include "overseg/bev.hpp"
#include "overseg/sparse.hpp"
#include "overseg/baselines.hpp"
#include "overseg/regions.hpp"
#include "overseg/cluster.hpp"
#include "overseg/serialize.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using overseg::index_t;

namespace {

template <class T>
using In1 = nb::ndarray<const T, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
template <class T>
using In2 = nb::ndarray<const T, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
template <class T>
using In3 = nb::ndarray<const T, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
template <class T>
using Out = nb::ndarray<nb::numpy, T>;

// Moves a vector onto the heap and lends its buffer to numpy; the capsule frees it.
template <class T>
Out<T> to_numpy(std::vector<T>&& v, std::initializer_list<std::size_t> shape) {
    auto* owner = new std::vector<T>(std::move(v));
    nb::capsule del(owner, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    std::vector<std::size_t> s(shape);
    return Out<T>(owner->data(), s.size(), s.data(), del);
}

// ---------------------------------------------------------------- voxel
template <class T>
nb::tuple voxelize_impl(In2<T> xyz, double size, nb::object origin_obj, int threads) {
    double origin[3];
    const double* origin_ptr = nullptr;
    if (!origin_obj.is_none()) {
        auto o = nb::cast<std::vector<double>>(origin_obj);
        if (o.size() != 3) throw std::invalid_argument("origin must have 3 values");
        std::copy(o.begin(), o.end(), origin);
        origin_ptr = origin;
    }
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    overseg::VoxelGrid g;
    {
        nb::gil_scoped_release release;
        g = overseg::voxelize<T>(xyz.data(), n, size, origin_ptr, threads);
    }
    const std::size_t m = g.counts.size();
    std::vector<double> org(g.origin, g.origin + 3);
    return nb::make_tuple(to_numpy(std::move(g.inverse), {n}), to_numpy(std::move(g.coords), {m, 3}),
                          to_numpy(std::move(g.counts), {m}), to_numpy(std::move(g.means), {m, 3}),
                          to_numpy(std::move(g.order), {n}), to_numpy(std::move(g.offsets), {m + 1}),
                          to_numpy(std::move(org), {3}));
}

template <class T>
nb::tuple occupied_cells_impl(In2<T> xyz, double size, std::int64_t factor, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    overseg::OccupiedCells c;
    {
        nb::gil_scoped_release release;
        c = overseg::occupied_cells<T>(xyz.data(), xyz.shape(0), size, factor, threads);
    }
    return nb::make_tuple(c.cells, c.parents);
}

template <class T>
Out<double> voxel_mean_impl(In2<T> values, In1<index_t> order, In1<index_t> offsets, int threads) {
    const std::size_t n = values.shape(0), c = values.shape(1);
    const std::size_t m = offsets.shape(0) == 0 ? 0 : offsets.shape(0) - 1;
    if (order.shape(0) != n) throw std::invalid_argument("order and values differ in length");
    std::vector<double> out;
    {
        nb::gil_scoped_release release;
        out = overseg::voxel_mean<T>(values.data(), n, c, order.data(), offsets.data(), m, threads);
    }
    return to_numpy(std::move(out), {m, c});
}

Out<index_t> voxel_majority_impl(In1<index_t> labels, In1<index_t> order, In1<index_t> offsets, int threads) {
    const std::size_t n = labels.shape(0);
    const std::size_t m = offsets.shape(0) == 0 ? 0 : offsets.shape(0) - 1;
    if (order.shape(0) != n) throw std::invalid_argument("order and labels differ in length");
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::voxel_majority(labels.data(), n, order.data(), offsets.data(), m, threads);
    }
    return to_numpy(std::move(out), {m});
}

void bind_voxel(nb::module_& m) {
    m.def("voxelize_f32", &voxelize_impl<float>, "xyz"_a.noconvert(), "size"_a, "origin"_a.none(), "threads"_a);
    m.def("voxelize_f64", &voxelize_impl<double>, "xyz"_a.noconvert(), "size"_a, "origin"_a.none(), "threads"_a);
    m.def("occupied_cells_f32", &occupied_cells_impl<float>, "xyz"_a.noconvert(), "size"_a, "factor"_a, "threads"_a);
    m.def("occupied_cells_f64", &occupied_cells_impl<double>, "xyz"_a.noconvert(), "size"_a, "factor"_a, "threads"_a);
    m.def("voxel_mean_f32", &voxel_mean_impl<float>, "values"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a);
    m.def("voxel_mean_f64", &voxel_mean_impl<double>, "values"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a);
    m.def("voxel_majority", &voxel_majority_impl, "labels"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a);
}

// ---------------------------------------------------------------- neighbors
bool read_origin(nb::object origin_obj, double origin[3]) {
    if (origin_obj.is_none()) return false;
    auto o = nb::cast<std::vector<double>>(origin_obj);
    if (o.size() != 3) throw std::invalid_argument("origin must have 3 values");
    std::copy(o.begin(), o.end(), origin);
    return true;
}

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
                         int threads, bool int32, bool features) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    double origin[3];
    const double* o = read_origin(origin_obj, origin) ? origin : nullptr;
    const std::size_t n = xyz.shape(0);
    overseg::KnnOptions opt = knn_options(false, int32, 0, 0.0);
    opt.features = features;
    overseg::KnnGraph g;
    {
        nb::gil_scoped_release release;
        g = overseg::knn_graph<T>(xyz.data(), n, k, k_graph, max_radius, o, threads, opt);
    }
    const std::size_t m = g.edges.size() / 2;
    nb::object idx = knn_out(std::move(g.knn), n, k, opt)[0];
    auto edges = to_numpy(std::move(g.edges), {m, 2});
    if (!features) return nb::make_tuple(idx, edges);
    overseg::GeometricFeatures& f = g.features;
    return nb::make_tuple(idx, edges, to_numpy(std::move(f.linearity), {n}), to_numpy(std::move(f.planarity), {n}),
                          to_numpy(std::move(f.scattering), {n}), to_numpy(std::move(f.verticality), {n}),
                          to_numpy(std::move(f.normals), {n, 3}), to_numpy(std::move(f.eigenvalues), {n, 3}));
}

template <class I>
Out<index_t> knn_edges_impl(In2<I> indices, int threads) {
    const std::size_t n = indices.shape(0), k = indices.shape(1);
    std::vector<index_t> e;
    {
        nb::gil_scoped_release release;
        e = overseg::knn_edges<I>(indices.data(), n, k, threads);
    }
    const std::size_t m = e.size() / 2;
    return to_numpy(std::move(e), {m, 2});
}

void bind_neighbors(nb::module_& m) {
    m.def("knn_f32", &knn_impl<float>, "xyz"_a.noconvert(), "k"_a, "max_radius"_a, "origin"_a.none(), "threads"_a,
          "distances"_a = true, "int32"_a = false, "algorithm"_a = 0, "cell_target"_a = 0.0);
    m.def("knn_f64", &knn_impl<double>, "xyz"_a.noconvert(), "k"_a, "max_radius"_a, "origin"_a.none(),
          "threads"_a, "distances"_a = true, "int32"_a = false, "algorithm"_a = 0, "cell_target"_a = 0.0);
    m.def("knn_query_f32", &knn_query_impl<float>, "ref"_a.noconvert(), "query"_a.noconvert(), "k"_a,
          "max_radius"_a, "origin"_a.none(), "threads"_a, "distances"_a = true, "int32"_a = false);
    m.def("knn_query_f64", &knn_query_impl<double>, "ref"_a.noconvert(), "query"_a.noconvert(), "k"_a,
          "max_radius"_a, "origin"_a.none(), "threads"_a, "distances"_a = true, "int32"_a = false);
    m.def("knn_graph_f32", &knn_graph_impl<float>, "xyz"_a.noconvert(), "k"_a, "k_graph"_a, "max_radius"_a,
          "origin"_a.none(), "threads"_a, "int32"_a, "features"_a = false);
    m.def("knn_graph_f64", &knn_graph_impl<double>, "xyz"_a.noconvert(), "k"_a, "k_graph"_a, "max_radius"_a,
          "origin"_a.none(), "threads"_a, "int32"_a, "features"_a = false);
    m.def("knn_edges", &knn_edges_impl<index_t>, "indices"_a.noconvert(), "threads"_a);
    m.def("knn_edges_i32", &knn_edges_impl<std::int32_t>, "indices"_a.noconvert(), "threads"_a);
}

// ---------------------------------------------------------------- bev
template <class T, class A>
nb::tuple rasterize_bev_impl(In2<T> xyz, In2<A> attrs, double xmin, double ymin, double xmax, double ymax,
                             double pixel_size, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    const std::size_t c = attrs.shape(1);
    if (c > 0 && attrs.shape(0) != n) throw std::invalid_argument("attrs must have one row per point");
    overseg::BevRaster r;
    {
        nb::gil_scoped_release release;
        r = overseg::rasterize_bev<T, A>(xyz.data(), n, c ? attrs.data() : nullptr, c, xmin, ymin, xmax, ymax,
                                         pixel_size, threads);
    }
    const std::size_t h = r.h, w = r.w, nc = r.channels;
    return nb::make_tuple(to_numpy(std::move(r.image), {h, w, nc}), to_numpy(std::move(r.pixel), {n}));
}

nb::tuple fill_holes_impl(In3<float> img, In2<std::uint8_t> valid, std::size_t max_area, int threads) {
    const std::size_t h = img.shape(0), w = img.shape(1), c = img.shape(2);
    if (valid.shape(0) != h || valid.shape(1) != w) throw std::invalid_argument("valid must have shape (H, W)");
    std::vector<float> out(img.data(), img.data() + h * w * c);
    std::vector<std::uint8_t> ok(valid.data(), valid.data() + h * w);
    {
        nb::gil_scoped_release release;
        overseg::fill_holes(out.data(), ok.data(), h, w, c, max_area, threads);
    }
    return nb::make_tuple(to_numpy(std::move(out), {h, w, c}), to_numpy(std::move(ok), {h, w}));
}

Out<float> hillshade_impl(In2<float> z, In2<std::uint8_t> valid, double pixel_size, double azimuth,
                          double altitude, int threads) {
    const std::size_t h = z.shape(0), w = z.shape(1);
    if (valid.shape(0) != h || valid.shape(1) != w) throw std::invalid_argument("valid must have shape (H, W)");
    std::vector<float> out;
    {
        nb::gil_scoped_release release;
        out = overseg::hillshade(z.data(), valid.data(), h, w, pixel_size, azimuth, altitude, threads);
    }
    return to_numpy(std::move(out), {h, w});
}

Out<std::uint8_t> bev_render_impl(In3<float> img, std::vector<int> channels, int mode, bool fill,
                                  std::size_t max_area, double pixel_size, double azimuth, double altitude,
                                  double range_scale, int threads) {
    if (channels.size() != 7) throw std::invalid_argument("channels must list 7 indices");
    const std::size_t h = img.shape(0), w = img.shape(1), nc = img.shape(2);
    overseg::BevRenderOptions opt;
    opt.mode = mode;
    opt.fill = fill;
    opt.max_area = max_area;
    opt.pixel_size = pixel_size;
    opt.azimuth = azimuth;
    opt.altitude = altitude;
    opt.range_scale = range_scale;
    std::vector<std::uint8_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::bev_render(img.data(), h, w, nc, channels.data(), opt, threads);
    }
    return to_numpy(std::move(out), {h, w, 3});
}

template <class L>
Out<index_t> lift_masks_impl(In2<L> labels, In1<index_t> pixel, int threads) {
    const std::size_t np = labels.shape(0) * labels.shape(1), n = pixel.shape(0);
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::lift_masks<L>(labels.data(), np, pixel.data(), n, threads);
    }
    return to_numpy(std::move(out), {n});
}

void bind_bev(nb::module_& m) {
    m.def("rasterize_bev_f32_f32", &rasterize_bev_impl<float, float>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a);
    m.def("rasterize_bev_f32_f64", &rasterize_bev_impl<float, double>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a);
    m.def("rasterize_bev_f64_f32", &rasterize_bev_impl<double, float>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a);
    m.def("rasterize_bev_f64_f64", &rasterize_bev_impl<double, double>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a);
    m.def("bev_fill_holes", &fill_holes_impl, "image"_a.noconvert(), "valid"_a.noconvert(), "max_area"_a,
          "threads"_a);
    m.def("hillshade", &hillshade_impl, "z"_a.noconvert(), "valid"_a.noconvert(), "pixel_size"_a, "azimuth"_a,
          "altitude"_a, "threads"_a);
    m.def("bev_render", &bev_render_impl, "image"_a.noconvert(), "channels"_a, "mode"_a, "fill"_a, "max_area"_a,
          "pixel_size"_a, "azimuth"_a, "altitude"_a, "range_scale"_a, "threads"_a);
    m.def("lift_masks_i32", &lift_masks_impl<std::int32_t>, "labels"_a.noconvert(), "pixel"_a.noconvert(),
          "threads"_a);
    m.def("lift_masks_i64", &lift_masks_impl<std::int64_t>, "labels"_a.noconvert(), "pixel"_a.noconvert(),
          "threads"_a);
}

// ---------------------------------------------------------------- regions
Out<index_t> split_components_impl(In2<index_t> edges, In1<index_t> region, In1<index_t> label, int threads) {
    const std::size_t n = region.shape(0), e = edges.shape(0);
    if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (E, 2)");
    if (label.shape(0) != n) throw std::invalid_argument("label and region differ in length");
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::split_components(edges.data(), e, region.data(), label.data(), n, threads);
    }
    return to_numpy(std::move(out), {n});
}

Out<index_t> merge_small_impl(In2<index_t> edges, In1<index_t> region, In1<index_t> label, index_t min_size,
                              int threads) {
    const std::size_t n = region.shape(0), e = edges.shape(0);
    if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (E, 2)");
    if (label.shape(0) != n) throw std::invalid_argument("label and region differ in length");
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::merge_small(edges.data(), e, region.data(), label.data(), n, min_size, threads);
    }
    return to_numpy(std::move(out), {n});
}

void bind_regions(nb::module_& m) {
    m.def("split_components", &split_components_impl, "edges"_a.noconvert(), "region"_a.noconvert(),
          "label"_a.noconvert(), "threads"_a);
    m.def("merge_small", &merge_small_impl, "edges"_a.noconvert(), "region"_a.noconvert(), "label"_a.noconvert(),
          "min_size"_a, "threads"_a);
}

// ---------------------------------------------------------------- cluster
overseg::ClusterOptions cluster_options(index_t n_target, double regularization, double size_exponent,
                                        double boundary_weight, double boundary_exponent = 0.0, double coarsen = 0.0) {
    overseg::ClusterOptions opt;
    opt.coarsen = coarsen;
    opt.boundary_exponent = boundary_exponent;
    opt.n_target = n_target;
    opt.regularization = regularization;
    opt.size_exponent = size_exponent;
    opt.boundary_weight = boundary_weight;
    return opt;
}

// weights / edge_weights: empty arrays mean "all ones".
// edges: (E, 2) int64 or int32 (read in place, no widened copy).
template <class T, class I>
Out<index_t> cluster_superpoints_impl(In2<I> edges, In2<T> features, In1<double> weights,
                                      In1<double> edge_weights, index_t n_target, double regularization,
                                      double size_exponent, double boundary_weight, double boundary_exponent,
                                      double coarsen, int threads) {
    const std::size_t n = features.shape(0), c = features.shape(1), e = edges.shape(0);
    if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (E, 2)");
    if (weights.shape(0) != 0 && weights.shape(0) != n) throw std::invalid_argument("weights: one per node");
    if (edge_weights.shape(0) != 0 && edge_weights.shape(0) != e)
        throw std::invalid_argument("edge_weights: one per edge");
    const double* w = weights.shape(0) ? weights.data() : nullptr;
    const double* ew = edge_weights.shape(0) ? edge_weights.data() : nullptr;
    const auto opt =
        cluster_options(n_target, regularization, size_exponent, boundary_weight, boundary_exponent, coarsen);
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::cluster_superpoints<T, I>(edges.data(), e, features.data(), n, c, w, ew, opt, threads);
    }
    return to_numpy(std::move(out), {n});
}

// mask: (H, W) uint8 or an empty (0, 0) array for "every pixel".
template <class T>
Out<index_t> cluster_grid_impl(In3<T> image, nb::ndarray<const std::uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu> mask,
                               index_t n_target, double regularization, double size_exponent, double boundary_weight,
                               double boundary_exponent, int threads) {
    const std::size_t h = image.shape(0), w = image.shape(1), c = image.shape(2);
    const bool has_mask = mask.shape(0) != 0 || mask.shape(1) != 0;
    if (has_mask && (mask.shape(0) != h || mask.shape(1) != w)) throw std::invalid_argument("mask: shape (H, W)");
    const auto opt = cluster_options(n_target, regularization, size_exponent, boundary_weight, boundary_exponent);
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::cluster_grid<T>(image.data(), h, w, c, has_mask ? mask.data() : nullptr, opt, threads);
    }
    return to_numpy(std::move(out), {h, w});
}

void bind_cluster(nb::module_& m) {
    // int64 and int32 edge overloads (noconvert: an int32 array takes the second one as is)
    m.def("cluster_superpoints_f32", &cluster_superpoints_impl<float, index_t>, "edges"_a.noconvert(), "features"_a.noconvert(),
          "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a, "regularization"_a, "size_exponent"_a,
          "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a);
    m.def("cluster_superpoints_f32", &cluster_superpoints_impl<float, std::int32_t>, "edges"_a.noconvert(), "features"_a.noconvert(),
          "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a, "regularization"_a, "size_exponent"_a,
          "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a);
    m.def("cluster_superpoints_f64", &cluster_superpoints_impl<double, index_t>, "edges"_a.noconvert(),
          "features"_a.noconvert(), "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a);
    m.def("cluster_superpoints_f64", &cluster_superpoints_impl<double, std::int32_t>, "edges"_a.noconvert(),
          "features"_a.noconvert(), "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a);
    m.def("cluster_grid_f32", &cluster_grid_impl<float>, "image"_a.noconvert(), "mask"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "threads"_a);
    m.def("cluster_grid_f64", &cluster_grid_impl<double>, "image"_a.noconvert(), "mask"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "threads"_a);
}

// ---------------------------------------------------------------- serialize
void bind_sparse(nb::module_& m);  // defined in the sparse section below

Out<index_t> serialize_impl(In2<index_t> coords, nb::object batch_obj, int order, int depth, int threads) {
    if (coords.shape(1) != 3) throw std::invalid_argument("grid_coords must have shape (N, 3)");
    const std::size_t n = coords.shape(0);
    const index_t* batch = nullptr;
    In1<index_t> batch_arr;
    if (!batch_obj.is_none()) {
        batch_arr = nb::cast<In1<index_t>>(batch_obj, false);
        if (batch_arr.shape(0) != n) throw std::invalid_argument("batch must have one value per row of grid_coords");
        batch = batch_arr.data();
    }
    if (order < 0 || order > 3) throw std::invalid_argument("order must be 0..3");
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::serialize(coords.data(), n, batch, static_cast<overseg::CurveOrder>(order), depth, threads);
    }
    return to_numpy(std::move(out), {n});
}

void bind_serialize(nb::module_& m) {
    m.def("serialize", &serialize_impl, "coords"_a.noconvert(), "batch"_a.none(), "order"_a, "depth"_a, "threads"_a);
    bind_sparse(m);
}

// ---------------------------------------------------------------- sparse
const index_t* optional_batch(nb::object batch_obj, In1<index_t>& holder, std::size_t n) {
    if (batch_obj.is_none()) return nullptr;
    holder = nb::cast<In1<index_t>>(batch_obj, false);
    if (holder.shape(0) != n) throw std::invalid_argument("batch must have one value per row of grid_coords");
    return holder.data();
}

Out<index_t> kernel_map_impl(In2<index_t> coords, nb::object batch_obj, int kernel_size, int dilation,
                             int threads) {
    if (coords.shape(1) != 3) throw std::invalid_argument("grid_coords must have shape (N, 3)");
    const std::size_t n = coords.shape(0);
    In1<index_t> holder;
    const index_t* batch = optional_batch(batch_obj, holder, n);
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::kernel_map(coords.data(), n, batch, kernel_size, dilation, threads);
    }
    const std::size_t kv = static_cast<std::size_t>(kernel_size) * kernel_size * kernel_size;
    return to_numpy(std::move(out), {n, kv});
}

nb::tuple downsample_map_impl(In2<index_t> coords, nb::object batch_obj, index_t stride, int threads) {
    if (coords.shape(1) != 3) throw std::invalid_argument("grid_coords must have shape (N, 3)");
    const std::size_t n = coords.shape(0);
    In1<index_t> holder;
    const index_t* batch = optional_batch(batch_obj, holder, n);
    overseg::DownsampleMap dm;
    {
        nb::gil_scoped_release release;
        dm = overseg::downsample_map(coords.data(), n, batch, stride, threads);
    }
    const std::size_t p = dm.parent_batch.size();
    return nb::make_tuple(to_numpy(std::move(dm.parent), {n}), to_numpy(std::move(dm.parent_coords), {p, 3}),
                          to_numpy(std::move(dm.parent_batch), {p}));
}

Out<float> submconv_impl(In2<float> x, In2<index_t> kmap, In3<float> weight, int threads) {
    const std::size_t n_in = x.shape(0), cin = x.shape(1), n_out = kmap.shape(0), kv = kmap.shape(1);
    if (weight.shape(0) != kv || weight.shape(1) != cin)
        throw std::invalid_argument("weight must have shape (kernel_map columns, feature channels, out channels)");
    const std::size_t cout = weight.shape(2);
    std::vector<float> out(n_out * cout);
    {
        nb::gil_scoped_release release;
        overseg::submconv(x.data(), n_in, cin, kmap.data(), n_out, kv, weight.data(), cout, out.data(), threads);
    }
    return to_numpy(std::move(out), {n_out, cout});
}

void bind_sparse(nb::module_& m) {
    m.def("submconv_f32", &submconv_impl, "x"_a.noconvert(), "kmap"_a.noconvert(), "weight"_a.noconvert(),
          "threads"_a);
    m.def("kernel_map", &kernel_map_impl, "coords"_a.noconvert(), "batch"_a.none(), "kernel_size"_a,
          "dilation"_a, "threads"_a);
    m.def("downsample_map", &downsample_map_impl, "coords"_a.noconvert(), "batch"_a.none(), "stride"_a,
          "threads"_a);
}

// ---------------------------------------------------------------- features
template <class T, class I>
nb::tuple geometric_features_impl(In2<T> xyz, In2<I> neighbors, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per point");
    const std::size_t k = neighbors.shape(1);
    overseg::GeometricFeatures f;
    {
        nb::gil_scoped_release release;
        f = overseg::geometric_features<T, I>(xyz.data(), n, neighbors.data(), k, threads);
    }
    return nb::make_tuple(to_numpy(std::move(f.linearity), {n}), to_numpy(std::move(f.planarity), {n}),
                          to_numpy(std::move(f.scattering), {n}), to_numpy(std::move(f.verticality), {n}),
                          to_numpy(std::move(f.normals), {n, 3}), to_numpy(std::move(f.eigenvalues), {n, 3}));
}

template <class I>
Out<float> smooth_rows_impl(In2<float> values, In2<I> neighbors, int rounds, int threads) {
    const std::size_t n = values.shape(0), c = values.shape(1);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per value row");
    const std::size_t k = neighbors.shape(1);
    std::vector<float> out;
    {
        nb::gil_scoped_release release;
        out = overseg::smooth_rows<I>(values.data(), n, c, neighbors.data(), k, rounds, threads);
    }
    return to_numpy(std::move(out), {n, c});
}

void bind_features(nb::module_& m) {
    m.def("geometric_features_f32", &geometric_features_impl<float, index_t>, "xyz"_a.noconvert(),
          "neighbors"_a.noconvert(), "threads"_a);
    m.def("geometric_features_f64", &geometric_features_impl<double, index_t>, "xyz"_a.noconvert(),
          "neighbors"_a.noconvert(), "threads"_a);
    m.def("geometric_features_f32_i32", &geometric_features_impl<float, std::int32_t>, "xyz"_a.noconvert(),
          "neighbors"_a.noconvert(), "threads"_a);
    m.def("geometric_features_f64_i32", &geometric_features_impl<double, std::int32_t>, "xyz"_a.noconvert(),
          "neighbors"_a.noconvert(), "threads"_a);
    m.def("smooth_rows", &smooth_rows_impl<index_t>, "values"_a.noconvert(), "neighbors"_a.noconvert(), "rounds"_a,
          "threads"_a);
    m.def("smooth_rows_i32", &smooth_rows_impl<std::int32_t>, "values"_a.noconvert(), "neighbors"_a.noconvert(),
          "rounds"_a, "threads"_a);
}

// ---------------------------------------------------------------- metrics
nb::tuple boundary_counts_impl(In1<index_t> labels, In1<index_t> superpoints, In2<index_t> edges, int tolerance,
                               int threads) {
    const std::size_t n = labels.shape(0);
    if (superpoints.shape(0) != n) throw std::invalid_argument("superpoints must have one value per point");
    if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (E, 2)");
    const std::size_t e = edges.shape(0);
    overseg::BoundaryCounts c;
    {
        nb::gil_scoped_release release;
        c = overseg::boundary_counts(labels.data(), superpoints.data(), n, edges.data(), e, tolerance, threads);
    }
    return nb::make_tuple(c.gt_transitions, c.gt_recalled, c.pred_transitions, c.pred_correct);
}

nb::tuple oracle_counts_impl(In1<index_t> labels, In1<index_t> superpoints, int threads) {
    const std::size_t n = labels.shape(0);
    if (superpoints.shape(0) != n) throw std::invalid_argument("superpoints must have one value per point");
    overseg::OracleCounts c;
    {
        nb::gil_scoped_release release;
        c = overseg::oracle_counts(labels.data(), superpoints.data(), n, threads);
    }
    return nb::make_tuple(c.correct, c.total, c.n_superpoints);
}

void bind_metrics(nb::module_& m) {
    m.def("boundary_counts", &boundary_counts_impl, "labels"_a.noconvert(), "superpoints"_a.noconvert(),
          "edges"_a.noconvert(), "tolerance"_a, "threads"_a);
    m.def("oracle_counts", &oracle_counts_impl, "labels"_a.noconvert(), "superpoints"_a.noconvert(), "threads"_a);
}

// ---------------------------------------------------------------- baselines
Out<index_t> vccs_impl(In2<double> centroids, In2<std::int32_t> coords, nb::object normals_obj, nb::object colors_obj,
                       double voxel_resolution, double seed_resolution, double spatial_importance,
                       double normal_importance, double color_importance, int refine_iterations, int threads) {
    const std::size_t m = centroids.shape(0);
    if (centroids.shape(1) != 3 || coords.shape(1) != 3 || coords.shape(0) != m)
        throw std::invalid_argument("vccs: centroids and coords must both have shape (M, 3)");
    const float* normals = nullptr;
    const float* colors = nullptr;
    In2<float> nrm, col;
    if (!normals_obj.is_none()) {
        nrm = nb::cast<In2<float>>(normals_obj);
        if (nrm.shape(0) != m || nrm.shape(1) != 3) throw std::invalid_argument("vccs: normals must have shape (M, 3)");
        normals = nrm.data();
    }
    if (!colors_obj.is_none()) {
        col = nb::cast<In2<float>>(colors_obj);
        if (col.shape(0) != m || col.shape(1) != 3) throw std::invalid_argument("vccs: colors must have shape (M, 3)");
        colors = col.data();
    }
    overseg::VccsParams p;
    p.voxel_resolution = voxel_resolution;
    p.seed_resolution = seed_resolution;
    p.spatial_importance = spatial_importance;
    p.normal_importance = normal_importance;
    p.color_importance = color_importance;
    p.refine_iterations = refine_iterations;
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::vccs(centroids.data(), coords.data(), m, normals, colors, p, threads);
    }
    return to_numpy(std::move(out), {m});
}

Out<index_t> voxel_adjacency_impl(In2<std::int32_t> coords, int threads) {
    if (coords.shape(1) != 3) throw std::invalid_argument("coords must have shape (M, 3)");
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::voxel_adjacency(coords.data(), coords.shape(0), threads);
    }
    const std::size_t e = out.size() / 2;
    return to_numpy(std::move(out), {e, 2});
}

Out<index_t> l0_partition_impl(In2<float> features, In2<index_t> edges, nb::object edge_weights_obj,
                               nb::object node_weights_obj, double lam, std::size_t min_components, int threads) {
    const std::size_t n = features.shape(0), d = features.shape(1), e = edges.shape(0);
    if (edges.shape(1) != 2) throw std::invalid_argument("l0_partition: edges must have shape (E, 2)");
    const double* ew = nullptr;
    const double* nw = nullptr;
    In1<double> ewa, nwa;
    if (!edge_weights_obj.is_none()) {
        ewa = nb::cast<In1<double>>(edge_weights_obj);
        if (ewa.shape(0) != e) throw std::invalid_argument("l0_partition: edge_weights must have one value per edge");
        ew = ewa.data();
    }
    if (!node_weights_obj.is_none()) {
        nwa = nb::cast<In1<double>>(node_weights_obj);
        if (nwa.shape(0) != n) throw std::invalid_argument("l0_partition: node_weights must have one value per node");
        nw = nwa.data();
    }
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::l0_partition(features.data(), n, d, edges.data(), e, ew, nw, lam, min_components, threads);
    }
    return to_numpy(std::move(out), {n});
}

void bind_baselines(nb::module_& m) {
    m.def("vccs", &vccs_impl, "centroids"_a.noconvert(), "coords"_a.noconvert(), "normals"_a.none(),
          "colors"_a.none(), "voxel_resolution"_a, "seed_resolution"_a, "spatial_importance"_a,
          "normal_importance"_a, "color_importance"_a, "refine_iterations"_a, "threads"_a);
    m.def("voxel_adjacency", &voxel_adjacency_impl, "coords"_a.noconvert(), "threads"_a);
    m.def("l0_partition", &l0_partition_impl, "features"_a.noconvert(), "edges"_a.noconvert(),
          "edge_weights"_a.none(), "node_weights"_a.none(), "lam"_a, "min_components"_a, "threads"_a);
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "overseg native kernels (private; use overseg.ops)";
    m.def("hardware_threads", []() { return overseg::resolve_threads(0); });
    bind_voxel(m);
    bind_neighbors(m);
    bind_bev(m);
    bind_regions(m);
    bind_cluster(m);
    bind_serialize(m);
    bind_features(m);
    bind_metrics(m);
    bind_baselines(m);
}
