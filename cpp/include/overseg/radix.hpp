// Stable LSD radix sort of (uint64 key, uint32 payload) pairs with digits of at most 12 bits
// (as few passes as that allows, e.g. 3 for a 35-bit voxel key), skipping digits that are
// constant over the input. O(N * ceil(key_bits / 12)) time, 2x the pairs in
// memory. A stable sort has one answer, so the result is the same for any thread count.
#pragma once

#include <array>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "overseg/common.hpp"

namespace overseg {

inline int bit_width_u64(std::uint64_t v) {
    int b = 0;
    while (v) { ++b; v >>= 1; }
    return b;
}

// The payload of a keys-only sort (radix_sort_pairs(keys, no_payload, ...)): nothing is
// allocated, moved or swapped for it.
struct NoPayload {};
inline NoPayload no_payload;

// Sorts keys ascending; payload is permuted alongside. key_bits: highest significant bit + 1.
// Keys: a vector of std::uint64_t, or of std::uint32_t for keys of at most 32 bits (a third
// less memory traffic); payload: a vector of std::uint32_t, or no_payload (keys only). The scratch buffers have the same
// vector types: with RawVector (no_init.hpp) they are first touched by the parallel scatter.
template <class KV, class PV>
void radix_sort_pairs(KV& keys, PV& payload, int key_bits, int threads) {
    const std::size_t n = keys.size();
    if (n < 2 || key_bits <= 0) return;
    const int passes = (key_bits + 11) / 12;
    const int kDigit = (key_bits + passes - 1) / passes;
    const std::size_t kBuckets = std::size_t(1) << kDigit;
    const int t = std::max(1, std::min<int>(resolve_threads(threads), static_cast<int>((n + 65535) / 65536)));
    constexpr bool kPayload = !std::is_same_v<PV, NoPayload>;
    KV keys_tmp;
    PV pay_tmp;
    resize_big(keys_tmp, n);
    if constexpr (kPayload) resize_big(pay_tmp, n);
    std::vector<std::size_t> hist(static_cast<std::size_t>(t) * kBuckets);
    for (int shift = 0; shift < key_bits; shift += kDigit) {
        std::fill(hist.begin(), hist.end(), 0);
        parallel_chunks(n, static_cast<std::size_t>(t), t, [&](std::size_t b, std::size_t e, std::size_t c) {
            std::size_t* h = hist.data() + c * kBuckets;
            for (std::size_t i = b; i < e; ++i) ++h[(keys[i] >> shift) & (kBuckets - 1)];
        });
        // Skip a digit that is the same for every key.
        bool constant = false;
        for (std::size_t d = 0; d < kBuckets; ++d) {
            std::size_t total = 0;
            for (int c = 0; c < t; ++c) total += hist[static_cast<std::size_t>(c) * kBuckets + d];
            if (total == n) { constant = true; break; }
            if (total) break;
        }
        if (constant) continue;
        // Exclusive prefix in (digit, chunk) order keeps the sort stable.
        std::size_t run = 0;
        for (std::size_t d = 0; d < kBuckets; ++d)
            for (int c = 0; c < t; ++c) {
                std::size_t& h = hist[static_cast<std::size_t>(c) * kBuckets + d];
                std::size_t v = h;
                h = run;
                run += v;
            }
        parallel_chunks(n, static_cast<std::size_t>(t), t, [&](std::size_t b, std::size_t e, std::size_t c) {
            std::size_t* h = hist.data() + c * kBuckets;
            for (std::size_t i = b; i < e; ++i) {
                std::size_t pos = h[(keys[i] >> shift) & (kBuckets - 1)]++;
                keys_tmp[pos] = keys[i];
                if constexpr (kPayload) pay_tmp[pos] = payload[i];
            }
        });
        keys.swap(keys_tmp);
        if constexpr (kPayload) payload.swap(pay_tmp);
    }
}

// Runs of equal keys in a sorted array, counted over `chunks` equal chunks of [0, n) (the
// chunking of parallel_chunks): returns starts with starts[c] = runs begun before chunk c and
// starts[chunks] = number of runs, so chunk c can number the runs it begins from starts[c].
template <class KV>
std::vector<std::size_t> run_starts(const KV& keys, std::size_t chunks, int threads) {
    std::vector<std::size_t> starts(chunks + 1, 0);
    parallel_chunks(keys.size(), chunks, threads, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::size_t s = 0;
        for (std::size_t i = b; i < e; ++i) s += (i == 0 || keys[i] != keys[i - 1]);
        starts[c + 1] = s;
    });
    for (std::size_t c = 0; c < chunks; ++c) starts[c + 1] += starts[c];
    return starts;
}

}  // namespace overseg
