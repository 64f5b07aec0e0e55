// Bird's-eye-view rasters of point clouds and the image operations around them.
// rasterize_bev: pixel of each point in float64 (col = floor((x - xmin) / s), row =
// floor((ymax - y) / s), row 0 at the max-y edge), then max z, min z, count and the mean
// of each attribute (summed in float64) accumulated per pixel band: each worker scans all
// points in ascending order and keeps those of its band of pixels, so every pixel adds
// its points in ascending point order and the image is identical for any thread count.
// O(N * threads) sequential reads + O(N) scattered updates + O(H*W*C); 12 + 8C bytes
// of scratch per pixel.
// fill_holes: empty 4-connected components of at most max_area pixels (BFS labelling)
// are filled from the outside in: each round, every hole pixel with an occupied
// 8-neighbour takes the mean of those neighbours (Jacobi order, so the result does not
// depend on scan order). O(H*W + sum over holes of area * rounds).
// hillshade: Lambertian shading of a height surface (Horn-style central differences,
// one-sided at gaps and edges), light from azimuth/altitude as in GIS hillshades.
// bev_render: the whole 8-bit composition natively (percentiles by nth_element), O(H*W).
// lift_masks: per-point gather of a label image through the pixel index.
#pragma once

#include <cstdint>
#include <vector>

#include "overseg/common.hpp"
#include "overseg/no_init.hpp"

namespace overseg {

struct BevRaster {
    std::vector<float> image;        // (h, w, 3 + c) max_z, min_z, count, attribute means
    RawVector<index_t> pixel;        // (n,) row * w + col, -1 outside the bounds (written by the threads)
    std::size_t h = 0, w = 0, channels = 0;
};

// Raster size for a span: max(1, ceil(span / pixel_size - 1e-9)), the same rule ops.py uses.
std::size_t bev_cells(double span, double pixel_size);

// xyz (n,3), attrs (n,c) row-major or nullptr when c == 0. Points inside the closed
// bounds [xmin, xmax] x [ymin, ymax] get a pixel (the last row/column take the max edge).
template <class T, class A>
BevRaster rasterize_bev(const T* xyz, std::size_t n, const A* attrs, std::size_t c, double xmin, double ymin,
                        double xmax, double ymax, double pixel_size, int threads);

// Per-axis minimum and maximum of the (n,3) points as float64 (exact; lo = +inf, hi = -inf
// when n == 0), over the threads.
template <class T>
void point_bounds(const T* xyz, std::size_t n, int threads, double lo[3], double hi[3]);

// Height above a ground raster: max(z_i - g_i, 0) rounded to float32, g_i =
// ground[pixel[i]] (ground[0] for pixel -1), or min z where g_i is not finite; z in float64.
// The numpy expression of spatial.height_above_ground, bit for bit (np.maximum(d, 0.0)
// gives +0.0 for d == -0.0, as here). ground: np_ float64 values.
template <class T>
RawVector<float> height_over_ground(const T* xyz, std::size_t n, const index_t* pixel, const double* ground,
                                    std::size_t np_, int threads);

// img (h,w,c) float32 is filled in place; valid (h*w) 0/1 is updated to mark filled pixels.
void fill_holes(float* img, std::uint8_t* valid, std::size_t h, std::size_t w, std::size_t c,
                std::size_t max_area, int threads);

// Shade in [0, 1] of surface z (h,w) where valid; 0 elsewhere.
std::vector<float> hillshade(const float* z, const std::uint8_t* valid, std::size_t h, std::size_t w,
                             double pixel_size, double azimuth_deg, double altitude_deg, int threads);

// 8-bit RGB picture of a raster (see ops.bev_to_uint8). channels: indices into the nc
// image channels of {max_z, min_z, count, intensity or -1, red or -1, green, blue}.
// mode 0 = hillshade (R hillshade, G elevation 2-98 % stretch, B intensity stretch or
// height range / range_scale), mode 1 = colour (RGB / 255, or / 65535 for 16-bit).
struct BevRenderOptions {
    int mode = 0;
    bool fill = true;
    std::size_t max_area = 64;
    double pixel_size = 1.0, azimuth = 315.0, altitude = 45.0, range_scale = 3.0;
};
std::vector<std::uint8_t> bev_render(const float* img, std::size_t h, std::size_t w, std::size_t nc,
                                     const int* channels, const BevRenderOptions& opt, int threads);

// Linear-interpolated percentile (numpy's default) of values; q in [0, 100]. Reorders values.
double percentile_inplace(std::vector<float>& values, double q);

// labels (n_pixels,), pixel (n,) in [-1, n_pixels): labels[pixel] (negative -> -1).
template <class L>
std::vector<index_t> lift_masks(const L* labels, std::size_t n_pixels, const index_t* pixel, std::size_t n,
                                int threads);

}  // namespace overseg
