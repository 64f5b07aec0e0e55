#include "overseg/knn_edges.hpp"

#include <algorithm>
#include <cstring>
#include <limits>
#include <stdexcept>

#include "overseg/prefetch.hpp"
#include "overseg/radix.hpp"

namespace overseg {

namespace {

constexpr std::uint32_t kNoNode = 0xFFFFFFFFu;
constexpr std::size_t kAhead = 2;  // rows ahead whose listed rows are prefetched

inline void cas(std::uint32_t& a, std::uint32_t& b) {
    const std::uint32_t lo = std::min(a, b), hi = std::max(a, b);
    a = lo;
    b = hi;
}

// Sorts v[0, 8) (branch-free network of 19 compare-exchanges).
inline void sort8(std::uint32_t* v) {
    cas(v[0], v[2]), cas(v[1], v[3]), cas(v[4], v[6]), cas(v[5], v[7]);
    cas(v[0], v[4]), cas(v[1], v[5]), cas(v[2], v[6]), cas(v[3], v[7]);
    cas(v[0], v[1]), cas(v[2], v[3]), cas(v[4], v[5]), cas(v[6], v[7]);
    cas(v[2], v[4]), cas(v[3], v[5]);
    cas(v[1], v[4]), cas(v[3], v[6]);
    cas(v[1], v[2]), cas(v[3], v[4]), cas(v[5], v[6]);
}

// Pass 1 of knn_edges over rows [b, e): returns the number of entries v > i of the rows
// (repeats included) and appends the pairs (u, i) of entries u < i whose row u does not
// list i. K: the row length when fixed at compile time (0: k).
template <std::size_t K, class I>
std::size_t edges_scan(const I* tab, std::size_t n, std::size_t k, std::size_t st, std::size_t b, std::size_t e,
                       std::vector<std::uint32_t>& rev) {
    const std::size_t kk = K ? K : k;
    std::vector<std::uint32_t> low_buf(kk);
    std::uint32_t* low = low_buf.data();
    std::size_t own_n = 0;
    for (std::size_t i = b; i < e; ++i) {
        if (i + kAhead < e) prefetch_rows(tab, st, n, tab + (i + kAhead) * st, kk);  // rows searched soon
        const I* row = tab + i * st;
        const I self = static_cast<I>(i);
        bool bad = false;
        for (std::size_t j = 0; j < kk; ++j) {
            own_n += row[j] > self;
            bad |= row[j] >= static_cast<I>(n);
        }
        if (bad) throw std::invalid_argument("neighbour index out of range");
        // The entries 0 <= v < i (a coin flip each) compacted first without branches, then
        // searched; only the rare unlisted pairs branch.
        std::size_t nl = 0;
        for (std::size_t j = 0; j < kk; ++j) {
            const I v = row[j];
            low[nl] = static_cast<std::uint32_t>(v);
            nl += static_cast<std::size_t>((v >= 0) & (v < self));
        }
        for (std::size_t t = 0; t < nl; ++t) {
            const I* urow = tab + static_cast<std::size_t>(low[t]) * st;
            I hit = 0;
            for (std::size_t x = 0; x < kk; ++x) hit |= static_cast<I>(urow[x] == self);
            if (hit) continue;
            rev.push_back(low[t]);
            rev.push_back(static_cast<std::uint32_t>(i));
        }
    }
    return own_n;
}

// Pass 2 over rows [b, e): writes the sorted unique partners of every node (its entries
// v > i merged with its pairs rkey/rval[r, re), sorted by partner) from o; returns the end.
template <std::size_t K, class I, class O>
O* edges_write(const I* tab, std::size_t k, std::size_t st, std::size_t b, std::size_t e,
               const std::uint32_t* rkey, const std::uint32_t* rval, std::size_t r, std::size_t re, O* o) {
    const std::size_t kk = K ? K : k;
    std::vector<std::uint32_t> own_buf(std::max<std::size_t>(kk, 8));
    std::uint32_t* own = own_buf.data();
    for (std::size_t i = b; i < e; ++i) {
        const I* row = tab + i * st;
        const I self = static_cast<I>(i);
        std::size_t m = 0;
        for (std::size_t j = 0; j < kk; ++j) {  // branch-free compaction of the entries v > i
            own[m] = static_cast<std::uint32_t>(row[j]);
            m += row[j] > self;
        }
        if (kk <= 8) {
            for (std::size_t x = m; x < 8; ++x) own[x] = kNoNode;
            sort8(own);
        } else if (m > 16) {
            std::sort(own, own + m);
        } else {
            for (std::size_t x = 1; x < m; ++x) {
                const std::uint32_t v = own[x];
                std::size_t y = x;
                for (; y > 0 && own[y - 1] > v; --y) own[y] = own[y - 1];
                own[y] = v;
            }
        }
        const O a = static_cast<O>(i);
        std::uint32_t last = kNoNode;
        if (r == re || rkey[r] != i) {  // no pairs: the sorted entries, repeats skipped
            for (std::size_t x = 0; x < m; ++x) {
                const std::uint32_t v = own[x];
                o[0] = a;
                o[1] = static_cast<O>(v);
                o += 2 * static_cast<std::size_t>(v != last);
                last = v;
            }
            continue;
        }
        std::size_t x = 0;
        while (x < m || (r < re && rkey[r] == i)) {
            std::uint32_t v;
            if (x < m && (!(r < re && rkey[r] == i) || own[x] < rval[r]))
                v = own[x++];
            else
                v = rval[r++];
            if (v == last) continue;
            last = v;
            *o++ = a;
            *o++ = static_cast<O>(v);
        }
    }
    return o;
}

}  // namespace

template <class I, class O>
RawVector<O> knn_edges_as(const I* indices, std::size_t n, std::size_t k, int threads, std::size_t stride) {
    RawVector<O> out;  // every pair written by the threads of pass 2 (no serial zeroing)
    if (n == 0 || k == 0) return out;
    if (stride == 0) stride = k;
    require(stride >= k, "knn_edges: row stride smaller than k");
    require(n < static_cast<std::size_t>(kNoNode), "knn_edges supports at most 2^32 - 2 nodes");
    const int workers = resolve_threads(threads);
    const std::size_t chunks = fixed_chunks(n, 16384, 1024);
    // The partners b > a of node a are (1) the entries b > a of row a and (2) the rows b > a
    // that list a while row a does not list b. Part (1) needs no search; part (2) is found
    // from row b (entry a < b, row a searched for b) and kept as pairs (a, b), produced in
    // increasing b per chunk and stably sorted by a, so every node's part (2) is sorted.
    // The parts are disjoint; part (1) is sorted per row and both are merged in place.
    std::vector<std::vector<std::uint32_t>> rev_part(chunks);  // (a, b) pairs, interleaved
    std::vector<std::size_t> own_total(chunks + 1, 0);
    parallel_chunks(n, chunks, workers, [&](std::size_t b, std::size_t e, std::size_t c) {
        std::vector<std::uint32_t>& rev = rev_part[c];
        if (k == 8)
            own_total[c + 1] = edges_scan<8>(indices, n, k, stride, b, e, rev);
        else if (k == 16)
            own_total[c + 1] = edges_scan<16>(indices, n, k, stride, b, e, rev);
        else
            own_total[c + 1] = edges_scan<0>(indices, n, k, stride, b, e, rev);
    });
    // Part (2) of all nodes: stable sort by a of the pairs in chunk (= b) order, repeats
    // (a row listing a node twice) dropped.
    std::size_t nrev = 0;
    for (const auto& v : rev_part) nrev += v.size() / 2;
    RawVector<std::uint32_t> rkey, rval;  // written in full below
    resize_big(rkey, nrev);
    resize_big(rval, nrev);
    {
        std::size_t o = 0;
        for (auto& v : rev_part) {
            for (std::size_t x = 0; x < v.size(); x += 2, ++o) {
                rkey[o] = v[x];
                rval[o] = v[x + 1];
            }
            std::vector<std::uint32_t>().swap(v);
        }
    }
    radix_sort_pairs(rkey, rval, bit_width_u64(n), threads);  // node ids < 2^32 - 1: 32-bit keys
    {
        std::size_t u = 0;
        for (std::size_t x = 0; x < nrev; ++x)
            if (u == 0 || rkey[x] != rkey[u - 1] || rval[x] != rval[u - 1]) {
                rkey[u] = rkey[x];
                rval[u] = rval[x];
                ++u;
            }
        nrev = u;
    }
    // Room per chunk: its part (1) entries (repeats included) plus its nodes' part (2).
    std::vector<std::size_t> rev_begin(chunks + 1), offset(chunks + 1, 0), written(chunks, 0);
    for (std::size_t c = 0; c <= chunks; ++c)
        rev_begin[c] = static_cast<std::size_t>(
            std::lower_bound(rkey.begin(), rkey.begin() + static_cast<std::ptrdiff_t>(nrev),
                             static_cast<std::uint32_t>(n * c / chunks)) - rkey.begin());
    for (std::size_t c = 0; c < chunks; ++c)
        offset[c + 1] = offset[c] + own_total[c + 1] + (rev_begin[c + 1] - rev_begin[c]);
    resize_big(out, offset[chunks] * 2);
    parallel_chunks(n, chunks, workers, [&](std::size_t b, std::size_t e, std::size_t c) {
        O* o = out.data() + offset[c] * 2;
        O* end;
        if (k == 8)
            end = edges_write<8>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        else if (k == 16)
            end = edges_write<16>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        else
            end = edges_write<0>(indices, k, stride, b, e, rkey.data(), rval.data(), rev_begin[c], rev_begin[c + 1], o);
        written[c] = static_cast<std::size_t>(end - o) / 2;
    });
    // Rows with repeated entries leave gaps: close them (in order).
    std::size_t total = 0;
    for (std::size_t c = 0; c < chunks; ++c) {
        if (total != offset[c] && written[c])
            std::memmove(out.data() + total * 2, out.data() + offset[c] * 2, written[c] * 2 * sizeof(O));
        total += written[c];
    }
    out.resize(total * 2);
    return out;
}

template <class I>
RawVector<index_t> knn_edges(const I* indices, std::size_t n, std::size_t k, int threads, std::size_t stride) {
    return knn_edges_as<I, index_t>(indices, n, k, threads, stride);
}

template <class I>
RawVector<std::int32_t> knn_edges32(const I* indices, std::size_t n, std::size_t k, int threads,
                                      std::size_t stride) {
    require(n <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()),
            "knn_edges32: int32 edges need fewer than 2^31 nodes");
    return knn_edges_as<I, std::int32_t>(indices, n, k, threads, stride);
}

template RawVector<index_t> knn_edges<index_t>(const index_t*, std::size_t, std::size_t, int, std::size_t);
template RawVector<index_t> knn_edges<std::int32_t>(const std::int32_t*, std::size_t, std::size_t, int,
                                                      std::size_t);
template RawVector<std::int32_t> knn_edges32<index_t>(const index_t*, std::size_t, std::size_t, int,
                                                        std::size_t);
template RawVector<std::int32_t> knn_edges32<std::int32_t>(const std::int32_t*, std::size_t, std::size_t, int,
                                                             std::size_t);

}  // namespace overseg
