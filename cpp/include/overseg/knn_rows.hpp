// Shared pieces of the kNN kernels (kd-tree, grid, fused features): the candidate order and
// the output rows. A query keeps its k best candidates sorted under the total order
// (d^2, id): squared distance first, ties broken by the smaller point id, so that the top k
// is unique and every algorithm, tree or grid shape and thread count returns the same
// table. Distances are computed in double from the stored coordinates (float32 input is
// stored exactly; float64 input is recentred on `origin` in double), always as
// dx*dx + dy*dy + dz*dz in that order. Rows are written as int64 or int32 ids (-1 padding)
// and optional float32 distances (+inf padding). Insertion into a row costs O(k).
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

#include "overseg/common.hpp"
#include "overseg/neighbors.hpp"
#include "overseg/prefetch.hpp"

namespace overseg {
namespace knn_detail {

constexpr std::uint32_t kNoId = 0xFFFFFFFFu;

// Coordinate a of point i as stored by the kernels: float32 input as is, float64 input
// recentred on origin in double.
template <class T>
inline T stored(const T* xyz, std::size_t i, int a, const double* origin) {
    return origin ? static_cast<T>(static_cast<double>(xyz[i * 3 + a]) - origin[a]) : xyz[i * 3 + a];
}

// One candidate neighbour of a query.
struct Cand {
    double d2;
    std::uint32_t id;
    std::uint32_t pos = 0;  // grid: the point's position in cell order (fused features)
};

// (d2, id) < (w.d2, w.id)
inline bool better(double d2, std::uint32_t id, const Cand& w) {
    return d2 < w.d2 || (d2 == w.d2 && id < w.id);
}

// Inserts (d2, id) into buf (k entries sorted by (d2, id)), dropping the last entry.
inline void insert_cand(Cand* buf, std::size_t k, double d2, std::uint32_t id, std::uint32_t at) {
    std::size_t pos = k - 1;
    while (pos > 0 && better(d2, id, buf[pos - 1])) {
        buf[pos] = buf[pos - 1];
        --pos;
    }
    buf[pos] = Cand{d2, id, at};
}

// One output row from a finished candidate list.
template <class I>
inline void write_row(const Cand* buf, std::size_t k, I* oi, float* od) {
    for (std::size_t j = 0; j < k; ++j) {
        const bool none = buf[j].id == kNoId;
        oi[j] = none ? I(-1) : static_cast<I>(buf[j].id);
        if (od) od[j] = none ? std::numeric_limits<float>::infinity() : static_cast<float>(std::sqrt(buf[j].d2));
    }
}

// Output rows of a KnnResult: int64 or int32 indices, distances optional.
struct RowWriter {
    index_t* i64 = nullptr;
    std::int32_t* i32 = nullptr;
    float* dist = nullptr;
    std::size_t k = 0;
    void operator()(std::size_t row, const Cand* buf) const {
        float* od = dist ? dist + row * k : nullptr;
        if (i32)
            write_row(buf, k, i32 + row * k, od);
        else
            write_row(buf, k, i64 + row * k, od);
    }
    // Asks for the cache lines of a row written soon (rows are written in the grid's
    // cell order, scattered over the table): a hint only, the row is unchanged.
    void prefetch(std::size_t row) const {
        const char* p = i32 ? reinterpret_cast<const char*>(i32 + row * k) : reinterpret_cast<const char*>(i64 + row * k);
        const std::size_t bytes = k * (i32 ? sizeof(std::int32_t) : sizeof(index_t));
        prefetch_write(p);
        prefetch_write(p + bytes - 1);
        if (dist) {
            prefetch_write(dist + row * k);
            prefetch_write(dist + row * k + k - 1);
        }
    }
};

// The table filled with its padding by the threads (the first touch of the fresh rows spread
// over them), before the queries write the rows.
inline RowWriter make_result(KnnResult& r, std::size_t n, std::size_t k, const KnnOptions& opt, int threads) {
    RowWriter w;
    w.k = k;
    if (opt.int32) {
        require(n <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()),
                "int32 indices need fewer than 2^31 points");
        assign_big_parallel(r.indices32, n * k, -1, threads);
        w.i32 = r.indices32.data();
    } else {
        assign_big_parallel(r.indices, n * k, -1, threads);
        w.i64 = r.indices.data();
    }
    if (opt.distances) {
        assign_big_parallel(r.distances, n * k, std::numeric_limits<float>::infinity(), threads);
        w.dist = r.distances.data();
    }
    return w;
}

inline void check_args(std::size_t n, std::size_t k, double max_radius) {
    require(k > 0, "k must be positive");
    require(!(max_radius < 0) && !std::isnan(max_radius), "max_radius must be >= 0");
    require(n < static_cast<std::size_t>(kNoId), "knn supports at most 2^32 - 2 points");
}

inline double radius_sq(double max_radius) {
    return std::isinf(max_radius) ? std::numeric_limits<double>::infinity() : max_radius * max_radius;
}

}  // namespace knn_detail
}  // namespace overseg
