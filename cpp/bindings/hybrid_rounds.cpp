// Bindings of the hybrid encoder's neighbourhood averages (overseg/hybrid_rounds.hpp).
#include "arrays.hpp"

#include "overseg/hybrid_rounds.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

template <class T>
using Mut2 = nb::ndarray<T, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

// eigen, eigen_s1 (n, 4) and rows1_out (n, 6): rows of any row stride, read / written in
// place (columns of the caller's arrays); eigen_s1 with 0 rows: none (round 1 averages the
// eigen-features too).
template <class I>
Out<float> hybrid_averages_impl(Rows<const float> eigen, Rows<const float> eigen_s1, In2<float> xyz, float z_mean,
                                In2<I> neighbors, Rows<float> rows1_out, int threads) {
    const std::size_t n = xyz.shape(0);
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (n, 3)");
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per voxel");
    std::size_t eld = 0, stride = 0, ld1 = 0;
    const float* e = rows_of(eigen, n, 4, "eigen", eld);
    const float* s1 = eigen_s1.shape(0) == 0 && n > 0 ? nullptr : rows_of(eigen_s1, n, 4, "eigen_s1", stride);
    float* r1 = rows_of(rows1_out, n, 6, "rows1_out", ld1);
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
void hybrid_third_round_impl(Rows<const float> rows1, In2<float> rows2, In2<float> xyz, float z_mean,
                             float inv_voxel, In2<I> neighbors, std::size_t start, std::size_t stop,
                             Mut2<float> eigen3, int eigen3_col, Mut2<float> steps, int threads) {
    const std::size_t n = xyz.shape(0);
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (n, 3)");
    std::size_t ld1 = 0;
    const float* r1 = rows_of(rows1, n, 6, "rows1", ld1);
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
    overseg::hybrid_third_round<I>(r1, ld1, rows2.data(), xyz.data(), z_mean,
                                   inv_voxel, n, neighbors.data(), neighbors.shape(1), start, stop, e3, e3_ld, st,
                                   st_ld, threads);
}

}  // namespace

void bind_hybrid_rounds(nb::module_& m) {
    const char* const avg_doc =
        "Rounds 1 and 2 of neighbourhood averaging of [eigen (4), z - z_mean, (z - z_mean)^2] (smooth_rows' "
        "arithmetic), float32: round 1's rows into rows1_out (n, 6), round 2's rows returned (n, 6); round 1's "
        "eigen lanes from eigen_s1 (n, 4) unless it has 0 rows. eigen, eigen_s1, rows1_out: rows of any row "
        "stride (columns of wider arrays, in place).";
    const char* const third_doc =
        "Round 3 of the averaging for the rows start .. stop - 1 (from rows2): its eigen-features into eigen_out's "
        "columns eigen_col .. eigen_col + 3 (row i - start), and steps_out[:, i - start] = per scale 1 (rows1 (n, 6), "
        "any row stride, read at those rows only), 3 the height-step arguments ((zc - mean_z) * "
        "inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel, float32.";
    m.def("hybrid_averages", &hybrid_averages_impl<index_t>, "eigen"_a.noconvert(),
          "eigen_s1"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "neighbors"_a.noconvert(),
          "rows1_out"_a.noconvert(), "threads"_a, avg_doc);
    m.def("hybrid_averages_i32", &hybrid_averages_impl<std::int32_t>, "eigen"_a.noconvert(),
          "eigen_s1"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "neighbors"_a.noconvert(),
          "rows1_out"_a.noconvert(), "threads"_a, avg_doc);
    m.def("hybrid_third_round", &hybrid_third_round_impl<index_t>, "rows1"_a.noconvert(),
          "rows2"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(),
          "start"_a, "stop"_a, "eigen_out"_a.noconvert(), "eigen_col"_a, "steps_out"_a.noconvert(), "threads"_a,
          third_doc);
    m.def("hybrid_third_round_i32", &hybrid_third_round_impl<std::int32_t>, "rows1"_a.noconvert(),
          "rows2"_a.noconvert(), "xyz"_a.noconvert(), "z_mean"_a, "inv_voxel"_a, "neighbors"_a.noconvert(),
          "start"_a, "stop"_a, "eigen_out"_a.noconvert(), "eigen_col"_a, "steps_out"_a.noconvert(), "threads"_a,
          third_doc);
}

}  // namespace overseg_bindings
