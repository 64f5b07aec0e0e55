// Merge keys of the clustering kernel (see cluster.hpp for the energy): for regions a, b
// with means mu, masses w and shared boundary s,
//     key = w_a w_b / (w_a + w_b) * ||mu_a - mu_b||^2 * ((w_a + w_b) / w_ref)^size_exponent
//           / s^boundary_exponent - boundary_weight * s,
// and the total order of candidate pairs (key, min id, max id) that every stage (the
// coarsening rounds and the exact greedy) breaks ties with. The squared distance is summed
// in index order (the same rounding for every width; an SSE2 path for 8 float32 features
// performs the same IEEE operations); common widths get a fixed-length loop the compiler
// unrolls. The key is symmetric bit for bit (a - b and b - a square to the same value,
// sums and products commute), so one key per edge serves both endpoints. O(c) per key.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <type_traits>
#if defined(__SSE2__) || defined(_M_X64)
#include <emmintrin.h>
#endif

#include "overseg/cluster.hpp"

namespace overseg {
namespace cluster_detail {

// Squared distance, summed in index order (the same rounding for every c); common widths
// get a fixed-length loop the compiler unrolls.
template <class T>
inline double sqdist_n(const T* ma, const T* mb, std::size_t c) {
    double d2 = 0.0;
    for (std::size_t j = 0; j < c; ++j) {
        const double d = static_cast<double>(ma[j]) - static_cast<double>(mb[j]);
        d2 += d * d;
    }
    return d2;
}

#if defined(__SSE2__) || defined(_M_X64)
// float x 8: the differences and squares two lanes at a time (cvtps2pd, subpd, mulpd: the
// same IEEE operations as the scalar loop), then summed in index order as sqdist_n does:
// bit-identical to it.
inline double sqdist8(const float* ma, const float* mb) {
    const __m128 a0 = _mm_loadu_ps(ma), a1 = _mm_loadu_ps(ma + 4);
    const __m128 b0 = _mm_loadu_ps(mb), b1 = _mm_loadu_ps(mb + 4);
    const __m128d d0 = _mm_sub_pd(_mm_cvtps_pd(a0), _mm_cvtps_pd(b0));
    const __m128d d1 = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(a0, a0)), _mm_cvtps_pd(_mm_movehl_ps(b0, b0)));
    const __m128d d2 = _mm_sub_pd(_mm_cvtps_pd(a1), _mm_cvtps_pd(b1));
    const __m128d d3 = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(a1, a1)), _mm_cvtps_pd(_mm_movehl_ps(b1, b1)));
    const __m128d s0 = _mm_mul_pd(d0, d0), s1 = _mm_mul_pd(d1, d1), s2 = _mm_mul_pd(d2, d2), s3 = _mm_mul_pd(d3, d3);
    double d2s = 0.0;
    d2s += _mm_cvtsd_f64(s0);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s0, s0));
    d2s += _mm_cvtsd_f64(s1);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s1, s1));
    d2s += _mm_cvtsd_f64(s2);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s2, s2));
    d2s += _mm_cvtsd_f64(s3);
    d2s += _mm_cvtsd_f64(_mm_unpackhi_pd(s3, s3));
    return d2s;
}
#define OVERSEG_SQDIST8 1

// The squared distances of two row pairs at once, (a0, b0) in the low lane and (a1, b1) in
// the high lane, width C (a multiple of 4) of float32: per lane the differences, squares and
// index-order sum of sqdist_n (cvtps2pd, subpd, mulpd, addpd from 0.0: the same IEEE
// operations), so each lane is bit-identical to it. Two keys share one chain of C additions
// (the scalar loop's latency bound), which is what the batched first round uses.
template <int C>
inline __m128d sqdist_pair(const float* a0, const float* b0, const float* a1, const float* b1) {
    static_assert(C % 4 == 0, "width must be a multiple of 4");
    __m128d acc = _mm_setzero_pd();
    for (int j = 0; j < C; j += 4) {
        const __m128 A0 = _mm_loadu_ps(a0 + j), A1 = _mm_loadu_ps(a1 + j);
        const __m128 B0 = _mm_loadu_ps(b0 + j), B1 = _mm_loadu_ps(b1 + j);
        const __m128 alo = _mm_unpacklo_ps(A0, A1), ahi = _mm_unpackhi_ps(A0, A1);  // [j: a0 a1, j+1: a0 a1]
        const __m128 blo = _mm_unpacklo_ps(B0, B1), bhi = _mm_unpackhi_ps(B0, B1);
        __m128d d = _mm_sub_pd(_mm_cvtps_pd(alo), _mm_cvtps_pd(blo));
        acc = _mm_add_pd(acc, _mm_mul_pd(d, d));
        d = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(alo, alo)), _mm_cvtps_pd(_mm_movehl_ps(blo, blo)));
        acc = _mm_add_pd(acc, _mm_mul_pd(d, d));
        d = _mm_sub_pd(_mm_cvtps_pd(ahi), _mm_cvtps_pd(bhi));
        acc = _mm_add_pd(acc, _mm_mul_pd(d, d));
        d = _mm_sub_pd(_mm_cvtps_pd(_mm_movehl_ps(ahi, ahi)), _mm_cvtps_pd(_mm_movehl_ps(bhi, bhi)));
        acc = _mm_add_pd(acc, _mm_mul_pd(d, d));
    }
    return acc;
}
#define OVERSEG_SQDIST_PAIR 1
#endif

template <class T>
inline double sqdist_fixed8(const T* ma, const T* mb) {
#ifdef OVERSEG_SQDIST8
    if constexpr (std::is_same<T, float>::value) return sqdist8(ma, mb);
#endif
    return sqdist_n(ma, mb, 8);
}

template <class T>
inline double sqdist(const T* ma, const T* mb, std::size_t c) {
    switch (c) {  // a constant width per case: the inlined loop is unrolled
        case 3: return sqdist_n(ma, mb, 3);
        case 4: return sqdist_n(ma, mb, 4);
        case 6: return sqdist_n(ma, mb, 6);
        case 7: return sqdist_n(ma, mb, 7);
        case 8: return sqdist_fixed8(ma, mb);
        case 9: return sqdist_n(ma, mb, 9);
        case 16: return sqdist_n(ma, mb, 16);  // geometric 8 + the hybrid's 8-d embedding
        default: return sqdist_n(ma, mb, c);
    }
}

template <class T>
inline double pair_key(const T* ma, const T* mb, std::size_t c, double wa, double wb, double shared,
                       const ClusterOptions& opt, double w_ref) {
    const double d2 = sqdist(ma, mb, c);
    const double ws = wa + wb;
    double k = wa * wb / ws * d2;
    if (opt.size_exponent != 0.0) k *= std::pow(ws / w_ref, opt.size_exponent);
    if (opt.boundary_exponent != 0.0) k /= std::pow(std::max(shared, 1e-12), opt.boundary_exponent);
    if (opt.boundary_weight != 0.0) k -= opt.boundary_weight * shared;
    return k;
}

// pair_key with the width C (0: c at run time) and PLAIN (every knob 0: key = dH, the same
// expression as pair_key) fixed at compile time, for the per-edge loops of the rounds.
template <class T, int C, bool PLAIN>
inline double round_key(const T* ma, const T* mb, std::size_t c, double wa, double wb, double shared,
                        const ClusterOptions& opt, double w_ref) {
    if (PLAIN) {
        const double d2 = C == 8 ? sqdist_fixed8(ma, mb) : C > 0 ? sqdist_n(ma, mb, static_cast<std::size_t>(C)) : sqdist(ma, mb, c);
        const double ws = wa + wb;
        return wa * wb / ws * d2;
    }
    return pair_key(ma, mb, c, wa, wb, shared, opt, w_ref);
}

// (key, lo, hi) lexicographic order of candidate pairs.
inline bool pair_before(double k1, std::int32_t a1, std::int32_t b1, double k2, std::int32_t a2, std::int32_t b2) {
    if (k1 != k2) return k1 < k2;
    if (a1 != a2) return a1 < a2;
    return b1 < b2;
}

// The same order among the candidates x of one region r (x != r, distinct): (key,
// min(r, x), max(r, x)) orders them as (key, x) does, since r is in both pairs. bn < 0: no
// candidate yet (x comes first). NaN keys compare as in pair_before.
inline bool partner_before(double k, std::int32_t x, double bk, std::int32_t bn) {
    return bn < 0 || k < bk || (k == bk && x < bn);
}

}  // namespace cluster_detail
}  // namespace overseg
