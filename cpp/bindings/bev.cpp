// Bindings of the bird's-eye-view raster kernels (overseg/bev.hpp).
#include "arrays.hpp"
#include <nanobind/stl/vector.h>

#include "overseg/bev.hpp"

namespace overseg_bindings {

namespace {

using namespace nb::literals;

template <class T, class A>
nb::tuple rasterize_bev_impl(In2<T> xyz, In2<A> attrs, double xmin, double ymin, double xmax, double ymax,
                             double pixel_size, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    const std::size_t c = attrs.shape(1);
    if (c > 0 && attrs.shape(0) != n) throw std::invalid_argument("attrs must have one row per point");
    overseg::BevRaster r;
    {
        nb::gil_scoped_release release;
        r = overseg::rasterize_bev<T, A>(xyz.data(), n, c ? attrs.data() : nullptr, c, xmin, ymin, xmax, ymax,
                                         pixel_size, threads);
    }
    const std::size_t h = r.h, w = r.w, nc = r.channels;
    return nb::make_tuple(to_numpy(std::move(r.image), {h, w, nc}), to_numpy(std::move(r.pixel), {n}));
}

template <class T>
nb::tuple point_bounds_impl(In2<T> xyz, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    double lo[3], hi[3];
    {
        nb::gil_scoped_release release;
        overseg::point_bounds<T>(xyz.data(), xyz.shape(0), threads, lo, hi);
    }
    return nb::make_tuple(nb::make_tuple(lo[0], lo[1], lo[2]), nb::make_tuple(hi[0], hi[1], hi[2]));
}

template <class T>
Out<float> height_over_ground_impl(In2<T> xyz, In1<index_t> pixel, In1<double> ground, int threads) {
    if (xyz.shape(1) != 3) throw std::invalid_argument("xyz must have shape (N, 3)");
    const std::size_t n = xyz.shape(0);
    if (pixel.shape(0) != n) throw std::invalid_argument("pixel must have one entry per point");
    overseg::RawVector<float> out;
    {
        nb::gil_scoped_release release;
        out = overseg::height_over_ground<T>(xyz.data(), n, pixel.data(), ground.data(), ground.shape(0), threads);
    }
    return to_numpy(std::move(out), {n});
}

nb::tuple fill_holes_impl(In3<float> img, In2<std::uint8_t> valid, std::size_t max_area, int threads) {
    const std::size_t h = img.shape(0), w = img.shape(1), c = img.shape(2);
    if (valid.shape(0) != h || valid.shape(1) != w) throw std::invalid_argument("valid must have shape (H, W)");
    std::vector<float> out(img.data(), img.data() + h * w * c);
    std::vector<std::uint8_t> ok(valid.data(), valid.data() + h * w);
    {
        nb::gil_scoped_release release;
        overseg::fill_holes(out.data(), ok.data(), h, w, c, max_area, threads);
    }
    return nb::make_tuple(to_numpy(std::move(out), {h, w, c}), to_numpy(std::move(ok), {h, w}));
}

Out<float> hillshade_impl(In2<float> z, In2<std::uint8_t> valid, double pixel_size, double azimuth,
                          double altitude, int threads) {
    const std::size_t h = z.shape(0), w = z.shape(1);
    if (valid.shape(0) != h || valid.shape(1) != w) throw std::invalid_argument("valid must have shape (H, W)");
    std::vector<float> out;
    {
        nb::gil_scoped_release release;
        out = overseg::hillshade(z.data(), valid.data(), h, w, pixel_size, azimuth, altitude, threads);
    }
    return to_numpy(std::move(out), {h, w});
}

Out<std::uint8_t> bev_render_impl(In3<float> img, std::vector<int> channels, int mode, bool fill,
                                  std::size_t max_area, double pixel_size, double azimuth, double altitude,
                                  double range_scale, int threads) {
    if (channels.size() != 7) throw std::invalid_argument("channels must list 7 indices");
    const std::size_t h = img.shape(0), w = img.shape(1), nc = img.shape(2);
    overseg::BevRenderOptions opt;
    opt.mode = mode;
    opt.fill = fill;
    opt.max_area = max_area;
    opt.pixel_size = pixel_size;
    opt.azimuth = azimuth;
    opt.altitude = altitude;
    opt.range_scale = range_scale;
    std::vector<std::uint8_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::bev_render(img.data(), h, w, nc, channels.data(), opt, threads);
    }
    return to_numpy(std::move(out), {h, w, 3});
}

template <class L>
Out<index_t> lift_masks_impl(In2<L> labels, In1<index_t> pixel, int threads) {
    const std::size_t np = labels.shape(0) * labels.shape(1), n = pixel.shape(0);
    std::vector<index_t> out;
    {
        nb::gil_scoped_release release;
        out = overseg::lift_masks<L>(labels.data(), np, pixel.data(), n, threads);
    }
    return to_numpy(std::move(out), {n});
}

}  // namespace

void bind_bev(nb::module_& m) {
    const char* const rasterize_bev_doc =
        "Bird's-eye-view raster of the points in [xmin, xmax] x [ymin, ymax]: (image (H, W, 3 + C) float32 of max "
        "z, min z, count and attribute means; pixel (n,) int64, row * W + col or -1 outside).";
    const char* const bev_fill_holes_doc =
        "Fills empty 4-connected pixel regions of at most max_area pixels from the outside in: (image (H, W, C) "
        "float32, valid (H, W) uint8).";
    const char* const hillshade_doc =
        "Lambertian hillshade (H, W) float32 in [0, 1] of a height image where valid, 0 elsewhere.";
    const char* const bev_render_doc =
        "8-bit RGB picture (H, W, 3) of a BEV raster; channels: the indices of max z, min z, count, intensity, "
        "red, green, blue (-1: absent); mode 0 hillshade, 1 colour.";
    const char* const lift_masks_doc =
        "Per-point label (n,) int64 labels[pixel] of a label image (-1 for a negative pixel or label).";
    m.def("rasterize_bev_f32_f32", &rasterize_bev_impl<float, float>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a, rasterize_bev_doc);
    m.def("rasterize_bev_f32_f64", &rasterize_bev_impl<float, double>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a, rasterize_bev_doc);
    m.def("rasterize_bev_f64_f32", &rasterize_bev_impl<double, float>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a, rasterize_bev_doc);
    m.def("rasterize_bev_f64_f64", &rasterize_bev_impl<double, double>, "xyz"_a.noconvert(), "attrs"_a.noconvert(),
          "xmin"_a, "ymin"_a, "xmax"_a, "ymax"_a, "pixel_size"_a, "threads"_a, rasterize_bev_doc);
    const char* const point_bounds_doc = "((min x, y, z), (max x, y, z)) of the (n, 3) points, float64, exact.";
    m.def("point_bounds_f32", &point_bounds_impl<float>, "xyz"_a.noconvert(), "threads"_a, point_bounds_doc);
    m.def("point_bounds_f64", &point_bounds_impl<double>, "xyz"_a.noconvert(), "threads"_a, point_bounds_doc);
    const char* const height_over_ground_doc =
        "(n,) float32 max(z - ground[pixel], 0) in float64 (pixel -1: ground[0]; min z where the ground is not "
        "finite), as spatial.height_above_ground's numpy expression.";
    m.def("height_over_ground_f32", &height_over_ground_impl<float>, "xyz"_a.noconvert(), "pixel"_a.noconvert(),
          "ground"_a.noconvert(), "threads"_a, height_over_ground_doc);
    m.def("height_over_ground_f64", &height_over_ground_impl<double>, "xyz"_a.noconvert(), "pixel"_a.noconvert(),
          "ground"_a.noconvert(), "threads"_a, height_over_ground_doc);
    m.def("bev_fill_holes", &fill_holes_impl, "image"_a.noconvert(), "valid"_a.noconvert(), "max_area"_a,
          "threads"_a, bev_fill_holes_doc);
    m.def("hillshade", &hillshade_impl, "z"_a.noconvert(), "valid"_a.noconvert(), "pixel_size"_a, "azimuth"_a,
          "altitude"_a, "threads"_a, hillshade_doc);
    m.def("bev_render", &bev_render_impl, "image"_a.noconvert(), "channels"_a, "mode"_a, "fill"_a, "max_area"_a,
          "pixel_size"_a, "azimuth"_a, "altitude"_a, "range_scale"_a, "threads"_a, bev_render_doc);
    m.def("lift_masks_i32", &lift_masks_impl<std::int32_t>, "labels"_a.noconvert(), "pixel"_a.noconvert(),
          "threads"_a, lift_masks_doc);
    m.def("lift_masks_i64", &lift_masks_impl<std::int64_t>, "labels"_a.noconvert(), "pixel"_a.noconvert(),
          "threads"_a, lift_masks_doc);
}

}  // namespace overseg_bindings
