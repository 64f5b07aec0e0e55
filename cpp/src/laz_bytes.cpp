#include "overseg/laz_bytes.hpp"

#include <array>
#include <string>

namespace overseg {

namespace {

constexpr std::uint32_t kLengthShift = 15;            // DM__LengthShift
constexpr std::uint32_t kMaxCount = 1u << kLengthShift;  // DM__MaxCount
constexpr std::uint32_t kMinLength = 0x01000000u;     // AC__MinLength
constexpr std::uint32_t kSymbols = 256;

// The adaptive frequency model of LASzip's ArithmeticModel (encoder side: no decoder table).
struct ByteModel {
    std::array<std::uint32_t, kSymbols + 1> distribution{};
    std::array<std::uint32_t, kSymbols> count{};
    std::uint32_t total = 0, cycle = 0, until_update = 0;

    void init() {
        count.fill(1);
        total = 0;
        cycle = kSymbols;
        update();
        cycle = until_update = (kSymbols + 6) >> 1;
    }

    void update() {
        total += cycle;
        if (total > kMaxCount) {  // halve the counts
            total = 0;
            for (auto& c : count) total += (c = (c + 1) >> 1);
        }
        const std::uint32_t scale = 0x80000000u / total;
        std::uint32_t sum = 0;
        for (std::uint32_t k = 0; k < kSymbols; ++k) {
            distribution[k] = (scale * sum) >> (31 - kLengthShift);
            sum += count[k];
        }
        cycle = (5 * cycle) >> 2;
        const std::uint32_t max_cycle = (kSymbols + 6) << 3;
        if (cycle > max_cycle) cycle = max_cycle;
        until_update = cycle;
    }
};

// LASzip's ArithmeticEncoder writing into a growing buffer (its two-half ring buffer only
// batches the writes; the bytes are the same).
class ByteEncoder {
public:
    explicit ByteEncoder(std::vector<std::uint8_t>& out) : out_(out), start_(out.size()) {}

    void encode(ByteModel& m, std::uint32_t sym) {
        const std::uint32_t init_base = base_;
        std::uint32_t x;
        if (sym == kSymbols - 1) {
            x = m.distribution[sym] * (length_ >> kLengthShift);
            base_ += x;
            length_ -= x;
        } else {
            length_ >>= kLengthShift;
            x = m.distribution[sym] * length_;
            base_ += x;
            length_ = m.distribution[sym + 1] * length_ - x;
        }
        if (init_base > base_) carry();
        if (length_ < kMinLength) renorm();
        ++m.count[sym];
        if (--m.until_update == 0) m.update();
    }

    void done() {
        const std::uint32_t init_base = base_;
        bool another_byte = true;
        if (length_ > 2 * kMinLength) {
            base_ += kMinLength;
            length_ = kMinLength >> 1;
        } else {
            base_ += kMinLength >> 1;
            length_ = kMinLength >> 9;
            another_byte = false;
        }
        if (init_base > base_) carry();
        renorm();
        // the decoder reads whole 32-bit words ahead: pad as LASzip does
        out_.push_back(0);
        out_.push_back(0);
        if (another_byte) out_.push_back(0);
    }

private:
    void carry() {
        std::size_t i = out_.size();
        while (i > start_ && out_[i - 1] == 0xFF) out_[--i] = 0;
        if (i > start_) ++out_[i - 1];
    }

    void renorm() {
        do {
            out_.push_back(static_cast<std::uint8_t>(base_ >> 24));
            base_ <<= 8;
            length_ <<= 8;
        } while (length_ < kMinLength);
    }

    std::vector<std::uint8_t>& out_;
    std::size_t start_;
    std::uint32_t base_ = 0;
    std::uint32_t length_ = 0xFFFFFFFFu;
};

// Byte column j of points [s, e) into out; returns whether it ever changed (else out
// is left as it was: an empty layer).
bool encode_layer(const std::uint8_t* values, std::size_t m, std::size_t j, const std::uint8_t* contexts,
                  std::size_t s, std::size_t e, std::vector<std::uint8_t>& out, std::vector<ByteModel>& models) {
    const std::uint8_t first = values[s * m + j];
    bool changes = false;
    for (std::size_t p = s + 1; p < e && !changes; ++p) changes = values[p * m + j] != first;
    if (!changes) return false;
    std::array<bool, 4> used{};
    std::array<std::uint8_t, 4> last{};
    unsigned ctx = contexts ? contexts[s] : 0u;
    used[ctx] = true;
    last[ctx] = first;
    models[ctx].init();
    ByteEncoder enc(out);
    for (std::size_t p = s + 1; p < e; ++p) {
        const unsigned c = contexts ? contexts[p] : 0u;
        std::uint8_t* lp = &last[ctx];
        if (c != ctx) {
            ctx = c;
            if (!used[c]) {
                used[c] = true;
                models[c].init();
                last[c] = *lp;
                lp = &last[c];
            }
        }
        const std::uint8_t v = values[p * m + j];
        enc.encode(models[c], static_cast<std::uint8_t>(v - *lp));
        *lp = v;
    }
    enc.done();
    return true;
}

}  // namespace

ByteLayers encode_byte_layers(const std::uint8_t* values, std::size_t n, std::size_t m,
                              const std::uint8_t* contexts, const index_t* chunk_starts,
                              std::size_t chunks, int threads) {
    require(chunks >= 1 || n == 0, "chunk_starts must hold at least two offsets");
    if (chunks >= 1) {
        require(chunk_starts[0] == 0 && chunk_starts[chunks] == static_cast<index_t>(n),
                "chunk_starts must start at 0 and end at the number of points");
        for (std::size_t c = 0; c < chunks; ++c)
            require(chunk_starts[c + 1] > chunk_starts[c], "chunk_starts must be strictly increasing");
    }
    if (contexts)
        for (std::size_t p = 0; p < n; ++p)
            require(contexts[p] < 4, "scanner channels must be 0..3, got " + std::to_string(contexts[p]));
    ByteLayers res;
    res.sizes.assign(chunks * m, 0);
    std::vector<std::vector<std::uint8_t>> parts(chunks);
    parallel_chunks(chunks, chunks, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        std::vector<ByteModel> models(4);
        for (std::size_t c = b; c < e; ++c) {
            const auto s = static_cast<std::size_t>(chunk_starts[c]);
            const auto t = static_cast<std::size_t>(chunk_starts[c + 1]);
            auto& out = parts[c];
            out.reserve((t - s) * m / 2 + 16);
            for (std::size_t j = 0; j < m; ++j) {
                const std::size_t before = out.size();
                encode_layer(values, m, j, contexts, s, t, out, models);
                res.sizes[c * m + j] = static_cast<std::uint32_t>(out.size() - before);
            }
        }
    });
    std::size_t total = 0;
    for (const auto& p : parts) total += p.size();
    res.data.reserve(total);
    for (auto& p : parts) {
        res.data.insert(res.data.end(), p.begin(), p.end());
        std::vector<std::uint8_t>().swap(p);
    }
    return res;
}

}  // namespace overseg
