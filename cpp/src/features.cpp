#include "overseg/features.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "overseg/prefetch.hpp"

namespace overseg {

namespace {
constexpr std::size_t kAhead = 2;  // rows ahead whose neighbours are prefetched
}  // namespace

void init_features(GeometricFeatures& f, std::size_t n, int threads) {
    assign_big_parallel(f.linearity, n, 0.0f, threads);
    assign_big_parallel(f.planarity, n, 0.0f, threads);
    assign_big_parallel(f.scattering, n, 1.0f, threads);
    assign_big_parallel(f.verticality, n, 0.0f, threads);
    assign_big_parallel(f.normals, n * 3, 0.0f, threads);
    assign_big_parallel(f.eigenvalues, n * 3, 0.0f, threads);
}

namespace {

// The features of one neighbourhood, before they are stored.
struct FeatureRow {
    float linearity = 0.0f, planarity = 0.0f, scattering = 1.0f, verticality = 0.0f;
    float normal[3] = {0.0f, 0.0f, 1.0f};
    float eigenvalues[3] = {0.0f, 0.0f, 0.0f};
};

FeatureRow feature_row(const double* d, std::size_t m) {
    FeatureRow r;
    double mean[3] = {0.0, 0.0, 0.0};
    for (std::size_t j = 1; j < m; ++j)
        for (int a = 0; a < 3; ++a) mean[a] += d[j * 3 + a];
    for (int a = 0; a < 3; ++a) mean[a] /= static_cast<double>(m);
    Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
    for (std::size_t j = 0; j < m; ++j) {
        const double x = d[j * 3 + 0] - mean[0];
        const double y = d[j * 3 + 1] - mean[1];
        const double z = d[j * 3 + 2] - mean[2];
        c(0, 0) += x * x;
        c(0, 1) += x * y;
        c(0, 2) += x * z;
        c(1, 1) += y * y;
        c(1, 2) += y * z;
        c(2, 2) += z * z;
    }
    c(1, 0) = c(0, 1);
    c(2, 0) = c(0, 2);
    c(2, 1) = c(1, 2);
    c /= static_cast<double>(m);
    if (!(c.cwiseAbs().maxCoeff() > 0.0)) return r;  // no extent: documented defaults
    // Closed-form solve (~4x faster than the QR iterations); its eigenvalues carry an absolute
    // error of ~1e-8 l1 (a near-double root of the cubic), so nearly degenerate
    // neighbourhoods (lines, flat planes: l3 or l2 - l3 below 1e-4 l1) are solved again iteratively.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
    es.computeDirect(c, Eigen::ComputeEigenvectors);
    {
        const auto& w = es.eigenvalues();
        const double tol = 1e-4 * std::abs(w(2));
        if (!(w(0) > tol) || !(w(1) - w(0) > tol) || !(w(2) - w(1) > tol)) es.compute(c, Eigen::ComputeEigenvectors);
    }
    // Eigen returns ascending eigenvalues.
    const double l1 = std::max(es.eigenvalues()(2), 0.0);
    const double l2 = std::max(es.eigenvalues()(1), 0.0);
    const double l3 = std::max(es.eigenvalues()(0), 0.0);
    const Eigen::Vector3d v1 = es.eigenvectors().col(2);
    const Eigen::Vector3d v2 = es.eigenvectors().col(1);
    Eigen::Vector3d v3 = es.eigenvectors().col(0);
    r.eigenvalues[0] = static_cast<float>(l1);
    r.eigenvalues[1] = static_cast<float>(l2);
    r.eigenvalues[2] = static_cast<float>(l3);
    if (!(l1 > 0.0)) return r;
    const double s1 = std::sqrt(l1), s2 = std::sqrt(l2), s3 = std::sqrt(l3);
    r.linearity = static_cast<float>((s1 - s2) / s1);
    r.planarity = static_cast<float>((s2 - s3) / s1);
    r.scattering = static_cast<float>(s3 / s1);
    const Eigen::Vector3d u = l1 * v1.cwiseAbs() + l2 * v2.cwiseAbs() + l3 * v3.cwiseAbs();
    const double un = u.norm();
    r.verticality = un > 0.0 ? static_cast<float>(std::abs(u(2)) / un) : 0.0f;
    const double vn = v3.norm();
    if (vn > 0.0) v3 /= vn;
    const bool flip = v3(2) < 0.0 || (v3(2) == 0.0 && (v3(1) < 0.0 || (v3(1) == 0.0 && v3(0) < 0.0)));
    if (flip) v3 = -v3;
    r.normal[0] = static_cast<float>(v3(0));
    r.normal[1] = static_cast<float>(v3(1));
    r.normal[2] = static_cast<float>(v3(2));
    return r;
}

// Offsets of row i's neighbourhood from p_i (exact zeros for duplicates of p_i), p_i itself
// first, the valid neighbours in table order; returns their count m (>= 1).
template <class T, class I>
inline std::size_t row_offsets(const T* xyz, std::size_t n, const I* row, std::size_t k, std::size_t i, double* d) {
    const double px = static_cast<double>(xyz[i * 3 + 0]);
    const double py = static_cast<double>(xyz[i * 3 + 1]);
    const double pz = static_cast<double>(xyz[i * 3 + 2]);
    std::size_t m = 1;
    d[0] = d[1] = d[2] = 0.0;
    for (std::size_t j = 0; j < k; ++j) {
        const I v = row[j];
        if (v < 0 || static_cast<std::size_t>(v) == i) continue;
        if (static_cast<std::size_t>(v) >= n) throw std::invalid_argument("neighbour index out of range");
        const std::size_t q = static_cast<std::size_t>(v);
        d[m * 3 + 0] = static_cast<double>(xyz[q * 3 + 0]) - px;
        d[m * 3 + 1] = static_cast<double>(xyz[q * 3 + 1]) - py;
        d[m * 3 + 2] = static_cast<double>(xyz[q * 3 + 2]) - pz;
        ++m;
    }
    return m;
}

}  // namespace

void features_from_offsets(const double* d, std::size_t m, GeometricFeatures& f, std::size_t i) {
    const FeatureRow r = feature_row(d, m);
    f.linearity[i] = r.linearity;
    f.planarity[i] = r.planarity;
    f.scattering[i] = r.scattering;
    f.verticality[i] = r.verticality;
    for (int a = 0; a < 3; ++a) {
        f.normals[i * 3 + a] = r.normal[a];
        f.eigenvalues[i * 3 + a] = r.eigenvalues[a];
    }
}

namespace {

// store(i, d, m) for every row i with the offsets d (m of them) of its neighbourhood, rows
// split over the threads (per-row results: the same for any split).
template <class T, class I, class Store>
void for_each_neighbourhood(const T* xyz, std::size_t n, const I* neighbors, std::size_t k, int threads,
                            Store&& store) {
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<double> d(3 * (k + 1));
        for (std::size_t i = b; i < e; ++i) {
            if (i + kAhead < e) prefetch_rows(xyz, 3, n, neighbors + (i + kAhead) * k, k);
            store(i, d.data(), row_offsets(xyz, n, neighbors + i * k, k, i, d.data()));
        }
    });
}

}  // namespace

template <class T, class I>
GeometricFeatures geometric_features(const T* xyz, std::size_t n, const I* neighbors, std::size_t k,
                                     int threads) {
    GeometricFeatures f;
    init_features(f, n, threads);
    for_each_neighbourhood(xyz, n, neighbors, k, threads, [&](std::size_t i, const double* d, std::size_t m) {
        features_from_offsets(d, m, f, i);
    });
    return f;
}

template <class T, class I>
RawVector<float> geometric_block(const T* xyz, std::size_t n, const I* neighbors, std::size_t k, int threads,
                                 std::size_t columns) {
    require(columns == kBlockColumns || columns == 4, "geometric_block: columns must be 4 or 7");
    RawVector<float> out;  // every row written below
    resize_big(out, n * columns);
    const bool normals = columns == kBlockColumns;
    for_each_neighbourhood(xyz, n, neighbors, k, threads, [&](std::size_t i, const double* d, std::size_t m) {
        const FeatureRow r = feature_row(d, m);
        float* o = out.data() + i * columns;
        o[0] = r.linearity;
        o[1] = r.planarity;
        o[2] = r.scattering;
        o[3] = r.verticality;
        if (normals)
            for (int a = 0; a < 3; ++a) o[4 + a] = std::fabs(r.normal[a]);
    });
    return out;
}

namespace {

// One averaging round: out_i = (in_i + sum of in_j over valid neighbours j) / (valid + 1),
// times scale[a] when scale is given. Rows of any stride (in: in_stride, out: out_stride).
// C > 0: the column count as a constant (unrolled); C == 0: c at run time.
template <std::size_t C, class I>
void smooth_round(const float* in, std::size_t in_stride, float* out, std::size_t out_stride, const float* scale,
                  std::size_t n, std::size_t c, const I* neighbors, std::size_t k, int threads) {
    if (C) c = C;
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<float> acc_buf(C ? 0 : c);
        float acc_fixed[C ? C : 1];
        float* acc = C ? acc_fixed : acc_buf.data();
        for (std::size_t i = b; i < e; ++i) {
            for (std::size_t a = 0; a < c; ++a) acc[a] = 0.0f;
            std::size_t valid = 0;
            const I* row_nb = neighbors + i * k;
            for (std::size_t j = 0; j < k; ++j) {
                const I v = row_nb[j];
                if (v < 0) continue;
                if (static_cast<std::size_t>(v) >= n) throw std::invalid_argument("neighbour index out of range");
                const float* row = in + static_cast<std::size_t>(v) * in_stride;
                for (std::size_t a = 0; a < c; ++a) acc[a] += row[a];
                ++valid;
            }
            const float den = static_cast<float>(valid + 1);
            const float* self = in + i * in_stride;
            float* o = out + i * out_stride;
            if (scale) {
                for (std::size_t a = 0; a < c; ++a) {
                    const float mean = (acc[a] + self[a]) / den;  // rounded to float before the product
                    o[a] = mean * scale[a];
                }
            } else {
                for (std::size_t a = 0; a < c; ++a) o[a] = (acc[a] + self[a]) / den;
            }
        }
    });
}

template <class I>
auto pick_round(std::size_t c) {
    return c == kBlockColumns ? &smooth_round<kBlockColumns, I>
           : c == 4           ? &smooth_round<4, I>
           : c == 3           ? &smooth_round<3, I>
                              : &smooth_round<0, I>;
}

}  // namespace

template <class I>
void smooth_rows_into(const float* values, std::size_t n, std::size_t c, std::size_t in_stride, const I* neighbors,
                      std::size_t k, int rounds, const float* scale, float* out, std::size_t out_stride, int threads) {
    if (n == 0 || c == 0) return;
    if (rounds <= 0) {
        parallel_for(n, n < 65536 ? 1 : threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t i = b; i < e; ++i)
                for (std::size_t a = 0; a < c; ++a)
                    out[i * out_stride + a] = scale ? values[i * in_stride + a] * scale[a] : values[i * in_stride + a];
        });
        return;
    }
    const auto round = pick_round<I>(c);
    // rounds - 1 passes into (n, c) buffers (first touched by the threads), the last into out
    RawVector<float> cur, next;
    const float* src = values;
    std::size_t src_stride = in_stride;
    for (int r = 1; r < rounds; ++r) {
        resize_big(next, n * c);
        round(src, src_stride, next.data(), c, nullptr, n, c, neighbors, k, threads);
        cur.swap(next);
        src = cur.data();
        src_stride = c;
    }
    round(src, src_stride, out, out_stride, scale, n, c, neighbors, k, threads);
}

template <class I>
RawVector<float> smooth_rows(const float* values, std::size_t n, std::size_t c, const I* neighbors, std::size_t k,
                             int rounds, int threads) {
    RawVector<float> out;
    resize_big(out, n * c);  // written in full by the last round (or the copy of rounds == 0)
    smooth_rows_into(values, n, c, c, neighbors, k, rounds, nullptr, out.data(), c, threads);
    return out;
}

#define OVERSEG_GF(T, I) \
    template GeometricFeatures geometric_features<T, I>(const T*, std::size_t, const I*, std::size_t, int);
OVERSEG_GF(float, index_t)
OVERSEG_GF(double, index_t)
OVERSEG_GF(float, std::int32_t)
OVERSEG_GF(double, std::int32_t)
#undef OVERSEG_GF
#define OVERSEG_GB(T, I) \
    template RawVector<float> geometric_block<T, I>(const T*, std::size_t, const I*, std::size_t, int, std::size_t);
OVERSEG_GB(float, index_t)
OVERSEG_GB(double, index_t)
OVERSEG_GB(float, std::int32_t)
OVERSEG_GB(double, std::int32_t)
#undef OVERSEG_GB
template RawVector<float> smooth_rows<index_t>(const float*, std::size_t, std::size_t, const index_t*, std::size_t,
                                               int, int);
template RawVector<float> smooth_rows<std::int32_t>(const float*, std::size_t, std::size_t, const std::int32_t*,
                                                    std::size_t, int, int);
#define OVERSEG_SRI(I)                                                                                           \
    template void smooth_rows_into<I>(const float*, std::size_t, std::size_t, std::size_t, const I*, std::size_t, \
                                      int, const float*, float*, std::size_t, int);
OVERSEG_SRI(index_t)
OVERSEG_SRI(std::int32_t)
#undef OVERSEG_SRI

}  // namespace overseg
