// Edge symmetrisation (knn_edges, ops.symmetric_edges): an (N, k) neighbour table into
// unique undirected edges (i < j) in lexicographic order. Algorithm: the partners j > i of
// node i are row i's entries above i (sorted per row, repeats dropped) merged with the rows
// j > i that list i while row i does not list j (found from row j by a search of row i,
// kept as (i, j) pairs produced in row order and stably radix-sorted by i); both passes run
// over a fixed chunking of the rows and write in place, so the result is independent of the
// thread count. O(N k^2) time (row searches), scratch about 24 bytes per one-way pair;
// the pairs are written as int64 (knn_edges) or int32 (knn_edges32, N < 2^31: half the memory).
// The public entry point is declared in neighbors.hpp.
#pragma once

#include "overseg/neighbors.hpp"
