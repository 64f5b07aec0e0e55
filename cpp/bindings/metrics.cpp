// Bindings of the evaluation metric kernels (overseg/metrics.hpp).
#include "arrays.hpp"

#include "overseg/metrics.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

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

}  // namespace

void bind_metrics(nb::module_& m) {
    const char* const boundary_counts_doc =
        "Boundary recall / precision counts (gt_transitions, gt_recalled, pred_transitions, pred_correct) over the "
        "directed edges, transitions dilated by `tolerance` hops.";
    const char* const oracle_counts_doc =
        "(correct, total, n_superpoints): labeled points carrying their superpoint's majority label, labeled "
        "points, distinct superpoints.";
    m.def("boundary_counts", &boundary_counts_impl, "labels"_a.noconvert(), "superpoints"_a.noconvert(),
          "edges"_a.noconvert(), "tolerance"_a, "threads"_a, boundary_counts_doc);
    m.def("oracle_counts", &oracle_counts_impl, "labels"_a.noconvert(), "superpoints"_a.noconvert(), "threads"_a, oracle_counts_doc);
}

}  // namespace overseg_bindings
