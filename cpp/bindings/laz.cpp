// Bindings of the LAZ extra-byte layer encoder (overseg/laz_bytes.hpp).
#include "arrays.hpp"

#include "overseg/laz_bytes.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

nb::tuple encode_byte_layers_impl(In2<std::uint8_t> values, nb::object contexts_obj, In1<index_t> chunk_starts,
                                  int threads) {
    const std::size_t n = values.shape(0), m = values.shape(1);
    const std::uint8_t* contexts = nullptr;
    In1<std::uint8_t> ctx_arr;
    if (!contexts_obj.is_none()) {
        ctx_arr = nb::cast<In1<std::uint8_t>>(contexts_obj, false);
        if (ctx_arr.shape(0) != n) throw std::invalid_argument("contexts must have one value per row of values");
        contexts = ctx_arr.data();
    }
    if (chunk_starts.shape(0) < 1) throw std::invalid_argument("chunk_starts must not be empty");
    const std::size_t chunks = chunk_starts.shape(0) - 1;
    overseg::ByteLayers res;
    {
        nb::gil_scoped_release release;
        res = overseg::encode_byte_layers(values.data(), n, m, contexts, chunk_starts.data(), chunks, threads);
    }
    const std::size_t bytes = res.data.size();
    return nb::make_tuple(to_numpy(std::move(res.data), {bytes}), to_numpy(std::move(res.sizes), {chunks, m}));
}

}  // namespace

void bind_laz(nb::module_& m) {
    const char* const doc =
        "LASzip BYTE14 v3 layers of new extra bytes: values (n, m) uint8, contexts (n,) uint8 scanner channels or "
        "None, chunk_starts (chunks + 1,) int64 -> (data uint8, sizes (chunks, m) uint32).";
    m.def("encode_byte_layers", &encode_byte_layers_impl, "values"_a.noconvert(), "contexts"_a.none(),
          "chunk_starts"_a.noconvert(), "threads"_a, doc);
}

}  // namespace overseg_bindings
