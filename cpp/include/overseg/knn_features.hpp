// Fused kNN + geometric features (knn_graph with features): the covariance features of a
// row are computed as soon as the row's neighbours are final, instead of a second pass of
// N x k random reads over the finished table. Grid queries read the coordinates of the
// candidates they just scanned (in cell order, still in cache) when the stored coordinates
// are the input's (float32, no origin); rows finished on the kd-tree, and float64 input
// recentred on an origin, gather from xyz by id. Either way the offsets are formed in
// double relative to p_i, p_i first and the neighbours in table order, and go through
// features_from_offsets, the kernel of geometric_features: the result equals
// geometric_features(xyz, table) bit for bit. O(k) per row on top of the query.
#pragma once

#include <cstdint>

#include "overseg/features.hpp"
#include "overseg/knn_rows.hpp"

namespace overseg {
namespace knn_detail {

// Row i from its final neighbour list (buf: k entries sorted by (d2, id), kNoId at the end).
template <class T>
struct FeatureSink {
    GeometricFeatures* f = nullptr;
    const T* xyz = nullptr;  // set: gather from the input by id
    std::size_t k = 0;
    void row(std::uint32_t self, const Cand* buf, double* d) const {
        const double px = static_cast<double>(xyz[std::size_t(self) * 3 + 0]);
        const double py = static_cast<double>(xyz[std::size_t(self) * 3 + 1]);
        const double pz = static_cast<double>(xyz[std::size_t(self) * 3 + 2]);
        std::size_t m = 1;
        d[0] = d[1] = d[2] = 0.0;
        for (std::size_t j = 0; j < k && buf[j].id != kNoId; ++j, ++m) {
            const std::size_t q = buf[j].id;
            d[m * 3 + 0] = static_cast<double>(xyz[q * 3 + 0]) - px;
            d[m * 3 + 1] = static_cast<double>(xyz[q * 3 + 1]) - py;
            d[m * 3 + 2] = static_cast<double>(xyz[q * 3 + 2]) - pz;
        }
        features_from_offsets(d, m, *f, self);
    }
    // xs, ys, zs: the stored coordinates in the order of Cand::pos (the grid's cell order);
    // s: the query's own position there.
    void row_sorted(const T* xs, const T* ys, const T* zs, std::uint32_t s, std::uint32_t self, const Cand* buf,
                    double* d) const {
        const double px = static_cast<double>(xs[s]);
        const double py = static_cast<double>(ys[s]);
        const double pz = static_cast<double>(zs[s]);
        std::size_t m = 1;
        d[0] = d[1] = d[2] = 0.0;
        for (std::size_t j = 0; j < k && buf[j].id != kNoId; ++j, ++m) {
            const std::uint32_t q = buf[j].pos;
            d[m * 3 + 0] = static_cast<double>(xs[q]) - px;
            d[m * 3 + 1] = static_cast<double>(ys[q]) - py;
            d[m * 3 + 2] = static_cast<double>(zs[q]) - pz;
        }
        features_from_offsets(d, m, *f, self);
    }
};

}  // namespace knn_detail
}  // namespace overseg
