// Bindings of the hybrid encoder's neighbourhood averages (overseg/hybrid_rounds.hpp).
#include "arrays.hpp"

#include "overseg/hybrid_rounds.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

// eigen_s1: (n, c) with the reused first round in columns [s1_col, s1_col + 4), or s1_col < 0
// (then ignored: round 1 averages the eigen-features too).
template <class I>
nb::tuple hybrid_rounds_impl(In2<float> eigen, In2<float> eigen_s1, int s1_col, In2<float> xyz, float z_mean,
                             float inv_voxel, In2<I> neighbors, int threads) {
    const std::size_t n = eigen.shape(0);
    if (eigen.shape(1) != 4) throw std::invalid_argument("eigen must have shape (n, 4)");
    if (xyz.shape(0) != n || xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (n, 3)");
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per voxel");
    const float* s1 = nullptr;
    std::size_t stride = 0;
    if (s1_col >= 0) {
        if (eigen_s1.shape(0) != n || eigen_s1.shape(1) < static_cast<std::size_t>(s1_col) + 4)
            throw std::invalid_argument("eigen_s1 must have n rows and columns s1_col .. s1_col + 3");
        stride = eigen_s1.shape(1);
        s1 = eigen_s1.data() + s1_col;
    }
    const std::size_t k = neighbors.shape(1);
    overseg::HybridRounds r;
    {
        nb::gil_scoped_release release;
        r = overseg::hybrid_rounds<I>(eigen.data(), s1, stride, xyz.data(), z_mean, inv_voxel, n, neighbors.data(), k,
                                      threads);
    }
    const std::size_t n1 = r.eigen1.empty() ? 0 : n;
    return nb::make_tuple(to_numpy(std::move(r.eigen1), {n1, 4}), to_numpy(std::move(r.eigen3), {n, 4}),
                          to_numpy(std::move(r.steps), {4, n}));
}

}  // namespace

void bind_hybrid_rounds(nb::module_& m) {
    const char* const doc =
        "Three rounds of neighbourhood averaging of [eigen (4), z - z_mean, (z - z_mean)^2] (smooth_rows' "
        "arithmetic): (eigen after 1 round (n, 4; (0, 4) when eigen_s1 is given), after 3 rounds (n, 4), steps (4, n) "
        "= per scale 1, 3 the height-step "
        "arguments ((zc - mean_z) * inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel), float32.";
    m.def("hybrid_rounds", &hybrid_rounds_impl<index_t>, "eigen"_a.noconvert(), "eigen_s1"_a.noconvert(),
          "s1_col"_a, "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(), "threads"_a, doc);
    m.def("hybrid_rounds_i32", &hybrid_rounds_impl<std::int32_t>, "eigen"_a.noconvert(), "eigen_s1"_a.noconvert(),
          "s1_col"_a, "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(), "threads"_a, doc);
}

}  // namespace overseg_bindings
