// Bindings of the classical baselines (overseg/baselines.hpp).
#include "arrays.hpp"

#include "overseg/baselines.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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

}  // namespace

void bind_baselines(nb::module_& m) {
    const char* const vccs_doc =
        "VCCS supervoxel label (m,) int64 of every voxel (centroids (m, 3) float64, integer coords (m, 3) int32), "
        "each supervoxel 26-connected.";
    const char* const voxel_adjacency_doc =
        "26-adjacency of integer voxel coordinates (m, 3) int32 as sorted undirected edges (E, 2) int64, i < j.";
    const char* const l0_partition_doc =
        "Greedy l0 (Potts) partition (n,) int64: adjacent components merge in increasing dF / W_AB while below "
        "lam, stopping at min_components.";
    m.def("vccs", &vccs_impl, "centroids"_a.noconvert(), "coords"_a.noconvert(), "normals"_a.none(),
          "colors"_a.none(), "voxel_resolution"_a, "seed_resolution"_a, "spatial_importance"_a,
          "normal_importance"_a, "color_importance"_a, "refine_iterations"_a, "threads"_a, vccs_doc);
    m.def("voxel_adjacency", &voxel_adjacency_impl, "coords"_a.noconvert(), "threads"_a, voxel_adjacency_doc);
    m.def("l0_partition", &l0_partition_impl, "features"_a.noconvert(), "edges"_a.noconvert(),
          "edge_weights"_a.none(), "node_weights"_a.none(), "lam"_a, "min_components"_a, "threads"_a, l0_partition_doc);
}

}  // namespace overseg_bindings
