// The neighbourhood averages behind the hybrid encoder's inputs (overseg.model.hybrid):
// three Jacobi rounds of out[i] = (v[i] + sum of v[j] over the valid j in neighbors[i]) /
// (valid + 1) over the rows [eigen (4), zc, zc^2] with zc = z - z_mean, summed in float32 in
// table order, then the row itself, then one division: each column exactly as smooth_rows
// (overseg/features.hpp) averages it, so bit-identical to smooth_rows(rows, 1) and
// smooth_rows(smooth_rows(rows, 1), 2). Round 1 may take the eigen-features' first round
// from the caller (geometric mode's smoothed columns) and then averages only zc, zc^2 (read
// from xyz, no (n, 6) input array).
//
// Two kernels, so that the third round needs no (n, ...) output: hybrid_averages stores the
// rows of rounds 1 and 2 ((n, 6) each: the only whole-graph arrays, read by the neighbours
// of every row; round 1's in a buffer of the caller, which the third round reads only at its
// own rows, so a row block may be overwritten once its third round is done); hybrid_third_round computes, for the rows [a, b) only, the round-3 average
// of the eigen-features and the height-step arguments of both scales, into caller buffers
// (the hybrid encoder's block loop: a block's inputs while they are in cache, no (n, 4)
// eigen3 and (4, n) steps arrays to first-touch). The steps, per scale r in (1, 3):
//     ((zc - mean_z) * inv_voxel) / 4 and sqrt(max(mean_z2 - mean_z^2, 0)) * inv_voxel
//     (max as numpy.maximum: -0 gives +0, NaN stays NaN).
// Cost O(3 n k) in all; rows are independent within a round, so identical for any thread
// count and any split of the third round into row ranges.
#pragma once

#include <cstddef>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

// Rounds 1 and 2: round 1's rows into rows1 (row i at rows1 + i * rows1_ld, 6 floats; the
// caller's buffer, e.g. columns of a wider array that is written later), round 2's rows
// returned ((n, 6), first touched by the threads that write them). eigen: row i at
// eigen + i * eigen_ld (4 floats); eigen_s1: null, or row i at eigen_s1 + i * s1_stride (4
// floats: one round of the eigen-features, reused; eigen is then not read); xyz (n, 3)
// row-major float32 (z = column 2); neighbors (n, k) ids in [-1, n) (I: index_t or int32).
template <class I>
RawVector<float> hybrid_averages(const float* eigen, std::size_t eigen_ld, const float* eigen_s1, std::size_t s1_stride,
                                 const float* xyz, float z_mean, std::size_t n, const I* neighbors, std::size_t k,
                                 float* rows1, std::size_t rows1_ld, int threads);

// Rows [a, b) (b <= n) of round 3 from rows2 ((n, 6)), with the steps of scale 1 from rows1
// (row i at rows1 + i * rows1_ld; only rows a .. b - 1 are read): row i's four
// eigen-features at eigen3 + (i - a) * eigen3_ld, its steps at steps[r * steps_ld + i - a] for
// r = 0..3 (scale 1: rows 0, 1; scale 3: rows 2, 3).
template <class I>
void hybrid_third_round(const float* rows1, std::size_t rows1_ld, const float* rows2, const float* xyz, float z_mean,
                        float inv_voxel, std::size_t n, const I* neighbors, std::size_t k, std::size_t a, std::size_t b,
                        float* eigen3, std::size_t eigen3_ld, float* steps, std::size_t steps_ld, int threads);

}  // namespace overseg
