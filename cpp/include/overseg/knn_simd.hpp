// Per-query SIMD kernels of the grid kNN, with run-time dispatch on the CPU. The
// squared-distance loop is compiled for AVX2 and the baseline target (GCC function
// multiversioning, resolved at load time), without FMA: AVX2 gives the same bits as the
// baseline for dx*dx + dy*dy + dz*dz (AVX-512 would enable FMA contraction). The candidates
// within a bound are compacted with an AVX2 permutation table (else a branch-free scalar
// loop). When the passing d^2 all differ, their order comes from a branch-free rank count
// (each value compared with every other, 8 at a time: O(m^2 / W) for m candidates and
// vector width W) in GCC vector types at the native width of AVX-512, AVX2 or the baseline,
// picked at run time; other compilers return "not ranked" and the caller inserts under
// (d^2, id). Every variant gives the same result bit for bit.
#pragma once

#include <cstddef>
#include <cstdint>

namespace overseg {
namespace knn_detail {

// d[j] = squared distance from q to candidate j (x, y, z: nc coordinates each).
void block_d2(const double* __restrict x, const double* __restrict y, const double* __restrict z, std::size_t nc,
              double qx, double qy, double qz, double* __restrict d);

// Ranks of m values by a branch-free count (8 values at a time against every value): the
// value of rank r is pd[sel[r]] (sel: room for m entries). pd holds m values followed by
// +inf up to a multiple of 8. Returns false when two values are equal (the ranks are then
// not a permutation; the caller breaks the ties by id instead): the ranks sum to
// m (m - 1) / 2 exactly when all values differ.
using RankFn = bool (*)(const double*, std::size_t, std::uint32_t*);
RankFn pick_rank_select();  // the widest variant this CPU runs

// Compaction of the candidates within bound: pass[0, m) = the j < nc with d[j] <= bound
// (in order), pd[0, m) = their d[j]; returns m. d[nc, nc + 4) must be NaN; pass and pd
// need room for nc + 4 entries.
using CompactFn = std::size_t (*)(const double*, std::size_t, double, std::uint32_t*, double*);
CompactFn pick_compact();  // the AVX2 variant when the CPU has it

}  // namespace knn_detail
}  // namespace overseg
