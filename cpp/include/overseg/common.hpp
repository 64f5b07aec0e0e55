// Shared plumbing for every kernel: thread-count resolution and a deterministic
// static-partition parallel_for over std::thread (no OpenMP: a second OpenMP runtime
// in a process that also loads torch can abort it).
//
// Determinism: parallel_for splits [0, n) into `threads` contiguous chunks whose
// bounds depend only on n and the chunk count. Kernels that need results independent
// of the thread count either write disjoint outputs per index, or combine per-chunk
// partial results in chunk order over a chunking that does not depend on `threads`
// (see fixed_chunks).
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace overseg {

using index_t = std::int64_t;

// 0 (or negative) means "all hardware threads".
inline int resolve_threads(int threads) {
    if (threads > 0) return threads;
    unsigned hw = std::thread::hardware_concurrency();
    return hw == 0 ? 1 : static_cast<int>(hw);
}

// Calls fn(begin, end, chunk) on `chunks` contiguous ranges covering [0, n), running
// at most `threads` of them at once. Exceptions thrown in workers are rethrown here.
template <class Fn>
void parallel_chunks(std::size_t n, std::size_t chunks, int threads, Fn&& fn) {
    if (n == 0 || chunks == 0) return;
    chunks = std::min(chunks, n);
    const int t = std::max(1, std::min<int>(resolve_threads(threads), static_cast<int>(chunks)));
    auto bounds = [&](std::size_t c) { return n * c / chunks; };
    if (t == 1) {
        for (std::size_t c = 0; c < chunks; ++c) fn(bounds(c), bounds(c + 1), c);
        return;
    }
    std::vector<std::exception_ptr> errors(static_cast<std::size_t>(t));
    std::vector<std::thread> pool;
    pool.reserve(static_cast<std::size_t>(t));
    for (int w = 0; w < t; ++w) {
        pool.emplace_back([&, w]() {
            try {
                for (std::size_t c = static_cast<std::size_t>(w); c < chunks; c += static_cast<std::size_t>(t))
                    fn(bounds(c), bounds(c + 1), c);
            } catch (...) {
                errors[static_cast<std::size_t>(w)] = std::current_exception();
            }
        });
    }
    for (auto& th : pool) th.join();
    for (auto& e : errors)
        if (e) std::rethrow_exception(e);
}

// One chunk per thread: fn(begin, end, thread_index). Use when the output per index
// does not depend on how the range is split.
template <class Fn>
void parallel_for(std::size_t n, int threads, Fn&& fn) {
    const int t = resolve_threads(threads);
    parallel_chunks(n, static_cast<std::size_t>(t), t, std::forward<Fn>(fn));
}

// A chunk count that depends on n only (not on the thread count), for reductions whose
// partial results are combined in chunk order and must not change with `threads`.
inline std::size_t fixed_chunks(std::size_t n, std::size_t grain = 65536, std::size_t max_chunks = 256) {
    if (n == 0) return 0;
    return std::max<std::size_t>(1, std::min(max_chunks, (n + grain - 1) / grain));
}

// Reserves room for n elements; on Linux, large buffers are marked for transparent huge
// pages before their first touch (one fault per 2 MiB instead of per 4 KiB page).
template <class V>
void reserve_big(V& v, std::size_t n) {
    v.reserve(n);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    const std::size_t bytes = v.capacity() * sizeof(typename V::value_type);
    if (bytes < (std::size_t(16) << 20)) return;
    constexpr std::uintptr_t kHuge = std::uintptr_t(1) << 21;
    const std::uintptr_t b = (reinterpret_cast<std::uintptr_t>(v.data()) + kHuge - 1) & ~(kHuge - 1);
    const std::uintptr_t e = (reinterpret_cast<std::uintptr_t>(v.data()) + bytes) & ~(kHuge - 1);
    if (e > b) madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);  // advice only: errors ignored
#endif
}

// v.resize(n) / v.assign(n, value) into a buffer reserved by reserve_big (first touch after the advice).
template <class V>
void resize_big(V& v, std::size_t n) {
    reserve_big(v, n);
    v.resize(n);
}
template <class V>
void assign_big(V& v, std::size_t n, const typename V::value_type& value) {
    reserve_big(v, n);
    v.assign(n, value);
}

// v.assign(n, value) with the fill (the first touch of a fresh buffer: its page faults)
// split over the threads. V: a RawVector (no_init.hpp), whose resize leaves the elements
// for the threads; a std::vector is zeroed by resize first (correct, not faster).
template <class V>
void assign_big_parallel(V& v, std::size_t n, const typename V::value_type& value, int threads) {
    resize_big(v, n);
    const int t = n < (std::size_t(1) << 16) ? 1 : threads;
    parallel_for(n, t, [&](std::size_t b, std::size_t e, std::size_t) { std::fill(v.data() + b, v.data() + e, value); });
}

inline void require(bool ok, const std::string& message) {
    if (!ok) throw std::invalid_argument(message);
}

}  // namespace overseg
