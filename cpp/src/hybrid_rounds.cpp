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

// The height-step arguments of one row at one scale (mean zc and zc^2 of the average):
// (zc - mz) * inv_voxel / 4 and sqrt(max(mz2 - mz^2, 0)) * inv_voxel.
inline void step_pair(float zc, float mz, float mz2, float inv_voxel, float& step, float& spread) {
    const float d = zc - mz;
    const float dv = d * inv_voxel;
    step = dv / 4.0f;
    const float sq = mz * mz;
    const float var = mz2 - sq;
    spread = std::sqrt(max0(var)) * inv_voxel;
}

template <class I>
inline std::size_t checked(I v, std::size_t n) {
    if (static_cast<std::size_t>(v) >= n) throw std::invalid_argument("neighbour index out of range");
    return static_cast<std::size_t>(v);
}

// The average of the 6-lane rows of `in` (row j at in + j * ld) over row i and its valid
// neighbours, into o.
template <class I>
inline void average_row(const float* in, std::size_t ld, std::size_t n, const I* row_nb, std::size_t k, std::size_t i,
                        float* o) {
    float acc[kW] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    std::size_t valid = 0;
    for (std::size_t j = 0; j < k; ++j) {
        const I v = row_nb[j];
        if (v < 0) continue;
        const float* row = in + checked(v, n) * ld;
        for (std::size_t a = 0; a < kW; ++a) acc[a] += row[a];
        ++valid;
    }
    const float den = static_cast<float>(valid + 1);
    const float* self = in + i * ld;
    for (std::size_t a = 0; a < kW; ++a) o[a] = (acc[a] + self[a]) / den;
}

}  // namespace

template <class I>
RawVector<float> hybrid_averages(const float* eigen, std::size_t eigen_ld, const float* eigen_s1, std::size_t s1_stride,
                                 const float* xyz, float z_mean, std::size_t n, const I* neighbors, std::size_t k,
                                 float* rows1, std::size_t rows1_ld, int threads) {
    RawVector<float> rows2;
    if (n == 0) return rows2;
    resize_big(rows2, n * kW);
    float* r0 = rows2.data();
    // the input rows [eigen, zc, zc^2] packed in round 2's buffer (dead once round 1 is done):
    // round 1 then gathers one 6-lane row per neighbour instead of the eigen-features and z
    // from two arrays (the same float32 values, summed in the same order)
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            float* o = r0 + i * kW;
            for (std::size_t a = 0; a < 4; ++a) o[a] = eigen_s1 ? 0.0f : eigen[i * eigen_ld + a];
            const float zc = xyz[i * 3 + 2] - z_mean;
            const float zz = zc * zc;
            o[4] = zc;
            o[5] = zz;
        }
    });
    // round 1 (its eigen lanes copied from eigen_s1 when given), then round 2 over round 1
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const I* row_nb = neighbors + i * k;
            if (i + kAhead < e) prefetch_rows(r0, kW, n, row_nb + kAhead * k, k);
            float* o = rows1 + i * rows1_ld;
            average_row(r0, kW, n, row_nb, k, i, o);
            if (eigen_s1)
                for (std::size_t a = 0; a < 4; ++a) o[a] = eigen_s1[i * s1_stride + a];
        }
    });
    const float* in = rows1;
    float* out = rows2.data();
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const I* row_nb = neighbors + i * k;
            if (i + kAhead < e) prefetch_rows(in, rows1_ld, n, row_nb + kAhead * k, k);
            average_row(in, rows1_ld, n, row_nb, k, i, out + i * kW);
        }
    });
    return rows2;
}

template <class I>
void hybrid_third_round(const float* rows1, std::size_t rows1_ld, const float* rows2, const float* xyz, float z_mean,
                        float inv_voxel, std::size_t n, const I* neighbors, std::size_t k, std::size_t a, std::size_t b,
                        float* eigen3, std::size_t eigen3_ld, float* steps, std::size_t steps_ld, int threads) {
    if (b > n || a > b) throw std::invalid_argument("row range out of bounds");
    parallel_for(b - a, threads, [&](std::size_t lo, std::size_t hi, std::size_t) {
        for (std::size_t r = lo; r < hi; ++r) {
            const std::size_t i = a + r;
            const I* row_nb = neighbors + i * k;
            if (r + kAhead < hi) prefetch_rows(rows2, kW, n, row_nb + kAhead * k, k);
            float o[kW];
            average_row(rows2, kW, n, row_nb, k, i, o);
            float* e3 = eigen3 + r * eigen3_ld;
            for (std::size_t c = 0; c < 4; ++c) e3[c] = o[c];
            const float zc = xyz[i * 3 + 2] - z_mean;
            const float* s1 = rows1 + i * rows1_ld;
            step_pair(zc, s1[4], s1[5], inv_voxel, steps[r], steps[steps_ld + r]);
            step_pair(zc, o[4], o[5], inv_voxel, steps[2 * steps_ld + r], steps[3 * steps_ld + r]);
        }
    });
}

template RawVector<float> hybrid_averages<index_t>(const float*, std::size_t, const float*, std::size_t, const float*,
                                                   float, std::size_t, const index_t*, std::size_t, float*, std::size_t,
                                                   int);
template RawVector<float> hybrid_averages<std::int32_t>(const float*, std::size_t, const float*, std::size_t,
                                                        const float*, float, std::size_t, const std::int32_t*,
                                                        std::size_t, float*, std::size_t, int);
template void hybrid_third_round<index_t>(const float*, std::size_t, const float*, const float*, float, float,
                                          std::size_t, const index_t*, std::size_t, std::size_t, std::size_t, float*,
                                          std::size_t, float*, std::size_t, int);
template void hybrid_third_round<std::int32_t>(const float*, std::size_t, const float*, const float*, float, float,
                                               std::size_t, const std::int32_t*, std::size_t, std::size_t, std::size_t,
                                               float*, std::size_t, float*, std::size_t, int);

}  // namespace overseg
