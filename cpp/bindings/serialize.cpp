// Bindings of the space-filling-curve kernel (overseg/serialize.hpp).
#include "arrays.hpp"

#include "overseg/serialize.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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

}  // namespace

void bind_serialize(nb::module_& m) {
    const char* const serialize_doc =
        "Space-filling-curve codes (n,) int64 of (n, 3) grid coordinates (order 0 z, 1 z-trans, 2 hilbert, 3 "
        "hilbert-trans); the batch index sits above the 3 * depth code bits.";
    m.def("serialize", &serialize_impl, "coords"_a.noconvert(), "batch"_a.none(), "order"_a, "depth"_a, "threads"_a, serialize_doc);
}

}  // namespace overseg_bindings
