// Local geometric features from the covariance of each point's neighbourhood.
// Algorithm: for point i, the set {i} + its valid neighbours (entries < 0 or equal to i
// ignored) is taken relative to p_i in double, the population covariance
// C = 1/n sum (d - mean)(d - mean)^T is formed, and Eigen's SelfAdjointEigenSolver on the
// 3x3 matrix gives l1 >= l2 >= l3 (negative round-off clamped to 0) with unit eigenvectors
// v1, v2, v3. With s_i = sqrt(l_i), as in SPG (Landrieu & Simonovsky 2018; after
// Demantke et al. 2011):
//   linearity  = (s1 - s2) / s1,  planarity = (s2 - s3) / s1,  scattering = s3 / s1
//   (so the three sum to 1),
//   verticality = |u_z| / |u| with u = l1 |v1| + l2 |v2| + l3 |v3| (component-wise |.|),
//   normal = v3 oriented so that n_z >= 0 (n_z == 0: n_y >= 0, then n_x >= 0).
// A neighbourhood without extent (a lone point, or all points identical: l1 == 0) gives
// linearity = planarity = 0, scattering = 1, verticality = 0, normal = (0, 0, 1),
// eigenvalues 0. Cost O(N k); per-point results, so identical for any thread count.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

// RawVector: init_features fills them with the threads (no serial zeroing first).
struct GeometricFeatures {
    RawVector<float> linearity, planarity, scattering, verticality;  // (n,)
    RawVector<float> normals;      // (n,3)
    RawVector<float> eigenvalues;  // (n,3), descending
};

// Sizes every array to n rows with the no-extent defaults (filled by `threads` threads).
void init_features(GeometricFeatures& f, std::size_t n, int threads);

// Row i of f from the m offsets d (m*3, row-major) of the neighbourhood relative to p_i,
// p_i itself first (d[0..2] == 0), the others in table order: the kernel of
// geometric_features (same summation order, so bit-identical given the same offsets).
void features_from_offsets(const double* d, std::size_t m, GeometricFeatures& f, std::size_t i);

// xyz (n,3) row-major; neighbors (n,k) row-major ids in [-1, n) (I: index_t or int32).
template <class T, class I>
GeometricFeatures geometric_features(const T* xyz, std::size_t n, const I* neighbors, std::size_t k,
                                     int threads);

// The descriptor block of geometric mode in one pass, (n, kBlockColumns) float32 rows
// [linearity, planarity, scattering, verticality, |n_x|, |n_y|, |n_z|]: the same values as
// geometric_features (the normal's components as absolute values), without its six separate
// arrays (no eigenvalues). O(N k).
constexpr std::size_t kBlockColumns = 7;
// Rows written by the threads that compute them (RawVector: no serial zeroing first).
// columns: kBlockColumns, or 4 for the eigen-features alone (rows of 4: no |normal|).
template <class T, class I>
RawVector<float> geometric_block(const T* xyz, std::size_t n, const I* neighbors, std::size_t k, int threads,
                                 std::size_t columns = kBlockColumns);

// `rounds` passes of out[i] = (v[i] + sum of v[j] over the valid j in neighbors[i]) / (valid + 1)
// on (n, c) float32 rows (entries < 0 ignored; entries must be < n). Sums in float32 in
// column order, then the row itself, then one division: for c >= 2 bit-identical to the
// numpy reference `((values[nb] * valid).sum(1) + values) / (valid.sum(1) + 1)` (numpy sums
// a single column pairwise). O(rounds n k c).
template <class I>
RawVector<float> smooth_rows(const float* values, std::size_t n, std::size_t c, const I* neighbors, std::size_t k,
                             int rounds, int threads);

// smooth_rows on rows of any stride (row i, column a at values[i * in_stride + a]), the last
// round written to out[i * out_stride + a], times scale[a] when scale is given (one float32
// product of the smoothed value, as numpy's `smoothed * np.float32(w)`): the columns of a
// wider block in, the columns of a wider descriptor array out, no copies in between. out
// must not overlap values. The same values as smooth_rows bit for bit. rounds == 0: out =
// values (times scale).
template <class I>
void smooth_rows_into(const float* values, std::size_t n, std::size_t c, std::size_t in_stride, const I* neighbors,
                      std::size_t k, int rounds, const float* scale, float* out, std::size_t out_stride, int threads);

}  // namespace overseg
