// The neighbourhood averages behind the hybrid encoder's inputs (overseg.model.hybrid), in
// one kernel: three Jacobi rounds of out[i] = (v[i] + sum of v[j] over the valid j in
// neighbors[i]) / (valid + 1) over the rows [eigen (4), zc, zc^2] with zc = z - z_mean,
// summed in float32 in table order, then the row itself, then one division: each column
// exactly as smooth_rows (overseg/features.hpp) averages it, so bit-identical to
// smooth_rows(rows, 1) and smooth_rows(smooth_rows(rows, 1), 2). Round 1 may take the
// eigen-features' first round from the caller (geometric mode's smoothed columns) and then
// averages only zc, zc^2 (read from xyz, no (n, 6) input array). The rounds' rows are
// stored 6 lanes wide, at most two rounds alive at once. Outputs:
//   eigen1 (n, 4): the eigen-features after 1 round (empty when eigen_s1 was given);
//   eigen3 (n, 4): after 3 rounds;
//   steps (4, n): per scale r in (1, 3), the arguments of the height-step inputs
//     ((zc - mean_z) * inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel
//     (max as numpy.maximum: -0 gives +0, NaN stays NaN).
// Cost O(3 n k); rows are independent within a round, so identical for any thread count.
#pragma once

#include <cstddef>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct HybridRounds {
    std::vector<float> eigen1;  // (n, 4) or empty
    std::vector<float> eigen3;  // (n, 4)
    std::vector<float> steps;   // (4, n)
};

// eigen (n, 4) row-major; eigen_s1: null, or row i at eigen_s1 + i * s1_stride (4 floats:
// one round of the eigen-features, reused); xyz (n, 3) row-major float32 (z = column 2);
// neighbors (n, k) ids in [-1, n) (I: index_t or int32).
template <class I>
HybridRounds hybrid_rounds(const float* eigen, const float* eigen_s1, std::size_t s1_stride, const float* xyz,
                           float z_mean, float inv_voxel, std::size_t n, const I* neighbors, std::size_t k,
                           int threads);

}  // namespace overseg
