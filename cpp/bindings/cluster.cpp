// Bindings of the superpoint clustering kernels (overseg/cluster.hpp).
#include "arrays.hpp"

#include "overseg/cluster.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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
    overseg::RawVector<index_t> out;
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

}  // namespace

void bind_cluster(nb::module_& m) {
    const char* const cluster_superpoints_doc =
        "Greedy Ward-energy superpoints (n,) int64 of a graph (edges (E, 2) int64 or int32), numbered by smallest "
        "member node; empty weights / edge_weights mean all ones; coarsen 0: exact greedy, >= 1: parallel "
        "coarsening rounds first.";
    const char* const cluster_grid_doc =
        "cluster_superpoints on the 4-connected pixel grid of an (H, W, C) image: (H, W) int64, -1 outside the "
        "mask (an empty (0, 0) mask: every pixel).";
    // int64 and int32 edge overloads (noconvert: an int32 array takes the second one as is)
    m.def("cluster_superpoints_f32", &cluster_superpoints_impl<float, index_t>, "edges"_a.noconvert(), "features"_a.noconvert(),
          "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a, "regularization"_a, "size_exponent"_a,
          "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a, cluster_superpoints_doc);
    m.def("cluster_superpoints_f32", &cluster_superpoints_impl<float, std::int32_t>, "edges"_a.noconvert(), "features"_a.noconvert(),
          "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a, "regularization"_a, "size_exponent"_a,
          "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a, cluster_superpoints_doc);
    m.def("cluster_superpoints_f64", &cluster_superpoints_impl<double, index_t>, "edges"_a.noconvert(),
          "features"_a.noconvert(), "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a, cluster_superpoints_doc);
    m.def("cluster_superpoints_f64", &cluster_superpoints_impl<double, std::int32_t>, "edges"_a.noconvert(),
          "features"_a.noconvert(), "weights"_a.noconvert(), "edge_weights"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "coarsen"_a, "threads"_a, cluster_superpoints_doc);
    m.def("cluster_grid_f32", &cluster_grid_impl<float>, "image"_a.noconvert(), "mask"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "threads"_a, cluster_grid_doc);
    m.def("cluster_grid_f64", &cluster_grid_impl<double>, "image"_a.noconvert(), "mask"_a.noconvert(), "n_target"_a,
          "regularization"_a, "size_exponent"_a, "boundary_weight"_a, "boundary_exponent"_a, "threads"_a, cluster_grid_doc);
}

}  // namespace overseg_bindings
