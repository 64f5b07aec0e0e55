// LAZ (LASzip point formats 6-10, "layered" chunks) extra-byte layers: the compressed
// stream of each new extra byte of each chunk, in the format LASzip's BYTE14 v3 item
// decoder reads (laszip, lazrs, PDAL, CloudCompare).
//
// Why: a file job that only adds fields (the superpoint ids) to a LAZ 1.4 file can copy
// every compressed layer of the source verbatim and encode only the new bytes, instead of
// decoding and re-encoding every field of every point.
//
// Format (LASzip BYTE14 v3): the first point of a chunk is stored raw; each later point's
// byte j is coded as (byte - last byte) mod 256 with an adaptive 256-symbol arithmetic
// model (Said's FastAC with LASzip's update schedule), one model per byte and scanner
// channel context, one arithmetic coder (one layer) per byte. On a switch to a channel not
// seen in the chunk its models start fresh and its last bytes are copied from the previous
// channel's; on a switch to a channel already seen, the last bytes stay those of the
// previous channel (LASzip v3 does this, and every reader mirrors it). A byte that never
// changes in a chunk gets an empty layer (readers keep the first point's value).
//
// Cost: O(points * bytes) with one model update per at most 2096 symbols; chunks are
// independent, so they are split over threads and the result does not depend on the
// thread count.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

struct ByteLayers {
    std::vector<std::uint8_t> data;    // every layer, chunk by chunk, byte by byte
    std::vector<std::uint32_t> sizes;  // (chunks, bytes) row-major: each layer's length
};

// values: (n, m) row-major new bytes of every point. contexts: (n,) scanner channels
// 0..3, or nullptr for all 0. chunk_starts: (chunks + 1) increasing point offsets, the
// first 0 and the last n. Throws std::invalid_argument on a channel above 3 or bad starts.
ByteLayers encode_byte_layers(const std::uint8_t* values, std::size_t n, std::size_t m,
                              const std::uint8_t* contexts, const index_t* chunk_starts,
                              std::size_t chunks, int threads);

}  // namespace overseg
