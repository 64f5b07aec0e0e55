#include "overseg/features.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace overseg {

void init_features(GeometricFeatures& f, std::size_t n) {
    f.linearity.assign(n, 0.0f);
    f.planarity.assign(n, 0.0f);
    f.scattering.assign(n, 1.0f);
    f.verticality.assign(n, 0.0f);
    f.normals.assign(n * 3, 0.0f);
    f.eigenvalues.assign(n * 3, 0.0f);
}

void features_from_offsets(const double* d, std::size_t m, GeometricFeatures& f, std::size_t i) {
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
    float* nrm = f.normals.data() + i * 3;
    if (!(c.cwiseAbs().maxCoeff() > 0.0)) {  // no extent: documented defaults
        nrm[2] = 1.0f;
        return;
    }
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
    float* ev = f.eigenvalues.data() + i * 3;
    ev[0] = static_cast<float>(l1);
    ev[1] = static_cast<float>(l2);
    ev[2] = static_cast<float>(l3);
    if (!(l1 > 0.0)) {
        nrm[2] = 1.0f;
        return;
    }
    const double s1 = std::sqrt(l1), s2 = std::sqrt(l2), s3 = std::sqrt(l3);
    f.linearity[i] = static_cast<float>((s1 - s2) / s1);
    f.planarity[i] = static_cast<float>((s2 - s3) / s1);
    f.scattering[i] = static_cast<float>(s3 / s1);
    const Eigen::Vector3d u = l1 * v1.cwiseAbs() + l2 * v2.cwiseAbs() + l3 * v3.cwiseAbs();
    const double un = u.norm();
    f.verticality[i] = un > 0.0 ? static_cast<float>(std::abs(u(2)) / un) : 0.0f;
    const double vn = v3.norm();
    if (vn > 0.0) v3 /= vn;
    const bool flip = v3(2) < 0.0 || (v3(2) == 0.0 && (v3(1) < 0.0 || (v3(1) == 0.0 && v3(0) < 0.0)));
    if (flip) v3 = -v3;
    nrm[0] = static_cast<float>(v3(0));
    nrm[1] = static_cast<float>(v3(1));
    nrm[2] = static_cast<float>(v3(2));
}

template <class T, class I>
GeometricFeatures geometric_features(const T* xyz, std::size_t n, const I* neighbors, std::size_t k,
                                     int threads) {
    GeometricFeatures f;
    init_features(f, n);
    if (n == 0) return f;
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<double> d(3 * (k + 1));
        for (std::size_t i = b; i < e; ++i) {
            const double px = static_cast<double>(xyz[i * 3 + 0]);
            const double py = static_cast<double>(xyz[i * 3 + 1]);
            const double pz = static_cast<double>(xyz[i * 3 + 2]);
            // Offsets from p_i (exact zeros for duplicates of p_i); p_i itself first.
            std::size_t m = 1;
            d[0] = d[1] = d[2] = 0.0;
            for (std::size_t j = 0; j < k; ++j) {
                const I v = neighbors[i * k + j];
                if (v < 0 || static_cast<std::size_t>(v) == i) continue;
                if (static_cast<std::size_t>(v) >= n) throw std::invalid_argument("neighbour index out of range");
                const std::size_t q = static_cast<std::size_t>(v);
                d[m * 3 + 0] = static_cast<double>(xyz[q * 3 + 0]) - px;
                d[m * 3 + 1] = static_cast<double>(xyz[q * 3 + 1]) - py;
                d[m * 3 + 2] = static_cast<double>(xyz[q * 3 + 2]) - pz;
                ++m;
            }
            features_from_offsets(d.data(), m, f, i);
        }
    });
    return f;
}

template <class I>
std::vector<float> smooth_rows(const float* values, std::size_t n, std::size_t c, const I* neighbors, std::size_t k,
                               int rounds, int threads) {
    std::vector<float> cur(values, values + n * c);
    if (rounds <= 0 || n == 0 || c == 0) return cur;
    for (std::size_t i = 0; i < n * k; ++i)
        if (neighbors[i] >= static_cast<I>(n)) throw std::invalid_argument("neighbour index out of range");
    std::vector<float> next(n * c);
    for (int r = 0; r < rounds; ++r) {
        parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            std::vector<float> acc(c);
            for (std::size_t i = b; i < e; ++i) {
                std::fill(acc.begin(), acc.end(), 0.0f);
                std::size_t valid = 0;
                for (std::size_t j = 0; j < k; ++j) {
                    const I v = neighbors[i * k + j];
                    if (v < 0) continue;
                    const float* row = cur.data() + static_cast<std::size_t>(v) * c;
                    for (std::size_t a = 0; a < c; ++a) acc[a] += row[a];
                    ++valid;
                }
                const float den = static_cast<float>(valid + 1);
                const float* self = cur.data() + i * c;
                float* o = next.data() + i * c;
                for (std::size_t a = 0; a < c; ++a) o[a] = (acc[a] + self[a]) / den;
            }
        });
        cur.swap(next);
    }
    return cur;
}

#define OVERSEG_GF(T, I) \
    template GeometricFeatures geometric_features<T, I>(const T*, std::size_t, const I*, std::size_t, int);
OVERSEG_GF(float, index_t)
OVERSEG_GF(double, index_t)
OVERSEG_GF(float, std::int32_t)
OVERSEG_GF(double, std::int32_t)
#undef OVERSEG_GF
template std::vector<float> smooth_rows<index_t>(const float*, std::size_t, std::size_t, const index_t*, std::size_t,
                                                 int, int);
template std::vector<float> smooth_rows<std::int32_t>(const float*, std::size_t, std::size_t, const std::int32_t*,
                                                      std::size_t, int, int);

}  // namespace overseg
