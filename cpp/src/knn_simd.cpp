#include "overseg/knn_simd.hpp"

#include <algorithm>
#include <cstring>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__) && \
    !defined(OVERSEG_NO_CLONES)
#include <immintrin.h>
#endif

namespace overseg {
namespace knn_detail {

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__) && \
    !defined(OVERSEG_NO_CLONES)
#define OVERSEG_KNN_X86 1
#define OVERSEG_KNN_CLONES_NOFMA __attribute__((target_clones("avx2", "default")))
#else
#define OVERSEG_KNN_CLONES_NOFMA
#endif

OVERSEG_KNN_CLONES_NOFMA
void block_d2(const double* __restrict x, const double* __restrict y, const double* __restrict z, std::size_t nc,
              double qx, double qy, double qz, double* __restrict d) {
    for (std::size_t j = 0; j < nc; ++j) {
        const double ex = qx - x[j];
        const double ey = qy - y[j];
        const double ez = qz - z[j];
        d[j] = ex * ex + ey * ey + ez * ez;
    }
}

#if defined(__GNUC__) && !defined(__clang__)
template <class VD, class VI>
__attribute__((always_inline)) inline bool rank_select_v(const double* __restrict pd, std::size_t m,
                                                         std::uint32_t* __restrict sel) {
    constexpr std::size_t W = sizeof(VD) / sizeof(double), NV = 8 / W;
    const std::size_t mp = (m + 7) & ~std::size_t(7);
    std::size_t total = 0;
    for (std::size_t i0 = 0; i0 < mp; i0 += 8) {
        VD di[NV];
        VI acc[NV];
        for (std::size_t q = 0; q < NV; ++q) {
            std::memcpy(&di[q], pd + i0 + q * W, sizeof(VD));
            acc[q] = VI{};
        }
        for (std::size_t j = 0; j < m; ++j) {
            const VD dj = VD{} + pd[j];
            for (std::size_t q = 0; q < NV; ++q) acc[q] -= (VI)(dj < di[q]);
        }
        std::int64_t lt[8];
        std::memcpy(lt, acc, sizeof(lt));
        const std::size_t le = std::min<std::size_t>(8, m - i0);
        for (std::size_t l = 0; l < le; ++l) {
            const std::size_t r = static_cast<std::size_t>(lt[l]);
            total += r;
            sel[r] = static_cast<std::uint32_t>(i0 + l);
        }
    }
    return total == m * (m - 1) / 2;
}

typedef double v2d __attribute__((vector_size(16)));
typedef std::int64_t v2i __attribute__((vector_size(16)));
bool rank_select_base(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v2d, v2i>(pd, m, sel);
}
#if defined(OVERSEG_KNN_X86)
typedef double v4d __attribute__((vector_size(32)));
typedef std::int64_t v4i __attribute__((vector_size(32)));
typedef double v8d __attribute__((vector_size(64)));
typedef std::int64_t v8i __attribute__((vector_size(64)));
__attribute__((target("avx2"))) bool rank_select_avx2(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v4d, v4i>(pd, m, sel);
}
__attribute__((target("avx512f"))) bool rank_select_avx512(const double* pd, std::size_t m, std::uint32_t* sel) {
    return rank_select_v<v8d, v8i>(pd, m, sel);
}
#endif
RankFn pick_rank_select() {
#if defined(OVERSEG_KNN_X86)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return rank_select_avx512;
    if (__builtin_cpu_supports("avx2")) return rank_select_avx2;
#endif
    return rank_select_base;
}
#endif

std::size_t compact_base(const double* d, std::size_t nc, double bound, std::uint32_t* pass, double* pd) {
    std::size_t m = 0;
    for (std::size_t j = 0; j < nc; ++j) {
        pass[m] = static_cast<std::uint32_t>(j);
        pd[m] = d[j];
        m += static_cast<std::size_t>(d[j] <= bound);
    }
    return m;
}

#if defined(OVERSEG_KNN_X86)
// For each 4-bit mask, the set lanes first: as pairs of float lanes (a double each) and as
// lane numbers.
struct CompactLut {
    alignas(32) std::int32_t perm[16][8];
    alignas(16) std::int32_t lane[16][4];
    CompactLut() {
        for (int mk = 0; mk < 16; ++mk) {
            int c = 0;
            for (int l = 0; l < 4; ++l)
                if (mk >> l & 1) {
                    perm[mk][2 * c] = 2 * l;
                    perm[mk][2 * c + 1] = 2 * l + 1;
                    lane[mk][c++] = l;
                }
            for (; c < 4; ++c) {
                perm[mk][2 * c] = perm[mk][2 * c + 1] = 0;
                lane[mk][c] = 0;
            }
        }
    }
};
const CompactLut kCompactLut;

__attribute__((target("avx2"))) std::size_t compact_avx2(const double* d, std::size_t nc, double bound,
                                                         std::uint32_t* pass, double* pd) {
    const __m256d bv = _mm256_set1_pd(bound);
    std::size_t m = 0;
    for (std::size_t j = 0; j < nc; j += 4) {
        const __m256d v = _mm256_loadu_pd(d + j);
        const int mk = _mm256_movemask_pd(_mm256_cmp_pd(v, bv, _CMP_LE_OQ));
        const __m256i perm = _mm256_load_si256(reinterpret_cast<const __m256i*>(kCompactLut.perm[mk]));
        _mm256_storeu_pd(pd + m, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), perm)));
        const __m128i lane = _mm_load_si128(reinterpret_cast<const __m128i*>(kCompactLut.lane[mk]));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(pass + m),
                         _mm_add_epi32(lane, _mm_set1_epi32(static_cast<int>(j))));
        m += static_cast<std::size_t>(__builtin_popcount(static_cast<unsigned>(mk)));
    }
    return m;
}
#endif

CompactFn pick_compact() {
#if defined(OVERSEG_KNN_X86)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx2")) return compact_avx2;
#endif
    return compact_base;
}

#if !(defined(__GNUC__) && !defined(__clang__))
// Without vector types: always the insertion under (d^2, id).
bool rank_select_none(const double*, std::size_t, std::uint32_t*) { return false; }
RankFn pick_rank_select() { return rank_select_none; }
#endif

}  // namespace knn_detail
}  // namespace overseg
