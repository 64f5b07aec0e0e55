// Bindings of the geometric feature kernels (overseg/features.hpp).
#include "arrays.hpp"

#include "overseg/features.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

template <class T, class I>
nb::tuple geometric_features_impl(In2<T> xyz, In2<I> neighbors, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per point");
    const std::size_t k = neighbors.shape(1);
    overseg::GeometricFeatures f;
    {
        nb::gil_scoped_release release;
        f = overseg::geometric_features<T, I>(xyz.data(), n, neighbors.data(), k, threads);
    }
    return nb::make_tuple(to_numpy(std::move(f.linearity), {n}), to_numpy(std::move(f.planarity), {n}),
                          to_numpy(std::move(f.scattering), {n}), to_numpy(std::move(f.verticality), {n}),
                          to_numpy(std::move(f.normals), {n, 3}), to_numpy(std::move(f.eigenvalues), {n, 3}));
}

template <class T, class I>
Out<float> geometric_block_impl(In2<T> xyz, In2<I> neighbors, int threads, std::size_t columns) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per point");
    const std::size_t k = neighbors.shape(1);
    overseg::RawVector<float> out;
    {
        nb::gil_scoped_release release;
        out = overseg::geometric_block<T, I>(xyz.data(), n, neighbors.data(), k, threads, columns);
    }
    return to_numpy(std::move(out), {n, columns});
}

// values: (n, c) rows of any row stride (the columns of a wider block: no copy).
template <class I>
Out<float> smooth_rows_impl(Rows<const float> values, In2<I> neighbors, int rounds, int threads) {
    const std::size_t n = values.shape(0), c = values.shape(1);
    std::size_t ld = 0;
    const float* v = rows_of(values, n, c, "values", ld);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per value row");
    const std::size_t k = neighbors.shape(1);
    overseg::RawVector<float> out;
    {
        nb::gil_scoped_release release;
        overseg::resize_big(out, n * c);  // written in full by the kernel
        overseg::smooth_rows_into<I>(v, n, c, ld, neighbors.data(), k, rounds, nullptr, out.data(), c, threads);
    }
    return to_numpy(std::move(out), {n, c});
}

// The last round times scale (c,) written into out (n, c), rows of any row stride (columns
// of the caller's descriptor array); out may not overlap values.
template <class I>
void smooth_rows_into_impl(Rows<const float> values, In2<I> neighbors, int rounds, In1<float> scale,
                           Rows<float> out, int threads) {
    const std::size_t n = values.shape(0), c = values.shape(1);
    std::size_t ld = 0, ld_out = 0;
    const float* v = rows_of(values, n, c, "values", ld);
    float* o = rows_of(out, n, c, "out", ld_out);
    if (neighbors.shape(0) != n) throw std::invalid_argument("neighbors must have one row per value row");
    if (scale.shape(0) != c) throw std::invalid_argument("scale must have one value per column");
    if (n && c) {
        const float* v_end = v + (n - 1) * ld + c;
        const float* o_end = o + (n - 1) * ld_out + c;
        if (o < v_end && v < o_end) throw std::invalid_argument("out must not overlap values");
    }
    const std::size_t k = neighbors.shape(1);
    nb::gil_scoped_release release;
    overseg::smooth_rows_into<I>(v, n, c, ld, neighbors.data(), k, rounds, scale.data(), o, ld_out, threads);
}

}  // namespace

void bind_features(nb::module_& m) {
    const char* const geometric_features_doc =
        "Covariance features of each point's neighbourhood: (linearity, planarity, scattering, verticality (n,), "
        "normals (n, 3), eigenvalues (n, 3)), float32.";
    const char* const smooth_rows_doc =
        "`rounds` passes of out[i] = (v[i] + sum of v[j] over the valid neighbours j) / (valid + 1): (n, c) "
        "float32; values: rows of any row stride.";
    // The four (coordinate dtype, index dtype) variants of an (xyz, neighbors, threads, ...) kernel
    // (the arguments after threads as nb::arg values).
#define OVERSEG_DEF_TABLE_KERNEL(name, impl, doc, ...)                                                        \
    m.def(name "_f32", &impl<float, index_t>, "xyz"_a.noconvert(), "neighbors"_a.noconvert(), "threads"_a,      \
          ##__VA_ARGS__, doc);                                                                                 \
    m.def(name "_f64", &impl<double, index_t>, "xyz"_a.noconvert(), "neighbors"_a.noconvert(), "threads"_a,     \
          ##__VA_ARGS__, doc);                                                                                 \
    m.def(name "_f32_i32", &impl<float, std::int32_t>, "xyz"_a.noconvert(), "neighbors"_a.noconvert(),          \
          "threads"_a, ##__VA_ARGS__, doc);                                                                    \
    m.def(name "_f64_i32", &impl<double, std::int32_t>, "xyz"_a.noconvert(), "neighbors"_a.noconvert(),         \
          "threads"_a, ##__VA_ARGS__, doc)
    OVERSEG_DEF_TABLE_KERNEL("geometric_features", geometric_features_impl, geometric_features_doc);
    const char* const geometric_block_doc =
        "Descriptor block (n, 7) float32 [linearity, planarity, scattering, verticality, |normal| (3)] of each "
        "point's neighbourhood (columns=4: the first four only): the values of geometric_features in one array.";
    OVERSEG_DEF_TABLE_KERNEL("geometric_block", geometric_block_impl, geometric_block_doc,
                             "columns"_a = overseg::kBlockColumns);
#undef OVERSEG_DEF_TABLE_KERNEL
    m.def("smooth_rows", &smooth_rows_impl<index_t>, "values"_a.noconvert(), "neighbors"_a.noconvert(), "rounds"_a,
          "threads"_a, smooth_rows_doc);
    m.def("smooth_rows_i32", &smooth_rows_impl<std::int32_t>, "values"_a.noconvert(), "neighbors"_a.noconvert(),
          "rounds"_a, "threads"_a, smooth_rows_doc);
    const char* const smooth_rows_into_doc =
        "smooth_rows with its last round times scale (c,) written into out (n, c): values and out rows of any row "
        "stride (columns of wider arrays), not overlapping.";
    m.def("smooth_rows_into", &smooth_rows_into_impl<index_t>, "values"_a.noconvert(), "neighbors"_a.noconvert(),
          "rounds"_a, "scale"_a.noconvert(), "out"_a.noconvert(), "threads"_a, smooth_rows_into_doc);
    m.def("smooth_rows_into_i32", &smooth_rows_into_impl<std::int32_t>, "values"_a.noconvert(),
          "neighbors"_a.noconvert(), "rounds"_a, "scale"_a.noconvert(), "out"_a.noconvert(), "threads"_a,
          smooth_rows_into_doc);
}

}  // namespace overseg_bindings
