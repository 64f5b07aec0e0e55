// The extension module overseg._core: registers every kernel family (cpp/bindings/*.cpp).
#include <nanobind/stl/vector.h>

#include "arrays.hpp"

namespace overseg_bindings {

bool read_origin(nb::object origin_obj, double origin[3]) {
    if (origin_obj.is_none()) return false;
    auto o = nb::cast<std::vector<double>>(origin_obj);
    if (o.size() != 3) throw std::invalid_argument("origin must have 3 values");
    std::copy(o.begin(), o.end(), origin);
    return true;
}

}  // namespace overseg_bindings

NB_MODULE(_core, m) {
    using namespace overseg_bindings;
    m.doc() = "overseg native kernels (private; use overseg.ops)";
    m.def("hardware_threads", []() { return overseg::resolve_threads(0); },
          "Number of hardware threads (what threads=0 uses).");
    bind_voxel(m);
    bind_neighbors(m);
    bind_bev(m);
    bind_regions(m);
    bind_cluster(m);
    bind_serialize(m);
    bind_sparse(m);
    bind_features(m);
    bind_metrics(m);
    bind_baselines(m);
    bind_hybrid_rounds(m);
    bind_laz(m);
}
