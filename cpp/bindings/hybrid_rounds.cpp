// Bindings of the hybrid encoder's neighbourhood averages (overseg/hybrid_rounds.hpp).
#include "arrays.hpp"

#include "overseg/hybrid_rounds.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

template <class T>
using Mut2 = nb::ndarray<T, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

// Four columns [col, col + 4) of a C-contiguous (n, c) block: (first value, row stride).
const float* four_columns(const In2<float>& a, int col, std::size_t n, const char* what, std::size_t& ld) {
    if (col < 0 || a.shape(0) != n || a.shape(1) < static_cast<std::size_t>(col) + 4)
        throw std::invalid_argument(std::string(what) + " must have n rows and columns col .. col + 3");
    ld = a.shape(1);
    return a.data() + col;
}

// Six columns [col, col + 6) of a writable C-contiguous (n, c) block: (first value, row stride).
float* six_columns(Mut2<float>& a, int col, std::size_t n, const char* what, std::size_t& ld) {
    if (col < 0 || a.shape(0) != n || a.shape(1) < static_cast<std::size_t>(col) + 6)
        throw std::invalid_argument(std::string(what) + " must have n rows and columns col .. col + 5");
    ld = a.shape(1);
    return a.data() + col;
}

// eigen: columns [eigen_col, eigen_col + 4) of a block (read in place); eigen_s1: the reused
// first round in columns [s1_col, s1_col + 4), or s1_col < 0 (then round 1 averages the
// eigen-features too); round 1's rows into columns [rows1_col, rows1_col + 6) of rows1_out.
template <class I>
Out<float> hybrid_averages_impl(In2<float> eigen, int eigen_col, In2<float> eigen_s1, int s1_col, In2<float> xyz,
                                float z_mean, In2<I> neighbors, Mut2<float> rows1_out, int rows1_col, int threads) {
    const std::size_t n = xyz.shape(0);
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (n, 3)");
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per voxel");
    std::size_t eld = 0, stride = 0, ld1 = 0;
    const float* e = four_columns(eigen, eigen_col, n, "eigen", eld);
    const float* s1 = s1_col >= 0 ? four_columns(eigen_s1, s1_col, n, "eigen_s1", stride) : nullptr;
    float* r1 = six_columns(rows1_out, rows1_col, n, "rows1_out", ld1);
    const std::size_t k = neighbors.shape(1);
    overseg::RawVector<float> rows2;
    {
        nb::gil_scoped_release release;
        rows2 = overseg::hybrid_averages<I>(e, eld, s1, stride, xyz.data(), z_mean, n, neighbors.data(), k, r1, ld1,
                                            threads);
    }
    return to_numpy(std::move(rows2), {n, 6});
}

template <class I>
void hybrid_third_round_impl(In2<float> rows1, int rows1_col, In2<float> rows2, In2<float> xyz, float z_mean,
                             float inv_voxel, In2<I> neighbors, std::size_t start, std::size_t stop,
                             Mut2<float> eigen3, int eigen3_col, Mut2<float> steps, int threads) {
    const std::size_t n = xyz.shape(0);
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (n, 3)");
    if (rows1_col < 0 || rows1.shape(0) != n || rows1.shape(1) < static_cast<std::size_t>(rows1_col) + 6)
        throw std::invalid_argument("rows1 must have n rows and columns col .. col + 5");
    if (rows2.shape(0) != n || rows2.shape(1) != 6) throw std::invalid_argument("rows2 must have shape (n, 6)");
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per voxel");
    if (start > stop || stop > n) throw std::invalid_argument("start and stop must satisfy 0 <= start <= stop <= n");
    const std::size_t rows = stop - start;
    if (eigen3_col < 0 || eigen3.shape(0) < rows || eigen3.shape(1) < static_cast<std::size_t>(eigen3_col) + 4)
        throw std::invalid_argument("eigen_out must have stop - start rows and columns col .. col + 3");
    if (steps.shape(0) != 4 || steps.shape(1) < rows)
        throw std::invalid_argument("steps_out must have shape (4, >= stop - start)");
    float* e3 = eigen3.data() + eigen3_col;
    const std::size_t e3_ld = eigen3.shape(1), st_ld = steps.shape(1);
    float* st = steps.data();
    nb::gil_scoped_release release;
    overseg::hybrid_third_round<I>(rows1.data() + rows1_col, rows1.shape(1), rows2.data(), xyz.data(), z_mean,
                                   inv_voxel, n, neighbors.data(), neighbors.shape(1), start, stop, e3, e3_ld, st,
                                   st_ld, threads);
}

}  // namespace

void bind_hybrid_rounds(nb::module_& m) {
    const char* const avg_doc =
        "Rounds 1 and 2 of neighbourhood averaging of [eigen (4), z - z_mean, (z - z_mean)^2] (smooth_rows' "
        "arithmetic), float32: round 1's rows into rows1_out's columns rows1_col .. rows1_col + 5, round 2's rows "
        "returned (n, 6); eigen is read from columns eigen_col .. eigen_col + 3, round 1's eigen lanes from "
        "eigen_s1's columns s1_col .. s1_col + 3 when s1_col >= 0.";
    const char* const third_doc =
        "Round 3 of the averaging for the rows start .. stop - 1 (from rows2): its eigen-features into eigen_out's "
        "columns eigen_col .. eigen_col + 3 (row i - start), and steps_out[:, i - start] = per scale 1 (rows1's "
        "columns rows1_col .. rows1_col + 5, read at those rows only), 3 the height-step arguments ((zc - mean_z) * "
        "inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel, float32.";
    m.def("hybrid_averages", &hybrid_averages_impl<index_t>, "eigen"_a.noconvert(), "eigen_col"_a,
          "eigen_s1"_a.noconvert(), "s1_col"_a, "xyz"_a.noconvert(), "z_mean"_a, "neighbors"_a.noconvert(),
          "rows1_out"_a.noconvert(), "rows1_col"_a, "threads"_a, avg_doc);
    m.def("hybrid_averages_i32", &hybrid_averages_impl<std::int32_t>, "eigen"_a.noconvert(), "eigen_col"_a,
          "eigen_s1"_a.noconvert(), "s1_col"_a, "xyz"_a.noconvert(), "z_mean"_a, "neighbors"_a.noconvert(),
          "rows1_out"_a.noconvert(), "rows1_col"_a, "threads"_a, avg_doc);
    m.def("hybrid_third_round", &hybrid_third_round_impl<index_t>, "rows1"_a.noconvert(), "rows1_col"_a,
          "rows2"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(),
          "start"_a, "stop"_a, "eigen_out"_a.noconvert(), "eigen_col"_a, "steps_out"_a.noconvert(), "threads"_a,
          third_doc);
    m.def("hybrid_third_round_i32", &hybrid_third_round_impl<std::int32_t>, "rows1"_a.noconvert(), "rows1_col"_a,
          "rows2"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(),
          "start"_a, "stop"_a, "eigen_out"_a.noconvert(), "eigen_col"_a, "steps_out"_a.noconvert(), "threads"_a,
          third_doc);
}

}  // namespace overseg_bindings
