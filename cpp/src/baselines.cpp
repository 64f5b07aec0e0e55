// Classical baselines: VCCS supervoxels and a greedy l0 (Potts) partition. See
// overseg/baselines.hpp for the algorithms, their cost and references.
#include "overseg/baselines.hpp"

#include <Eigen/Dense>

#include "overseg/csr.hpp"
#include "overseg/union_find.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <deque>
#include <limits>
#include <queue>
#include <stdexcept>
#include <tuple>
#include <unordered_map>
#include <utility>
#include <vector>

namespace overseg {
namespace {

// Hash of integer voxel coordinates -> voxel index.
class VoxelIndex {
public:
    VoxelIndex(const std::int32_t* coords, std::size_t m) : coords_(coords) {
        for (int a = 0; a < 3; ++a) {
            lo_[a] = std::numeric_limits<std::int64_t>::max();
            std::int64_t hi = std::numeric_limits<std::int64_t>::min();
            for (std::size_t i = 0; i < m; ++i) {
                lo_[a] = std::min<std::int64_t>(lo_[a], coords[3 * i + a]);
                hi = std::max<std::int64_t>(hi, coords[3 * i + a]);
            }
            if (m == 0) { lo_[a] = 0; hi = 0; }
            // one voxel of margin on each side so that neighbour keys never wrap
            lo_[a] -= 2;
            require(hi - lo_[a] + 3 < (std::int64_t(1) << 21), "vccs: voxel coordinate range exceeds 2^21 voxels per axis");
        }
        std::size_t cap = 16;
        while (cap < 2 * m + 16) cap <<= 1;
        mask_ = cap - 1;
        keys_.assign(cap, kEmpty);
        vals_.assign(cap, -1);
        for (std::size_t i = 0; i < m; ++i) {
            const std::uint64_t k = key(coords[3 * i], coords[3 * i + 1], coords[3 * i + 2]);
            std::size_t h = slot(k);
            while (keys_[h] != kEmpty && keys_[h] != k) h = (h + 1) & mask_;
            require(keys_[h] == kEmpty, "vccs: voxel coordinates must be unique");
            keys_[h] = k;
            vals_[h] = static_cast<index_t>(i);
        }
    }
    std::uint64_t key(std::int64_t x, std::int64_t y, std::int64_t z) const {
        return (std::uint64_t(x - lo_[0]) << 42) | (std::uint64_t(y - lo_[1]) << 21) | std::uint64_t(z - lo_[2]);
    }
    bool inside(std::int64_t x, std::int64_t y, std::int64_t z) const {
        const std::int64_t lim = std::int64_t(1) << 21;
        return x - lo_[0] >= 0 && y - lo_[1] >= 0 && z - lo_[2] >= 0 && x - lo_[0] < lim && y - lo_[1] < lim &&
               z - lo_[2] < lim;
    }
    index_t find(std::int64_t x, std::int64_t y, std::int64_t z) const {
        if (!inside(x, y, z)) return -1;
        const std::uint64_t k = key(x, y, z);
        std::size_t h = slot(k);
        while (true) {
            const std::uint64_t kk = keys_[h];
            if (kk == k) return vals_[h];
            if (kk == kEmpty) return -1;
            h = (h + 1) & mask_;
        }
    }

private:
    static constexpr std::uint64_t kEmpty = ~std::uint64_t(0);
    std::size_t slot(std::uint64_t k) const {
        k ^= k >> 33;
        k *= 0xff51afd7ed558ccdULL;
        k ^= k >> 33;
        return static_cast<std::size_t>(k) & mask_;
    }
    const std::int32_t* coords_;
    std::int64_t lo_[3];
    std::size_t mask_ = 0;
    std::vector<std::uint64_t> keys_;
    std::vector<index_t> vals_;
};

Csr build_adjacency(const std::int32_t* coords, std::size_t m, const VoxelIndex& idx, int threads) {
    Csr g;
    g.offsets.assign(m + 1, 0);
    std::vector<std::array<index_t, 26>> nb(m);
    std::vector<std::uint8_t> cnt(m, 0);
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const std::int64_t x = coords[3 * i], y = coords[3 * i + 1], z = coords[3 * i + 2];
            std::uint8_t c = 0;
            for (int dx = -1; dx <= 1; ++dx)
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dz = -1; dz <= 1; ++dz) {
                        if (!dx && !dy && !dz) continue;
                        index_t j = idx.find(x + dx, y + dy, z + dz);
                        if (j >= 0) nb[i][c++] = j;
                    }
            cnt[i] = c;
        }
    });
    for (std::size_t i = 0; i < m; ++i) g.offsets[i + 1] = g.offsets[i] + cnt[i];
    g.targets.resize(static_cast<std::size_t>(g.offsets[m]));
    for (std::size_t i = 0; i < m; ++i) {
        std::sort(nb[i].begin(), nb[i].begin() + cnt[i]);
        std::copy(nb[i].begin(), nb[i].begin() + cnt[i], g.targets.begin() + g.offsets[i]);
    }
    return g;
}

std::vector<float> block_normals(const double* c, const std::int32_t* coords, std::size_t m, const VoxelIndex& idx,
                                 int threads) {
    std::vector<float> normals(3 * m, 0.0f);
    parallel_for(m, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const std::int64_t x = coords[3 * i], y = coords[3 * i + 1], z = coords[3 * i + 2];
            Eigen::Vector3d mean = Eigen::Vector3d::Zero();
            Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
            int k = 0;
            const Eigen::Vector3d ref(c[3 * i], c[3 * i + 1], c[3 * i + 2]);
            for (int dx = -2; dx <= 2; ++dx)
                for (int dy = -2; dy <= 2; ++dy)
                    for (int dz = -2; dz <= 2; ++dz) {
                        index_t j = idx.find(x + dx, y + dy, z + dz);
                        if (j < 0) continue;
                        Eigen::Vector3d p(c[3 * j] - ref[0], c[3 * j + 1] - ref[1], c[3 * j + 2] - ref[2]);
                        mean += p;
                        cov += p * p.transpose();
                        ++k;
                    }
            Eigen::Vector3d n(0.0, 0.0, 1.0);
            if (k >= 3) {
                mean /= k;
                cov = cov / k - mean * mean.transpose();
                Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
                n = es.eigenvectors().col(0);
                if (!n.allFinite() || n.norm() < 1e-12) n = Eigen::Vector3d(0.0, 0.0, 1.0);
                n.normalize();
            }
            for (int a = 0; a < 3; ++a) normals[3 * i + a] = static_cast<float>(n[a]);
        }
    });
    return normals;
}

struct Supervoxel {
    double xyz[3] = {0, 0, 0};
    double nrm[3] = {0, 0, 1};
    double col[3] = {0, 0, 0};
    std::vector<index_t> frontier;
};

class VccsSolver {
public:
    VccsSolver(const double* c, const float* n, const float* col, std::size_t m, const Csr& g, const VccsParams& p)
        : c_(c), n_(n), col_(col), m_(m), g_(g), p_(p) {
        ws_ = p.spatial_importance / (3.0 * p.seed_resolution * p.seed_resolution);
        wn_ = p.normal_importance;
        wc_ = col ? p.color_importance : 0.0;
    }

    double dist2(index_t v, const Supervoxel& s) const {
        double ds = 0.0, dc = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double t = c_[3 * v + a] - s.xyz[a];
            ds += t * t;
        }
        const double dot = n_[3 * v] * s.nrm[0] + n_[3 * v + 1] * s.nrm[1] + n_[3 * v + 2] * s.nrm[2];
        const double dn = 1.0 - std::min(1.0, std::fabs(dot));
        if (wc_ > 0.0) {
            for (int a = 0; a < 3; ++a) {
                const double t = col_[3 * v + a] - s.col[a];
                dc += t * t;
            }
        }
        return ws_ * ds + wn_ * dn * dn + wc_ * dc;
    }

    void set_from_voxel(Supervoxel& s, index_t v) const {
        for (int a = 0; a < 3; ++a) {
            s.xyz[a] = c_[3 * v + a];
            s.nrm[a] = n_[3 * v + a];
            s.col[a] = col_ ? col_[3 * v + a] : 0.0;
        }
    }

    // Grows all supervoxels from the given seeds; fills owner.
    void grow(std::vector<Supervoxel>& svs, const std::vector<index_t>& seeds, int rounds) {
        owner.assign(m_, -1);
        dist.assign(m_, std::numeric_limits<double>::infinity());
        for (std::size_t s = 0; s < svs.size(); ++s) {
            const index_t v = seeds[s];
            set_from_voxel(svs[s], v);
            svs[s].frontier.assign(1, v);
            owner[v] = static_cast<index_t>(s);
            dist[v] = 0.0;
        }
        std::vector<index_t> next;
        for (int r = 0; r < rounds; ++r) {
            bool grew = false;
            for (std::size_t s = 0; s < svs.size(); ++s) {
                Supervoxel& sv = svs[s];
                next.clear();
                for (index_t v : sv.frontier) {
                    if (owner[v] != static_cast<index_t>(s)) continue;
                    for (index_t k = g_.offsets[v]; k < g_.offsets[v + 1]; ++k) {
                        const index_t u = g_.targets[k];
                        if (owner[u] == static_cast<index_t>(s)) continue;
                        const double d = dist2(u, sv);
                        if (d < dist[u]) {
                            dist[u] = d;
                            owner[u] = static_cast<index_t>(s);
                            next.push_back(u);
                        }
                    }
                }
                sv.frontier.swap(next);
                grew = grew || !sv.frontier.empty();
            }
            update_centroids(svs);
            if (!grew) break;
        }
    }

    void update_centroids(std::vector<Supervoxel>& svs) const {
        const std::size_t k = svs.size();
        std::vector<double> acc(k * 10, 0.0);
        for (std::size_t v = 0; v < m_; ++v) {
            const index_t s = owner[v];
            if (s < 0) continue;
            double* a = &acc[10 * static_cast<std::size_t>(s)];
            const Supervoxel& sv = svs[static_cast<std::size_t>(s)];
            const double dot = n_[3 * v] * sv.nrm[0] + n_[3 * v + 1] * sv.nrm[1] + n_[3 * v + 2] * sv.nrm[2];
            const double sign = dot < 0 ? -1.0 : 1.0;
            for (int q = 0; q < 3; ++q) {
                a[q] += c_[3 * v + q];
                a[3 + q] += sign * n_[3 * v + q];
                a[6 + q] += col_ ? col_[3 * v + q] : 0.0;
            }
            a[9] += 1.0;
        }
        for (std::size_t s = 0; s < k; ++s) {
            const double* a = &acc[10 * s];
            if (a[9] <= 0) continue;
            double nn = 0.0;
            for (int q = 0; q < 3; ++q) {
                svs[s].xyz[q] = a[q] / a[9];
                svs[s].col[q] = a[6 + q] / a[9];
                nn += a[3 + q] * a[3 + q];
            }
            nn = std::sqrt(nn);
            if (nn > 1e-12)
                for (int q = 0; q < 3; ++q) svs[s].nrm[q] = a[3 + q] / nn;
        }
    }

    std::vector<index_t> owner;
    std::vector<double> dist;

private:
    const double* c_;
    const float* n_;
    const float* col_;
    std::size_t m_;
    const Csr& g_;
    VccsParams p_;
    double ws_, wn_, wc_;
};

std::vector<index_t> renumber_by_first(const std::vector<index_t>& lab) {
    std::unordered_map<index_t, index_t> ids;
    ids.reserve(lab.size() / 4 + 1);
    std::vector<index_t> out(lab.size());
    for (std::size_t i = 0; i < lab.size(); ++i) {
        auto it = ids.find(lab[i]);
        if (it == ids.end()) it = ids.emplace(lab[i], static_cast<index_t>(ids.size())).first;
        out[i] = it->second;
    }
    return out;
}

// Nearest owned voxel queries (Euclidean over centroids): owned voxels bucketed in coarse
// cells of kCoarse voxels; rings of coarse cells are searched outwards until a hit, then one
// more ring (a nearer centroid may sit there); a scan of all owned voxels when rings run out.
class OwnedLocator {
public:
    static constexpr int kCoarse = 8;
    OwnedLocator(const std::vector<index_t>& owner, const double* c, const std::int32_t* coords, std::size_t m)
        : c_(c), coords_(coords) {
        for (std::size_t v = 0; v < m; ++v) {
            if (owner[v] < 0) continue;
            owned_.push_back(static_cast<index_t>(v));
            buckets_[key(cell(coords[3 * v]), cell(coords[3 * v + 1]), cell(coords[3 * v + 2]))].push_back(
                static_cast<index_t>(v));
        }
        for (int a = 0; a < 3; ++a) {
            lo_[a] = std::numeric_limits<std::int64_t>::max();
            hi_[a] = std::numeric_limits<std::int64_t>::min();
        }
        for (index_t v : owned_)
            for (int a = 0; a < 3; ++a) {
                lo_[a] = std::min(lo_[a], cell(coords[3 * v + a]));
                hi_[a] = std::max(hi_[a], cell(coords[3 * v + a]));
            }
    }
    index_t nearest(index_t v) const {
        if (owned_.empty()) return -1;
        const std::int64_t cx = cell(coords_[3 * v]), cy = cell(coords_[3 * v + 1]), cz = cell(coords_[3 * v + 2]);
        std::int64_t span = 0;
        for (int a = 0; a < 3; ++a) {
            const std::int64_t q = a == 0 ? cx : (a == 1 ? cy : cz);
            span = std::max({span, std::abs(q - lo_[a]), std::abs(q - hi_[a])});
        }
        index_t best = -1;
        double best_d = std::numeric_limits<double>::infinity();
        int found_at = -1;
        for (std::int64_t r = 0; r <= span; ++r) {
            if (found_at >= 0 && r > found_at + 1) break;
            if ((2 * r + 1) * (2 * r + 1) * 6 > static_cast<std::int64_t>(owned_.size()) + 64) {
                scan_all(v, best, best_d);
                return best;
            }
            for (std::int64_t dx = -r; dx <= r; ++dx)
                for (std::int64_t dy = -r; dy <= r; ++dy)
                    for (std::int64_t dz = -r; dz <= r; ++dz) {
                        if (std::max({std::abs(dx), std::abs(dy), std::abs(dz)}) != r) continue;
                        auto it = buckets_.find(key(cx + dx, cy + dy, cz + dz));
                        if (it == buckets_.end()) continue;
                        for (index_t j : it->second) consider(v, j, best, best_d);
                    }
            if (best >= 0 && found_at < 0) found_at = static_cast<int>(r);
        }
        if (best < 0) scan_all(v, best, best_d);
        return best;
    }

private:
    static std::int64_t cell(std::int64_t q) { return q >= 0 ? q / kCoarse : -((-q + kCoarse - 1) / kCoarse); }
    static std::uint64_t key(std::int64_t x, std::int64_t y, std::int64_t z) {
        const std::uint64_t off = std::uint64_t(1) << 20;
        return ((std::uint64_t(x) + off) & 0x1FFFFF) << 42 | ((std::uint64_t(y) + off) & 0x1FFFFF) << 21 |
               ((std::uint64_t(z) + off) & 0x1FFFFF);
    }
    void consider(index_t v, index_t j, index_t& best, double& best_d) const {
        double d = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double t = c_[3 * j + a] - c_[3 * v + a];
            d += t * t;
        }
        if (d < best_d || (d == best_d && j < best)) {
            best_d = d;
            best = j;
        }
    }
    void scan_all(index_t v, index_t& best, double& best_d) const {
        for (index_t j : owned_) consider(v, j, best, best_d);
    }
    const double* c_;
    const std::int32_t* coords_;
    std::vector<index_t> owned_;
    std::unordered_map<std::uint64_t, std::vector<index_t>> buckets_;
    std::int64_t lo_[3], hi_[3];
};

// Attach unowned voxels, then make every label 26-connected (see header).
std::vector<index_t> vccs_cleanup(std::vector<index_t> owner, const Csr& g, std::size_t m, const double* c,
                                  const std::int32_t* coords, const VoxelIndex& idx, double min_count) {
    index_t next_label = 0;
    for (index_t o : owner) next_label = std::max(next_label, o + 1);
    {
        std::deque<index_t> q;
        for (std::size_t v = 0; v < m; ++v)
            if (owner[v] >= 0) q.push_back(static_cast<index_t>(v));
        auto bfs = [&]() {
            while (!q.empty()) {
                const index_t v = q.front();
                q.pop_front();
                for (index_t k = g.offsets[v]; k < g.offsets[v + 1]; ++k) {
                    const index_t u = g.targets[k];
                    if (owner[u] < 0) {
                        owner[u] = owner[v];
                        q.push_back(u);
                    }
                }
            }
        };
        bfs();
        // components no supervoxel reached: large ones become supervoxels, small ones join
        // the supervoxel of the nearest owned voxel
        std::vector<index_t> comp(m, -1), stack, members;
        std::vector<std::vector<index_t>> small;
        for (std::size_t v = 0; v < m; ++v) {
            if (owner[v] >= 0 || comp[v] >= 0) continue;
            members.clear();
            stack.assign(1, static_cast<index_t>(v));
            comp[v] = 1;
            while (!stack.empty()) {
                const index_t x = stack.back();
                stack.pop_back();
                members.push_back(x);
                for (index_t k = g.offsets[x]; k < g.offsets[x + 1]; ++k) {
                    const index_t u = g.targets[k];
                    if (comp[u] < 0 && owner[u] < 0) {
                        comp[u] = 1;
                        stack.push_back(u);
                    }
                }
            }
            std::sort(members.begin(), members.end());
            if (static_cast<double>(members.size()) >= std::max(1.0, min_count) || next_label == 0) {
                for (index_t x : members) owner[x] = next_label;
                ++next_label;
            } else {
                small.push_back(members);
            }
        }
        std::vector<index_t> target(small.size(), -1);
        if (!small.empty()) {
            OwnedLocator locator(owner, c, coords, m);
            for (std::size_t s = 0; s < small.size(); ++s) target[s] = owner[locator.nearest(small[s][0])];
        }
        for (std::size_t s = 0; s < small.size(); ++s)
            for (index_t x : small[s]) {
                owner[x] = target[s];
            }
    }
    // connected pieces of each label
    std::vector<index_t> piece(m, -1), piece_size, piece_owner;
    {
        std::vector<index_t> stack;
        for (std::size_t v = 0; v < m; ++v) {
            if (piece[v] >= 0) continue;
            const index_t pid = static_cast<index_t>(piece_size.size());
            piece_size.push_back(0);
            piece_owner.push_back(owner[v]);
            piece[v] = pid;
            stack.assign(1, static_cast<index_t>(v));
            while (!stack.empty()) {
                const index_t x = stack.back();
                stack.pop_back();
                ++piece_size[pid];
                for (index_t k = g.offsets[x]; k < g.offsets[x + 1]; ++k) {
                    const index_t u = g.targets[k];
                    if (piece[u] < 0 && owner[u] == owner[v]) {
                        piece[u] = pid;
                        stack.push_back(u);
                    }
                }
            }
        }
    }
    const std::size_t np = piece_size.size();
    std::vector<index_t> best_piece(static_cast<std::size_t>(next_label), -1);
    for (std::size_t p = 0; p < np; ++p) {
        index_t& b = best_piece[static_cast<std::size_t>(piece_owner[p])];
        if (b < 0 || piece_size[p] > piece_size[static_cast<std::size_t>(b)]) b = static_cast<index_t>(p);
    }
    UnionFind<index_t> pieces(np);
    // per orphan piece: adjacency counts to other pieces
    std::vector<std::vector<index_t>> members(np);
    for (std::size_t v = 0; v < m; ++v) {
        const index_t p = piece[v];
        if (best_piece[static_cast<std::size_t>(piece_owner[static_cast<std::size_t>(p)])] != p)
            members[static_cast<std::size_t>(p)].push_back(static_cast<index_t>(v));
    }
    for (std::size_t p = 0; p < np; ++p) {
        if (members[p].empty()) continue;
        std::unordered_map<index_t, index_t> counts;
        for (index_t v : members[p])
            for (index_t k = g.offsets[v]; k < g.offsets[v + 1]; ++k) {
                const index_t q = piece[g.targets[k]];
                if (q != static_cast<index_t>(p)) ++counts[q];
            }
        index_t best = -1, best_count = 0;
        for (const auto& kv : counts)
            if (kv.second > best_count || (kv.second == best_count && kv.first < best)) {
                best = kv.first;
                best_count = kv.second;
            }
        if (best < 0) best = best_piece[static_cast<std::size_t>(piece_owner[p])];  // isolated: attached by distance
        const index_t a = pieces.find(static_cast<index_t>(p)), b = pieces.find(best);
        if (a != b) pieces.attach(std::max(a, b), std::min(a, b));
    }
    std::vector<index_t> lab(m);
    for (std::size_t v = 0; v < m; ++v) lab[v] = pieces.find(piece[v]);
    return renumber_by_first(lab);
}

}  // namespace

std::vector<index_t> voxel_adjacency(const std::int32_t* coords, std::size_t m, int threads) {
    std::vector<index_t> out;
    if (m == 0) return out;
    VoxelIndex idx(coords, m);
    Csr g = build_adjacency(coords, m, idx, threads);
    for (std::size_t i = 0; i < m; ++i)
        for (index_t k = g.offsets[i]; k < g.offsets[i + 1]; ++k)
            if (g.targets[k] > static_cast<index_t>(i)) {
                out.push_back(static_cast<index_t>(i));
                out.push_back(g.targets[k]);
            }
    return out;
}

std::vector<index_t> vccs(const double* centroids, const std::int32_t* coords, std::size_t m, const float* normals,
                          const float* colors, const VccsParams& p, int threads) {
    require(p.voxel_resolution > 0 && std::isfinite(p.voxel_resolution), "vccs: voxel_resolution must be > 0");
    require(p.seed_resolution > 0 && std::isfinite(p.seed_resolution), "vccs: seed_resolution must be > 0");
    require(p.spatial_importance >= 0 && p.normal_importance >= 0 && p.color_importance >= 0,
            "vccs: importances must be >= 0");
    require(p.refine_iterations >= 0, "vccs: refine_iterations must be >= 0");
    if (m == 0) return {};
    VoxelIndex idx(coords, m);
    Csr g = build_adjacency(coords, m, idx, threads);
    std::vector<float> own_normals;
    if (!normals) {
        own_normals = block_normals(centroids, coords, m, idx, threads);
        normals = own_normals.data();
    }
    // seeds: voxel nearest to the centre of each occupied seed cell
    const double rs = p.seed_resolution, rv = p.voxel_resolution;
    double lo[3];
    for (int a = 0; a < 3; ++a) {
        lo[a] = std::numeric_limits<double>::infinity();
        for (std::size_t i = 0; i < m; ++i) lo[a] = std::min(lo[a], centroids[3 * i + a]);
    }
    std::unordered_map<std::uint64_t, std::pair<double, index_t>> cells;
    cells.reserve(m / 4 + 1);
    for (std::size_t i = 0; i < m; ++i) {
        std::int64_t q[3];
        double d2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double t = (centroids[3 * i + a] - lo[a]) / rs;
            q[a] = static_cast<std::int64_t>(std::floor(t));
            const double off = (t - (static_cast<double>(q[a]) + 0.5)) * rs;
            d2 += off * off;
        }
        require(q[0] < (1 << 21) && q[1] < (1 << 21) && q[2] < (1 << 21), "vccs: seed grid too fine for the extent");
        const std::uint64_t key = (std::uint64_t(q[0]) << 42) | (std::uint64_t(q[1]) << 21) | std::uint64_t(q[2]);
        auto it = cells.find(key);
        if (it == cells.end())
            cells.emplace(key, std::make_pair(d2, static_cast<index_t>(i)));
        else if (d2 < it->second.first || (d2 == it->second.first && static_cast<index_t>(i) < it->second.second))
            it->second = std::make_pair(d2, static_cast<index_t>(i));
    }
    std::vector<index_t> candidates;
    candidates.reserve(cells.size());
    for (const auto& kv : cells) candidates.push_back(kv.second.second);
    std::sort(candidates.begin(), candidates.end());
    // occupancy filter: voxels within 0.5 * R_seed of the seed
    const double search_r = 0.5 * rs;
    const double min_count = 0.05 * search_r * search_r * 3.14159265358979 / (rv * rv);
    const int reach = static_cast<int>(std::ceil(search_r / rv));
    std::vector<std::uint8_t> keep(candidates.size(), 0);
    parallel_for(candidates.size(), threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t s = b; s < e; ++s) {
            const index_t v = candidates[s];
            const std::int64_t x = coords[3 * v], y = coords[3 * v + 1], z = coords[3 * v + 2];
            double count = 0;
            auto near = [&](std::size_t j) {  // voxel j's centroid within search_r of v's
                double d2 = 0.0;
                for (int a = 0; a < 3; ++a) {
                    const double t = centroids[3 * j + a] - centroids[3 * v + a];
                    d2 += t * t;
                }
                return d2 <= search_r * search_r;
            };
            const double block = std::pow(2.0 * reach + 1.0, 3.0);
            if (block > static_cast<double>(m)) {
                for (std::size_t j = 0; j < m && count < min_count; ++j)
                    if (near(j)) count += 1;
                keep[s] = count >= min_count ? 1 : 0;
                continue;
            }
            for (int dx = -reach; dx <= reach && count < min_count; ++dx)
                for (int dy = -reach; dy <= reach && count < min_count; ++dy)
                    for (int dz = -reach; dz <= reach; ++dz) {
                        const index_t j = idx.find(x + dx, y + dy, z + dz);
                        if (j >= 0 && near(static_cast<std::size_t>(j))) count += 1;
                    }
            keep[s] = count >= min_count ? 1 : 0;
        }
    });
    std::vector<index_t> seeds;
    for (std::size_t s = 0; s < candidates.size(); ++s)
        if (keep[s]) seeds.push_back(candidates[s]);
    if (seeds.empty()) seeds.push_back(candidates.front());

    const int rounds = static_cast<int>(std::min(100000.0, std::max(1.0, std::ceil(1.8 * rs / rv))));
    VccsSolver solver(centroids, normals, colors, m, g, p);
    std::vector<Supervoxel> svs(seeds.size());
    solver.grow(svs, seeds, rounds);
    for (int it = 0; it < p.refine_iterations; ++it) {
        // reseed each non-empty supervoxel at its voxel nearest to its centroid
        std::vector<double> best(svs.size(), std::numeric_limits<double>::infinity());
        std::vector<index_t> new_seed(svs.size(), -1);
        for (std::size_t v = 0; v < m; ++v) {
            const index_t s = solver.owner[v];
            if (s < 0) continue;
            double d2 = 0.0;
            for (int a = 0; a < 3; ++a) {
                const double t = centroids[3 * v + a] - svs[static_cast<std::size_t>(s)].xyz[a];
                d2 += t * t;
            }
            if (d2 < best[static_cast<std::size_t>(s)]) {
                best[static_cast<std::size_t>(s)] = d2;
                new_seed[static_cast<std::size_t>(s)] = static_cast<index_t>(v);
            }
        }
        std::vector<index_t> next_seeds;
        for (index_t s : new_seed)
            if (s >= 0) next_seeds.push_back(s);
        std::sort(next_seeds.begin(), next_seeds.end());
        svs.assign(next_seeds.size(), Supervoxel());
        solver.grow(svs, next_seeds, rounds);
    }
    return vccs_cleanup(solver.owner, g, m, centroids, coords, idx, min_count);
}

std::vector<index_t> l0_partition(const float* features, std::size_t n, std::size_t d, const index_t* edges,
                                  std::size_t e, const double* edge_weights, const double* node_weights, double lambda,
                                  std::size_t min_components, int threads) {
    require(!(lambda < 0) && !std::isnan(lambda), "l0_partition: lambda must be >= 0");
    if (n == 0) return {};
    min_components = std::max<std::size_t>(1, min_components);
    // undirected, deduplicated edges with summed weights
    std::vector<std::tuple<index_t, index_t, double>> ed;
    ed.reserve(e);
    for (std::size_t k = 0; k < e; ++k) {
        index_t a = edges[2 * k], b = edges[2 * k + 1];
        require(a >= 0 && b >= 0 && static_cast<std::size_t>(a) < n && static_cast<std::size_t>(b) < n,
                "l0_partition: edge index out of range");
        if (a == b) continue;
        if (a > b) std::swap(a, b);
        const double w = edge_weights ? edge_weights[k] : 1.0;
        require(w >= 0 && std::isfinite(w), "l0_partition: edge weights must be finite and >= 0");
        if (w > 0) ed.emplace_back(a, b, w);
    }
    std::sort(ed.begin(), ed.end());
    std::vector<std::unordered_map<index_t, double>> adj(n);
    for (std::size_t k = 0; k < ed.size();) {
        std::size_t j = k;
        double w = 0.0;
        while (j < ed.size() && std::get<0>(ed[j]) == std::get<0>(ed[k]) && std::get<1>(ed[j]) == std::get<1>(ed[k]))
            w += std::get<2>(ed[j++]);
        adj[static_cast<std::size_t>(std::get<0>(ed[k]))][std::get<1>(ed[k])] = w;
        adj[static_cast<std::size_t>(std::get<1>(ed[k]))][std::get<0>(ed[k])] = w;
        k = j;
    }
    std::vector<std::tuple<index_t, index_t, double>>().swap(ed);

    std::vector<double> wsum(n), fsum(n * d);
    for (std::size_t i = 0; i < n; ++i) {
        const double w = node_weights ? node_weights[i] : 1.0;
        require(w > 0 && std::isfinite(w), "l0_partition: node weights must be finite and > 0");
        wsum[i] = w;
        for (std::size_t q = 0; q < d; ++q) {
            const double f = features[i * d + q];
            require(std::isfinite(f), "l0_partition: features must be finite");
            fsum[i * d + q] = w * f;
        }
    }
    UnionFind<index_t> comp(n);
    std::vector<std::uint32_t> stamp(n, 0);

    auto ratio = [&](index_t a, index_t b, double w_ab) {
        const double wa = wsum[a], wb = wsum[b];
        double dist = 0.0;
        for (std::size_t q = 0; q < d; ++q) {
            const double t = fsum[a * d + q] / wa - fsum[b * d + q] / wb;
            dist += t * t;
        }
        return (wa * wb / (wa + wb)) * dist / w_ab;
    };
    struct Entry {
        double r;
        index_t a, b;
        std::uint32_t sa, sb;
        bool operator>(const Entry& o) const {
            if (r != o.r) return r > o.r;
            if (a != o.a) return a > o.a;
            return b > o.b;
        }
    };
    std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> heap;
    for (std::size_t i = 0; i < n; ++i)
        for (const auto& kv : adj[i])
            if (kv.first > static_cast<index_t>(i))
                heap.push({ratio(static_cast<index_t>(i), kv.first, kv.second), static_cast<index_t>(i), kv.first, 0, 0});

    std::size_t ncomp = n;
    while (!heap.empty() && ncomp > min_components) {
        Entry top = heap.top();
        heap.pop();
        const index_t a = comp.find(top.a), b = comp.find(top.b);
        if (a == b) continue;
        if (a != top.a || b != top.b || stamp[a] != top.sa || stamp[b] != top.sb) {
            // stale: re-evaluate the current pair once
            auto it = adj[static_cast<std::size_t>(a)].find(b);
            if (it == adj[static_cast<std::size_t>(a)].end()) continue;
            const index_t x = std::min(a, b), y = std::max(a, b);
            heap.push({ratio(x, y, it->second), x, y, stamp[x], stamp[y]});
            continue;
        }
        if (!(top.r < lambda)) break;
        // merge the component with the smaller adjacency into the larger
        index_t keep = a, gone = b;
        if (adj[static_cast<std::size_t>(gone)].size() > adj[static_cast<std::size_t>(keep)].size()) std::swap(keep, gone);
        auto& ak = adj[static_cast<std::size_t>(keep)];
        auto& ag = adj[static_cast<std::size_t>(gone)];
        ak.erase(gone);
        ag.erase(keep);
        comp.attach(gone, keep);
        wsum[keep] += wsum[gone];
        for (std::size_t q = 0; q < d; ++q) fsum[keep * d + q] += fsum[gone * d + q];
        ++stamp[keep];
        std::vector<index_t> touched;
        touched.reserve(ag.size());
        for (const auto& kv : ag) {
            const index_t c = kv.first;
            auto& ac = adj[static_cast<std::size_t>(c)];
            ac.erase(gone);
            ac[keep] += kv.second;
            ak[c] += kv.second;
            touched.push_back(c);
        }
        std::unordered_map<index_t, double>().swap(ag);
        --ncomp;
        // fresh entries for the pairs whose shared boundary grew; the other pairs of `keep`
        // are re-evaluated lazily when their (now stale) entries come up
        std::sort(touched.begin(), touched.end());
        for (index_t c : touched) {
            const index_t x = std::min(keep, c), y = std::max(keep, c);
            heap.push({ratio(x, y, ak[c]), x, y, stamp[x], stamp[y]});
        }
    }
    std::vector<index_t> lab(n);
    for (std::size_t i = 0; i < n; ++i) lab[i] = comp.find(static_cast<index_t>(i));
    return renumber_by_first(lab);
}

}  // namespace overseg
