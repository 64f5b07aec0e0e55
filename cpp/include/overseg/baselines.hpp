// Classical oversegmentation baselines used by overseg.baselines / overseg.evaluate.
//
// vccs: Voxel Cloud Connectivity Segmentation (Papon, Abramov, Schoeler, Woergoetter,
//   CVPR 2013). Input is an already voxelised cloud (voxel centroids + integer voxel
//   coordinates at the voxel resolution R_voxel). Steps:
//   1. 26-neighbourhood voxel adjacency through a hash of the integer coordinates.
//   2. Normals (when not given): PCA of the centroids in the 5x5x5 voxel block around each
//      voxel (smallest eigenvector, Eigen's 3x3 self-adjoint solver).
//   3. Seeds: the voxel nearest to the centre of each occupied cell of a grid of pitch
//      R_seed, kept only when the voxels within 0.5 R_seed of it number at least
//      0.05 * pi * (0.5 R_seed)^2 / R_voxel^2 (the occupancy filter of the paper / PCL).
//   4. Flow-constrained clustering: every supervoxel grows breadth-first, one adjacency
//      layer per round, for ceil(1.8 R_seed / R_voxel) rounds; a voxel joins (or is taken
//      over by) the supervoxel whose centroid is nearest in
//        D = sqrt(wc Dc^2 / m^2 + ws Ds^2 / (3 R_seed^2) + wn Dn^2),
//      Ds = Euclidean distance, Dn = 1 - |n_i . n_s| (normal angle), Dc = RGB distance in
//      [0,1] units (m = 1; only with colours). Centroids (xyz, normal, colour) are
//      recomputed after every round. `refine_iterations` times the whole growth restarts
//      from the voxel nearest to each supervoxel's centroid (PCL's refinement).
//   5. Clean-up (deterministic, documented): voxels no supervoxel reached are attached to
//      the supervoxel reached first by a multi-source BFS over adjacency. Voxel components
//      (of the adjacency graph) holding no supervoxel become a supervoxel of their own when
//      they have at least as many voxels as the seed occupancy threshold, otherwise they join
//      the supervoxel of the nearest owned voxel (Euclidean, shell search of the voxel hash).
//      Each supervoxel is then split into its 26-connected pieces; every piece except the
//      largest is merged into the adjacent piece it shares most adjacencies with. So every
//      supervoxel is 26-connected, except that small isolated voxel components (no voxel
//      adjacent to them at all) belong to the nearest supervoxel. Labels are renumbered
//      0..S-1 in order of their smallest voxel id.
//   Cost: O(M * 27) for adjacency, O(M * rounds * (1 + refine)) for growth; single-threaded
//   growth (its order defines the result), parallel normals; deterministic.
//
// l0_partition: greedy approximation of the l0 (Potts) partition that SPG's cut pursuit
//   solves (Landrieu & Obozinski 2017; Landrieu & Simonovsky 2018):
//      min_P  sum_i w_i ||f_i - mean_{P(i)}||^2 + lambda * sum_{(i,j) cut} w_ij.
//   Bottom-up: start from singletons; merging adjacent components A, B changes the energy
//   by  dF = (w_A w_B / (w_A + w_B)) ||mu_A - mu_B||^2  (fidelity increase) minus
//   lambda * W_AB (removed boundary, W_AB = summed weights of edges between A and B).
//   Pairs are merged in increasing order of the ratio dF / W_AB while the smallest ratio is
//   below lambda (a lazily updated binary heap, components merged small-into-large).
//   Because the merge order does not depend on lambda, the number of components is
//   monotone in lambda, and `max_components`/`min_components` can stop the same sequence
//   at a count. Components are connected over the input edges by construction.
//   Cost: O(E log E * D) time, O(E + N D) memory; single-threaded, deterministic (ties
//   broken by component ids).
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct VccsParams {
    double voxel_resolution = 0.2;
    double seed_resolution = 1.0;
    double spatial_importance = 1.0;
    double normal_importance = 1.0;
    double color_importance = 0.2;
    int refine_iterations = 2;
};

// centroids: (m,3) float64 voxel centroids; coords: (m,3) int32 integer voxel coordinates
// (unique); normals: (m,3) float32 or nullptr (computed); colors: (m,3) float32 in [0,1]
// or nullptr. Returns (m,) supervoxel labels 0..S-1, each 26-connected.
std::vector<index_t> vccs(const double* centroids, const std::int32_t* coords, std::size_t m,
                          const float* normals, const float* colors, const VccsParams& params,
                          int threads);

// Voxel 26-adjacency as an undirected edge list (i<j), sorted; used by tests/Python.
std::vector<index_t> voxel_adjacency(const std::int32_t* coords, std::size_t m, int threads);

// features: (n,d) float32; edges: (e,2) int64 (any direction, duplicates summed);
// edge_weights: (e,) float64 or nullptr (1); node_weights: (n,) float64 or nullptr (1).
// Merges while the best ratio < lambda, and also stops once the component count reaches
// min_components (>= 1). Returns (n,) labels 0..K-1 numbered by smallest node id.
std::vector<index_t> l0_partition(const float* features, std::size_t n, std::size_t d,
                                  const index_t* edges, std::size_t e, const double* edge_weights,
                                  const double* node_weights, double lambda,
                                  std::size_t min_components, int threads);

}  // namespace overseg
