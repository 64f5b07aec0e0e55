#include "overseg/bev.hpp"

#include <cmath>
#include <limits>
#include <string>

#include <algorithm>

#include "overseg/bounds.hpp"

namespace overseg {

std::size_t bev_cells(double span, double pixel_size) {
    const double q = std::ceil(span / pixel_size - 1e-9);
    return q < 1.0 ? 1 : static_cast<std::size_t>(q);
}

template <class T, class A>
BevRaster rasterize_bev(const T* xyz, std::size_t n, const A* attrs, std::size_t c, double xmin, double ymin,
                        double xmax, double ymax, double pixel_size, int threads) {
    require(pixel_size > 0 && std::isfinite(pixel_size), "pixel_size must be positive and finite");
    require(std::isfinite(xmin) && std::isfinite(ymin) && std::isfinite(xmax) && std::isfinite(ymax) &&
                xmax >= xmin && ymax >= ymin,
            "bounds must be finite with xmax >= xmin and ymax >= ymin");
    require(n < (std::size_t(1) << 32), "rasterize_bev supports at most 2^32 - 1 points");
    const double qx = (xmax - xmin) / pixel_size, qy = (ymax - ymin) / pixel_size;
    require(qx < 1e8 && qy < 1e8 && (qx + 1) * (qy + 1) <= double(std::size_t(1) << 28),
            "raster would exceed 2^28 pixels: choose a larger pixel_size or smaller bounds");
    BevRaster r;
    r.w = bev_cells(xmax - xmin, pixel_size);
    r.h = bev_cells(ymax - ymin, pixel_size);
    r.channels = 3 + c;
    const std::size_t np = r.h * r.w, nc = r.channels;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    r.image.assign(np * nc, nan);
    for (std::size_t p = 0; p < np; ++p) r.image[p * nc + 2] = 0.0f;
    resize_big(r.pixel, n);  // every entry written below (-1 outside the bounds)
    if (n == 0) return r;

    // Pixel of each point (independent per point).
    const index_t W = static_cast<index_t>(r.w), H = static_cast<index_t>(r.h);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const double x = static_cast<double>(xyz[i * 3]), y = static_cast<double>(xyz[i * 3 + 1]);
            if (!(x >= xmin && x <= xmax && y >= ymin && y <= ymax)) {
                r.pixel[i] = -1;
                continue;
            }
            index_t col = static_cast<index_t>(std::floor((x - xmin) / pixel_size));
            index_t row = static_cast<index_t>(std::floor((ymax - y) / pixel_size));
            col = std::min(std::max<index_t>(col, 0), W - 1);
            row = std::min(std::max<index_t>(row, 0), H - 1);
            r.pixel[i] = row * W + col;
        }
    });
    // Accumulate by bands of pixels: every worker scans all points in ascending order and
    // keeps those whose pixel lies in its band, so each pixel sees its points in the same
    // order whatever the number of bands (sums are bitwise identical for any thread count),
    // with sequential reads and no sort.
    std::vector<std::uint32_t> count(np, 0);
    std::vector<double> sums(np * c, 0.0);
    // Each band rescans all points, so never use more bands than cores (or rows).
    const std::size_t bands = std::min<std::size_t>(
        {static_cast<std::size_t>(resolve_threads(threads)), static_cast<std::size_t>(resolve_threads(0)), r.h});
    parallel_chunks(np, bands, threads, [&](std::size_t pb, std::size_t pe, std::size_t) {
        const index_t lo = static_cast<index_t>(pb), hi = static_cast<index_t>(pe);
        for (std::size_t i = 0; i < n; ++i) {
            const index_t p = r.pixel[i];
            if (p < lo || p >= hi) continue;
            const std::size_t q = static_cast<std::size_t>(p);
            const float z = static_cast<float>(xyz[i * 3 + 2]);  // rounding is monotone: max/min exact
            float* px = r.image.data() + q * nc;
            if (count[q] == 0) {
                px[0] = z;
                px[1] = z;
            } else {
                px[0] = std::max(px[0], z);
                px[1] = std::min(px[1], z);
            }
            ++count[q];
            double* acc = sums.data() + q * c;
            for (std::size_t a = 0; a < c; ++a) acc[a] += static_cast<double>(attrs[i * c + a]);
        }
    });
    parallel_for(np, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t q = b; q < e; ++q) {
            if (count[q] == 0) continue;
            float* px = r.image.data() + q * nc;
            px[2] = static_cast<float>(count[q]);
            for (std::size_t a = 0; a < c; ++a)
                px[3 + a] = static_cast<float>(sums[q * c + a] / static_cast<double>(count[q]));
        }
    });
    return r;
}

template <class T>
void point_bounds(const T* xyz, std::size_t n, int threads, double lo[3], double hi[3]) {
    bounds_of(n, threads, [xyz](std::size_t i, int a) { return static_cast<double>(xyz[i * 3 + a]); }, lo, hi);
}

template <class T>
RawVector<float> height_over_ground(const T* xyz, std::size_t n, const index_t* pixel, const double* ground,
                                    std::size_t np_, int threads) {
    RawVector<float> out;
    resize_big(out, n);  // every entry written below
    if (n == 0) return out;
    require(np_ > 0, "height_over_ground: empty ground raster");
    const int t = n < 65536 ? 1 : resolve_threads(threads);
    std::vector<char> open(static_cast<std::size_t>(t), 0);  // a chunk met a non-finite ground
    auto height = [](double z, double g) {
        const double d = z - g;
        return static_cast<float>(d > 0.0 ? d : 0.0);  // np.maximum(d, 0.0): +0.0 unless d > 0
    };
    parallel_chunks(n, static_cast<std::size_t>(t), t, [&](std::size_t b, std::size_t e, std::size_t c) {
        for (std::size_t i = b; i < e; ++i) {
            const index_t p = pixel[i];
            if (p >= static_cast<index_t>(np_)) throw std::invalid_argument("pixel index out of range");
            const double g = ground[p >= 0 ? static_cast<std::size_t>(p) : 0];
            if (!std::isfinite(g)) {
                open[c] = 1;
                continue;  // set below, once the fallback is known
            }
            out[i] = height(static_cast<double>(xyz[i * 3 + 2]), g);
        }
    });
    if (std::find(open.begin(), open.end(), 1) == open.end()) return out;
    double zmin = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < n; ++i) zmin = std::min(zmin, static_cast<double>(xyz[i * 3 + 2]));
    for (std::size_t i = 0; i < n; ++i) {
        const index_t p = pixel[i];
        const double g = ground[p >= 0 ? static_cast<std::size_t>(p) : 0];
        if (!std::isfinite(g)) out[i] = height(static_cast<double>(xyz[i * 3 + 2]), zmin);
    }
    return out;
}

void fill_holes(float* img, std::uint8_t* valid, std::size_t h, std::size_t w, std::size_t c,
                std::size_t max_area, int threads) {
    const std::size_t np = h * w;
    if (np == 0 || max_area == 0) return;
    // Label empty 4-connected components; keep the pixels of those with area <= max_area.
    std::vector<std::int32_t> comp(np, -1);
    std::vector<std::size_t> targets, stack, members;
    for (std::size_t s = 0; s < np; ++s) {
        if (valid[s] || comp[s] >= 0) continue;
        members.clear();
        stack.assign(1, s);
        comp[s] = 1;
        while (!stack.empty()) {
            const std::size_t p = stack.back();
            stack.pop_back();
            members.push_back(p);
            const std::size_t r = p / w, q = p % w;
            const std::size_t nb[4] = {r > 0 ? p - w : np, r + 1 < h ? p + w : np, q > 0 ? p - 1 : np,
                                       q + 1 < w ? p + 1 : np};
            for (std::size_t o : nb)
                if (o < np && !valid[o] && comp[o] < 0) {
                    comp[o] = 1;
                    stack.push_back(o);
                }
        }
        if (members.size() <= max_area) targets.insert(targets.end(), members.begin(), members.end());
    }
    std::sort(targets.begin(), targets.end());
    std::vector<std::size_t> frontier, rest;
    std::vector<float> vals;
    std::vector<double> acc(c, 0.0);
    while (!targets.empty()) {
        frontier.clear();
        vals.clear();
        rest.clear();
        for (std::size_t p : targets) {
            const std::size_t r = p / w, q = p % w;
            std::size_t k = 0;
            std::fill(acc.begin(), acc.end(), 0.0);
            for (int dr = -1; dr <= 1; ++dr)
                for (int dq = -1; dq <= 1; ++dq) {
                    if (!dr && !dq) continue;
                    const std::ptrdiff_t rr = static_cast<std::ptrdiff_t>(r) + dr;
                    const std::ptrdiff_t qq = static_cast<std::ptrdiff_t>(q) + dq;
                    if (rr < 0 || qq < 0 || rr >= static_cast<std::ptrdiff_t>(h) || qq >= static_cast<std::ptrdiff_t>(w))
                        continue;
                    const std::size_t o = static_cast<std::size_t>(rr) * w + static_cast<std::size_t>(qq);
                    if (!valid[o]) continue;
                    ++k;
                    for (std::size_t a = 0; a < c; ++a) acc[a] += static_cast<double>(img[o * c + a]);
                }
            if (k == 0) {
                rest.push_back(p);
                continue;
            }
            frontier.push_back(p);
            for (std::size_t a = 0; a < c; ++a) vals.push_back(static_cast<float>(acc[a] / static_cast<double>(k)));
        }
        if (frontier.empty()) break;  // holes with no occupied pixel anywhere
        for (std::size_t i = 0; i < frontier.size(); ++i) {
            const std::size_t p = frontier[i];
            for (std::size_t a = 0; a < c; ++a) img[p * c + a] = vals[i * c + a];
            valid[p] = 1;
        }
        targets.swap(rest);
    }
}

std::vector<float> hillshade(const float* z, const std::uint8_t* valid, std::size_t h, std::size_t w,
                             double pixel_size, double azimuth_deg, double altitude_deg, int threads) {
    require(pixel_size > 0 && std::isfinite(pixel_size), "pixel_size must be positive and finite");
    std::vector<float> out(h * w, 0.0f);
    const double pi = 3.14159265358979323846;
    const double az = azimuth_deg * pi / 180.0, alt = altitude_deg * pi / 180.0;
    // Light direction in (east, north, up).
    const double lx = std::cos(alt) * std::sin(az), ly = std::cos(alt) * std::cos(az), lz = std::sin(alt);
    const double inv = 1.0 / pixel_size, inv2 = 0.5 / pixel_size;
    parallel_for(h, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t r = b; r < e; ++r)
            for (std::size_t q = 0; q < w; ++q) {
                const std::size_t p = r * w + q;
                if (!valid[p]) continue;
                const double zc = z[p];
                // d z / d east: columns grow eastwards.
                const bool west = q > 0 && valid[p - 1], east = q + 1 < w && valid[p + 1];
                double dzdx = 0.0;
                if (west && east) dzdx = (double(z[p + 1]) - double(z[p - 1])) * inv2;
                else if (east) dzdx = (double(z[p + 1]) - zc) * inv;
                else if (west) dzdx = (zc - double(z[p - 1])) * inv;
                // d z / d north: row 0 is the north edge, so north is row - 1.
                const bool north = r > 0 && valid[p - w], south = r + 1 < h && valid[p + w];
                double dzdy = 0.0;
                if (north && south) dzdy = (double(z[p - w]) - double(z[p + w])) * inv2;
                else if (north) dzdy = (double(z[p - w]) - zc) * inv;
                else if (south) dzdy = (zc - double(z[p + w])) * inv;
                const double s = (-dzdx * lx - dzdy * ly + lz) / std::sqrt(1.0 + dzdx * dzdx + dzdy * dzdy);
                out[p] = static_cast<float>(std::min(1.0, std::max(0.0, s)));
            }
    });
    return out;
}

double percentile_inplace(std::vector<float>& v, double q) {
    if (v.empty()) return 0.0;
    const double pos = q / 100.0 * static_cast<double>(v.size() - 1);
    const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(lo), v.end());
    const double a = v[lo];
    if (lo + 1 >= v.size()) return a;
    // the next order statistic is the minimum of the upper part
    const double b = *std::min_element(v.begin() + static_cast<std::ptrdiff_t>(lo) + 1, v.end());
    return a + (b - a) * (pos - static_cast<double>(lo));
}

namespace {

inline std::uint8_t to_u8(double x) {
    x = std::min(1.0, std::max(0.0, x));
    return static_cast<std::uint8_t>(std::nearbyint(x * 255.0));
}

// Stretch parameters (lo, 1/(hi-lo)) from the 2nd and 98th percentile of channel a over
// the valid pixels; scale 0 means flat (0.5 everywhere).
void stretch_params(const std::vector<float>& s, std::size_t k, std::size_t a, const std::vector<std::uint8_t>& valid,
                    double& lo, double& scale) {
    std::size_t m = 0;
    for (std::uint8_t v : valid) m += v;
    // A fixed strided sample of at most ~65536 valid pixels is plenty for a contrast stretch.
    const std::size_t step = std::max<std::size_t>(1, m / 65536);
    std::vector<float> vals;
    vals.reserve(m / step + 1);
    std::size_t seen = 0;
    for (std::size_t p = 0; p < valid.size(); ++p)
        if (valid[p] && (seen++ % step) == 0) vals.push_back(s[p * k + a]);
    lo = 0.0;
    scale = 0.0;
    if (vals.empty()) return;
    lo = percentile_inplace(vals, 2.0);
    const double hi = percentile_inplace(vals, 98.0);
    scale = hi > lo ? 1.0 / (hi - lo) : 0.0;
}

}  // namespace

std::vector<std::uint8_t> bev_render(const float* img, std::size_t h, std::size_t w, std::size_t nc,
                                     const int* ch, const BevRenderOptions& opt, int threads) {
    const std::size_t np = h * w;
    std::vector<std::uint8_t> out(np * 3, 0);
    if (np == 0) return out;
    std::vector<int> cols = {ch[0], ch[1]};
    if (opt.mode == 1) {
        require(ch[4] >= 0 && ch[5] >= 0 && ch[6] >= 0, "colour mode needs red, green and blue channels");
        cols.insert(cols.end(), {ch[4], ch[5], ch[6]});
    } else if (ch[3] >= 0) {
        cols.push_back(ch[3]);
    }
    for (int c : cols) require(c >= 0 && static_cast<std::size_t>(c) < nc, "channel index out of range");
    require(ch[2] >= 0 && static_cast<std::size_t>(ch[2]) < nc, "channel index out of range");
    const std::size_t k = cols.size();
    std::vector<float> s(np * k, 0.0f);
    std::vector<std::uint8_t> valid(np, 0);
    parallel_for(np, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t p = b; p < e; ++p) {
            const float* px = img + p * nc;
            bool ok = px[ch[2]] > 0;
            for (std::size_t a = 0; a < k && ok; ++a) ok = std::isfinite(px[cols[a]]);
            if (!ok) continue;
            valid[p] = 1;
            for (std::size_t a = 0; a < k; ++a) s[p * k + a] = px[cols[a]];
        }
    });
    if (opt.fill && opt.max_area > 0) fill_holes(s.data(), valid.data(), h, w, k, opt.max_area, threads);
    if (opt.mode == 1) {
        float mx = 0.0f;
        for (std::size_t p = 0; p < np; ++p)
            if (valid[p])
                for (std::size_t a = 2; a < 5; ++a) mx = std::max(mx, s[p * k + a]);
        const double scale = mx > 255.0f ? 1.0 / 65535.0 : 1.0 / 255.0;
        parallel_for(np, threads, [&](std::size_t b, std::size_t e, std::size_t) {
            for (std::size_t p = b; p < e; ++p)
                if (valid[p])
                    for (std::size_t a = 0; a < 3; ++a) out[p * 3 + a] = to_u8(s[p * k + 2 + a] * scale);
        });
        return out;
    }
    std::vector<float> z(np);
    for (std::size_t p = 0; p < np; ++p) z[p] = s[p * k];
    const std::vector<float> shade = hillshade(z.data(), valid.data(), h, w, opt.pixel_size, opt.azimuth,
                                               opt.altitude, threads);
    double zlo, zscale, ilo = 0.0, iscale = 0.0;
    stretch_params(s, k, 0, valid, zlo, zscale);
    if (k == 3) stretch_params(s, k, 2, valid, ilo, iscale);
    const double rscale = 1.0 / opt.range_scale;
    parallel_for(np, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t p = b; p < e; ++p) {
            if (!valid[p]) continue;
            const float* v = s.data() + p * k;
            out[p * 3] = to_u8(shade[p]);
            out[p * 3 + 1] = to_u8(zscale > 0 ? (v[0] - zlo) * zscale : 0.5);
            if (k == 3)
                out[p * 3 + 2] = to_u8(iscale > 0 ? (v[2] - ilo) * iscale : 0.5);
            else
                out[p * 3 + 2] = to_u8((static_cast<double>(v[0]) - v[1]) * rscale);
        }
    });
    return out;
}

template <class L>
std::vector<index_t> lift_masks(const L* labels, std::size_t n_pixels, const index_t* pixel, std::size_t n,
                                int threads) {
    std::vector<index_t> out(n, -1);
    parallel_for(n, threads, [&](std::size_t b, std::size_t e, std::size_t) {
        for (std::size_t i = b; i < e; ++i) {
            const index_t p = pixel[i];
            if (p < 0) continue;
            if (static_cast<std::size_t>(p) >= n_pixels)
                throw std::invalid_argument("pixel_index: row " + std::to_string(i) + " has value " +
                                            std::to_string(p) + " >= H*W = " + std::to_string(n_pixels));
            const index_t l = static_cast<index_t>(labels[p]);
            out[i] = l < 0 ? -1 : l;
        }
    });
    return out;
}

#define OVERSEG_BEV(T, A)                                                                                      \
    template BevRaster rasterize_bev<T, A>(const T*, std::size_t, const A*, std::size_t, double, double, double, \
                                           double, double, int);
template void point_bounds<float>(const float*, std::size_t, int, double*, double*);
template void point_bounds<double>(const double*, std::size_t, int, double*, double*);
template RawVector<float> height_over_ground<float>(const float*, std::size_t, const index_t*, const double*,
                                                    std::size_t, int);
template RawVector<float> height_over_ground<double>(const double*, std::size_t, const index_t*, const double*,
                                                     std::size_t, int);
OVERSEG_BEV(float, float)
OVERSEG_BEV(float, double)
OVERSEG_BEV(double, float)
OVERSEG_BEV(double, double)
#undef OVERSEG_BEV
template std::vector<index_t> lift_masks<std::int32_t>(const std::int32_t*, std::size_t, const index_t*,
                                                       std::size_t, int);
template std::vector<index_t> lift_masks<std::int64_t>(const std::int64_t*, std::size_t, const index_t*,
                                                       std::size_t, int);

}  // namespace overseg
