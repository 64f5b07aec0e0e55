// Voxelization: points -> integer voxel coordinates -> unique voxels.
// Algorithm: integer coordinates floor((x - origin) / size) in float64, packed into a
// 64-bit key (bit widths from the occupied range), stable radix sort of (key, point),
// run-length boundaries give voxel ids. Voxels come out in lexicographic (x, y, z)
// order, the order of np.unique(coords, axis=0). O(N) time per radix digit, ~24 bytes
// per point of scratch. Means and majority labels are summed in sorted order, so they
// do not depend on the thread count.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

// Every array is written in full by the parallel passes that fill it (RawVector: no serial
// zeroing, the page faults of its first touch are spread over the threads).
// The arrays not asked for by a VoxelRequest stay empty.
struct VoxelGrid {
    RawVector<index_t> inverse;       // (N,) voxel id of each point
    RawVector<std::int32_t> inverse32;  // the same as int32 (VoxelRequest::inverse32, M < 2^31; inverse empty)
    RawVector<std::int32_t> coords;   // (M,3) integer voxel coordinates relative to origin
    RawVector<index_t> counts;        // (M,) points per voxel
    RawVector<double> means;          // (M,3) mean xyz (same frame as the input)
    RawVector<float> local;           // (M,3) float(means - origin): the float64 difference rounded once
    RawVector<index_t> order;         // (N,) point ids sorted by voxel (CSR with offsets)
    RawVector<index_t> offsets;       // (M+1,)
    double origin[3] = {0.0, 0.0, 0.0};
};

// What voxelize writes besides counts and offsets (every array not needed is one fresh
// buffer less to fault in and fill).
struct VoxelRequest {
    bool inverse32 = false;  // the inverse as int32 when the voxel ids fit (M < 2^31)
    bool coords = true;
    bool means = true;
    bool local = false;      // means - origin as float32 (the same values either way)
    bool order = true;
};

// xyz: (n,3) row-major. origin: 3 values or nullptr (then the grid-aligned floor of the
// minimum, so coordinates start at 0). Throws std::invalid_argument when the occupied
// range does not fit 63 key bits or int32 coordinates.
template <class T>
VoxelGrid voxelize(const T* xyz, std::size_t n, double size, const double* origin, int threads,
                   const VoxelRequest& request = {});

// Number of occupied cubes of edge `size` (aligned on multiples of size: cell floor(x / size),
// as voxelize with its default origin) and of the cubes of edge factor * size that contain
// them (floor(cell / factor)). Keys only: one radix sort, no inverse, means or order.
struct OccupiedCells {
    std::size_t cells = 0;
    std::size_t parents = 0;
};
template <class T>
OccupiedCells occupied_cells(const T* xyz, std::size_t n, double size, std::int64_t factor, int threads);

// Mean of per-point values (n, c) per voxel -> (m, c), using the CSR order of a grid.
template <class T>
std::vector<double> voxel_mean(const T* values, std::size_t n, std::size_t c, const index_t* order,
                               const index_t* offsets, std::size_t m, int threads);

// Most frequent label per voxel, ignoring negative labels (-1 when a voxel has none);
// ties go to the smallest label.
std::vector<index_t> voxel_majority(const index_t* labels, std::size_t n, const index_t* order,
                                    const index_t* offsets, std::size_t m, int threads);

}  // namespace overseg
