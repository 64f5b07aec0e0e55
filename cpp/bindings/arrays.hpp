// Array plumbing shared by the binding files (the only files that include nanobind). Each
// binding takes C-contiguous CPU arrays without conversion (ops.py converts and validates),
// releases the GIL for the whole kernel, and hands result vectors to numpy without a copy.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cstddef>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "overseg/common.hpp"

namespace overseg_bindings {

namespace nb = nanobind;
using overseg::index_t;

template <class T>
using In1 = nb::ndarray<const T, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
template <class T>
using In2 = nb::ndarray<const T, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
template <class T>
using In3 = nb::ndarray<const T, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
template <class T>
using Out = nb::ndarray<nb::numpy, T>;
// (n, width) rows of any row stride (e.g. columns of a wider array), the columns contiguous
template <class T>
using Rows = nb::ndarray<T, nb::ndim<2>, nb::device::cpu>;

// The first value and the row stride (in values) of an (n, width) array of rows.
template <class T>
T* rows_of(Rows<T>& a, std::size_t n, std::size_t width, const char* what, std::size_t& ld) {
    if (a.shape(0) != n || a.shape(1) != width)
        throw std::invalid_argument(std::string(what) + " must have shape (n, " + std::to_string(width) + ")");
    // the columns are read as contiguous values in every row, a single row too
    const bool columns = n == 0 || width <= 1 || a.stride(1) == 1;
    if (!columns || (n > 1 && a.stride(0) < static_cast<std::int64_t>(width)))
        throw std::invalid_argument(std::string(what) + " must have contiguous columns and a row stride >= " +
                                    std::to_string(width));
    ld = n > 1 ? static_cast<std::size_t>(a.stride(0)) : width;
    return a.data();
}

// Moves a vector onto the heap and lends its buffer to numpy; the capsule frees it.
template <class T, class A>
Out<T> to_numpy(std::vector<T, A>&& v, std::initializer_list<std::size_t> shape) {
    auto* owner = new std::vector<T, A>(std::move(v));
    nb::capsule del(owner, [](void* p) noexcept { delete static_cast<std::vector<T, A>*>(p); });
    std::vector<std::size_t> s(shape);
    return Out<T>(owner->data(), s.size(), s.data(), del);
}

// An optional 3-value origin (None: no recentring); returns whether one was given.
bool read_origin(nb::object origin_obj, double origin[3]);

// One register function per kernel family (one binding file each), called in this order.
void bind_voxel(nb::module_& m);
void bind_neighbors(nb::module_& m);
void bind_bev(nb::module_& m);
void bind_regions(nb::module_& m);
void bind_cluster(nb::module_& m);
void bind_serialize(nb::module_& m);
void bind_sparse(nb::module_& m);
void bind_features(nb::module_& m);
void bind_metrics(nb::module_& m);
void bind_baselines(nb::module_& m);
void bind_hybrid_rounds(nb::module_& m);
void bind_laz(nb::module_& m);

}  // namespace overseg_bindings
