#include "overseg/hybrid_rounds.hpp"

#include <cmath>
#include <stdexcept>

#include "overseg/prefetch.hpp"

namespace overseg {

namespace {

constexpr std::size_t kW = 6;      // lanes of a stored row: 4 eigen-features, zc, zc^2
constexpr std::size_t kAhead = 2;  // rows ahead whose neighbours are prefetched

// numpy.maximum(v, 0) in float32: +0 for -0, NaN kept
inline float max0(float v) { return (std::isnan(v) || v > 0.0f) ? v : 0.0f; }

// The height-step arguments of row i at one scale (mean zc and zc^2 of the average).
inline void write_steps(float* steps, std::size_t n, std::size_t scale, std::size_t i, float zc, float mz,
                        float mz2, float inv_voxel) {
    const float d = zc - mz;
    const float dv = d * inv_voxel;
    steps[(2 * scale) * n + i] = dv / 4.0f;
    const float sq = mz * mz;
    const float var = mz2 - sq;
    const float spread = std::sqrt(max0(var));
    steps[(2 * scale + 1) * n + i] = spread * inv_voxel;
}

template <class I>
inline std::size_t checked(I v, std::size_t n) {
    if (static_cast<std::size_t>(v) >= n) throw std::invalid_argument("neighbour index out of range");
    return static_cast<std::size_t>(v);
}

// Round 1: rows [eigen, zc, zc^2] (eigen lanes copied from eigen_s1 when given) into s1.
template <class I>
void first_round(const float* eigen, const float* eigen_s1, std::size_t s1_stride, const float* xyz, float z_mean,
                 float inv_voxel, std::size_t n, const I* neighbors, std::size_t k, float* s1, float* eigen1,
                 float* steps, int threads) {
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const I* row_nb = neighbors + i * k;
            if (i + kAhead < e) {
                prefetch_rows(xyz, 3, n, row_nb + kAhead * k, k);
                if (!eigen_s1) prefetch_rows(eigen, 4, n, row_nb + kAhead * k, k);
            }
            float acc[6] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
            std::size_t valid = 0;
            for (std::size_t j = 0; j < k; ++j) {
                const I v = row_nb[j];
                if (v < 0) continue;
                const std::size_t q = checked(v, n);
                if (!eigen_s1)
                    for (std::size_t a = 0; a < 4; ++a) acc[a] += eigen[q * 4 + a];
                const float zc = xyz[q * 3 + 2] - z_mean;
                const float zz = zc * zc;
                acc[4] += zc;
                acc[5] += zz;
                ++valid;
            }
            const float den = static_cast<float>(valid + 1);
            float* o = s1 + i * kW;
            if (eigen_s1) {
                for (std::size_t a = 0; a < 4; ++a) o[a] = eigen_s1[i * s1_stride + a];
            } else {
                for (std::size_t a = 0; a < 4; ++a) o[a] = (acc[a] + eigen[i * 4 + a]) / den;
            }
            const float zc = xyz[i * 3 + 2] - z_mean;
            const float zz = zc * zc;
            o[4] = (acc[4] + zc) / den;
            o[5] = (acc[5] + zz) / den;
            if (eigen1)
                for (std::size_t a = 0; a < 4; ++a) eigen1[i * 4 + a] = o[a];
            write_steps(steps, n, 0, i, zc, o[4], o[5], inv_voxel);
        }
    });
}

// Rounds 2 and 3 over the 6-lane rows: sink(i, averaged row).
template <class I, class Sink>
void next_round(const float* in, std::size_t n, const I* neighbors, std::size_t k, int threads, Sink&& sink) {
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const I* row_nb = neighbors + i * k;
            if (i + kAhead < e) prefetch_rows(in, kW, n, row_nb + kAhead * k, k);
            float acc[kW] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
            std::size_t valid = 0;
            for (std::size_t j = 0; j < k; ++j) {
                const I v = row_nb[j];
                if (v < 0) continue;
                const float* row = in + checked(v, n) * kW;
                for (std::size_t a = 0; a < kW; ++a) acc[a] += row[a];
                ++valid;
            }
            const float den = static_cast<float>(valid + 1);
            const float* self = in + i * kW;
            float o[kW];
            for (std::size_t a = 0; a < kW; ++a) o[a] = (acc[a] + self[a]) / den;
            sink(i, o);
        }
    });
}

}  // namespace

template <class I>
HybridRounds hybrid_rounds(const float* eigen, const float* eigen_s1, std::size_t s1_stride, const float* xyz,
                           float z_mean, float inv_voxel, std::size_t n, const I* neighbors, std::size_t k,
                           int threads) {
    HybridRounds r;
    resize_big(r.steps, 4 * n);
    if (!eigen_s1) resize_big(r.eigen1, n * 4);
    if (n == 0) return r;
    std::vector<float> s1, s2;
    resize_big(s1, n * kW);
    first_round(eigen, eigen_s1, s1_stride, xyz, z_mean, inv_voxel, n, neighbors, k, s1.data(),
                eigen_s1 ? nullptr : r.eigen1.data(), r.steps.data(), threads);
    resize_big(s2, n * kW);
    float* s2p = s2.data();
    next_round(s1.data(), n, neighbors, k, threads, [&](std::size_t i, const float* o) {
        for (std::size_t a = 0; a < kW; ++a) s2p[i * kW + a] = o[a];
    });
    std::vector<float>().swap(s1);  // the third round's output is smaller than s1: peak s1 + s2
    resize_big(r.eigen3, n * 4);
    float* e3 = r.eigen3.data();
    float* st = r.steps.data();
    next_round(s2p, n, neighbors, k, threads, [&](std::size_t i, const float* o) {
        for (std::size_t a = 0; a < 4; ++a) e3[i * 4 + a] = o[a];
        write_steps(st, n, 1, i, xyz[i * 3 + 2] - z_mean, o[4], o[5], inv_voxel);
    });
    return r;
}

template HybridRounds hybrid_rounds<index_t>(const float*, const float*, std::size_t, const float*, float, float,
                                             std::size_t, const index_t*, std::size_t, int);
template HybridRounds hybrid_rounds<std::int32_t>(const float*, const float*, std::size_t, const float*, float, float,
                                                  std::size_t, const std::int32_t*, std::size_t, int);

}  // namespace overseg
