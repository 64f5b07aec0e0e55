// Bindings of the voxel kernels (overseg/voxel.hpp).
#include "arrays.hpp"

#include <limits>

#include "overseg/voxel.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

template <class T>
nb::tuple voxelize_impl(In2<T> xyz, double size, nb::object origin_obj, int threads, bool inverse32, bool coords,
                        bool means, bool local, bool order) {
    double origin[3];
    const double* origin_ptr = read_origin(origin_obj, origin) ? origin : nullptr;
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    const overseg::VoxelRequest request{inverse32, coords, means, local, order};
    overseg::VoxelGrid g;
    {
        nb::gil_scoped_release release;
        g = overseg::voxelize<T>(xyz.data(), n, size, origin_ptr, threads, request);
    }
    const std::size_t m = g.counts.size();
    std::vector<double> org(g.origin, g.origin + 3);
    // the arrays not asked for are None; the inverse is int32 when asked for and the ids fit
    const bool inv32 = inverse32 && m <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max());
    nb::object inv = inv32 ? nb::cast(to_numpy(std::move(g.inverse32), {n})) : nb::cast(to_numpy(std::move(g.inverse), {n}));
    auto maybe = [](bool keep, auto&& v, std::initializer_list<std::size_t> shape) -> nb::object {
        return keep ? nb::cast(to_numpy(std::move(v), shape)) : nb::none();
    };
    return nb::make_tuple(inv, maybe(coords, g.coords, {m, 3}), to_numpy(std::move(g.counts), {m}),
                          maybe(means, g.means, {m, 3}), maybe(order, g.order, {n}),
                          to_numpy(std::move(g.offsets), {m + 1}), to_numpy(std::move(org), {3}),
                          maybe(local, g.local, {m, 3}));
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

}  // namespace

void bind_voxel(nb::module_& m) {
    const char* const voxelize_doc =
        "Voxel grid of the (n, 3) points, voxels in lexicographic (x, y, z) order: (inverse (n,) int64, or int32 "
        "with inverse32 when m < 2^31, coords (m, 3) int32, counts (m,), means (m, 3) float64, order (n,), offsets "
        "(m + 1,), origin (3,), local (m, 3) float32 = means - origin); coords, means, order and local are None "
        "unless asked for.";
    const char* const occupied_cells_doc =
        "(occupied cells of edge size, occupied cells of edge factor * size) of the (n, 3) points.";
    const char* const voxel_mean_doc =
        "Per-voxel mean (m, c) float64 of the (n, c) values; voxels given by the order / offsets of voxelize.";
    const char* const voxel_majority_doc =
        "Per-voxel most frequent label (m,) int64, negative labels ignored (-1 when none), ties to the smallest "
        "label.";
    m.def("voxelize_f32", &voxelize_impl<float>, "xyz"_a.noconvert(), "size"_a, "origin"_a.none(), "threads"_a,
          "inverse32"_a = false, "coords"_a = true, "means"_a = true, "local"_a = false, "order"_a = true, voxelize_doc);
    m.def("voxelize_f64", &voxelize_impl<double>, "xyz"_a.noconvert(), "size"_a, "origin"_a.none(), "threads"_a,
          "inverse32"_a = false, "coords"_a = true, "means"_a = true, "local"_a = false, "order"_a = true, voxelize_doc);
    m.def("occupied_cells_f32", &occupied_cells_impl<float>, "xyz"_a.noconvert(), "size"_a, "factor"_a, "threads"_a, occupied_cells_doc);
    m.def("occupied_cells_f64", &occupied_cells_impl<double>, "xyz"_a.noconvert(), "size"_a, "factor"_a, "threads"_a, occupied_cells_doc);
    m.def("voxel_mean_f32", &voxel_mean_impl<float>, "values"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a, voxel_mean_doc);
    m.def("voxel_mean_f64", &voxel_mean_impl<double>, "values"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a, voxel_mean_doc);
    m.def("voxel_majority", &voxel_majority_impl, "labels"_a.noconvert(), "order"_a.noconvert(),
          "offsets"_a.noconvert(), "threads"_a, voxel_majority_doc);
}

}  // namespace overseg_bindings
