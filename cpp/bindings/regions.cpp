// Bindings of the region kernels (overseg/regions.hpp).
#include "arrays.hpp"

#include "overseg/regions.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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

}  // namespace

void bind_regions(nb::module_& m) {
    const char* const split_components_doc =
        "Connected components (n,) int64 of the edges joining nodes of equal region and label, numbered by "
        "smallest member node (-1 where region < 0).";
    const char* const merge_small_doc =
        "Regions of fewer than min_size nodes merged into the same-label neighbour region with the most connecting "
        "edges; (n,) int64 numbered by smallest member node.";
    m.def("split_components", &split_components_impl, "edges"_a.noconvert(), "region"_a.noconvert(),
          "label"_a.noconvert(), "threads"_a, split_components_doc);
    m.def("merge_small", &merge_small_impl, "edges"_a.noconvert(), "region"_a.noconvert(), "label"_a.noconvert(),
          "min_size"_a, "threads"_a, merge_small_doc);
}

}  // namespace overseg_bindings
