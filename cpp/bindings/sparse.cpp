// Bindings of the sparse-convolution kernels (overseg/sparse.hpp).
#include "arrays.hpp"

#include "overseg/sparse.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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

}  // namespace

void bind_sparse(nb::module_& m) {
    const char* const submconv_f32_doc =
        "Submanifold sparse convolution (n_out, cout) float32: y_i = sum over k of weight[k]^T x[kmap[i, k]], "
        "absent entries (outside [0, n_in)) skipped.";
    const char* const kernel_map_doc =
        "(n, kernel_size^3) int64: the row of the occupied cell at each kernel offset of every cell, -1 where "
        "absent.";
    const char* const downsample_map_doc =
        "Parent cells floor(coords / stride): (parent (n,) int64 of every cell, parent_coords (p, 3) int64, "
        "parent_batch (p,) int64), parents in (batch, x, y, z) order.";
    m.def("submconv_f32", &submconv_impl, "x"_a.noconvert(), "kmap"_a.noconvert(), "weight"_a.noconvert(),
          "threads"_a, submconv_f32_doc);
    m.def("kernel_map", &kernel_map_impl, "coords"_a.noconvert(), "batch"_a.none(), "kernel_size"_a,
          "dilation"_a, "threads"_a, kernel_map_doc);
    m.def("downsample_map", &downsample_map_impl, "coords"_a.noconvert(), "batch"_a.none(), "stride"_a,
          "threads"_a, downsample_map_doc);
}

}  // namespace overseg_bindings
