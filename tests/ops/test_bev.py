from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg import ops
from overseg.errors import InputError
from reference import hillshade_ref, rasterize_bev_ref


def assert_raster_equal(r, ref_img, ref_pix):
    np.testing.assert_array_equal(r.pixel_index, ref_pix)
    assert r.image.shape == ref_img.shape and r.image.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(r.image), np.isnan(ref_img))
    np.testing.assert_allclose(r.image, ref_img, rtol=1e-6, atol=0, equal_nan=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_reference(rng, dtype):
    xyz = (rng.random((20000, 3)) * [30, 20, 8]).astype(dtype)
    attrs = rng.random((20000, 2)) * 100
    r = ops.rasterize_bev(xyz, 0.5, attrs=attrs, attr_names=["intensity", "ret"])
    img, pix, b = rasterize_bev_ref(xyz, 0.5, attrs=attrs)
    assert r.channels == ("max_z", "min_z", "count", "intensity", "ret")
    assert r.bounds == pytest.approx(b)
    assert_raster_equal(r, img, pix)
    assert r.shape == img.shape[:2]
    assert (r.pixel_index >= 0).all()  # default bounds hold every point
    assert r.image[..., 2].sum() == len(xyz)


def test_orientation_north_up():
    # one point near the north-west corner, one at the south-east corner
    xyz = np.array([[0.1, 9.9, 1.0], [9.9, 0.1, 2.0], [0.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    r = ops.rasterize_bev(xyz, 1.0)
    assert r.shape == (10, 10)
    assert r.pixel_index.tolist() == [0, 99, 90, 9]
    assert r.image[0, 0, 0] == 1.0 and r.image[9, 9, 0] == 2.0
    assert np.isnan(r.image[5, 5, 0]) and r.image[5, 5, 2] == 0


def test_explicit_bounds_and_outside_points(rng):
    xyz = rng.random((5000, 3)) * [40, 40, 5] - 5
    bounds = (0.0, 0.0, 25.0, 30.0)
    r = ops.rasterize_bev(xyz, 0.3, bounds=bounds, attrs=xyz[:, 2])
    img, pix, _ = rasterize_bev_ref(xyz, 0.3, bounds, xyz[:, 2])
    assert_raster_equal(r, img, pix)
    assert r.shape == (100, 84) and r.channels[3] == "intensity"
    inside = (xyz[:, 0] >= 0) & (xyz[:, 0] <= 25) & (xyz[:, 1] >= 0) & (xyz[:, 1] <= 30)
    np.testing.assert_array_equal(r.pixel_index >= 0, inside)


def test_utm_coordinates(rng):
    local = rng.random((4000, 3)) * [50, 50, 20]
    origin = np.array([770000.0, 6277000.0, 120.0])
    utm = local + origin
    r = ops.rasterize_bev(utm, 0.25, bounds=(770000, 6277000, 770050, 6277050))
    rl = ops.rasterize_bev(local, 0.25, bounds=(0, 0, 50, 50))
    img, pix, _ = rasterize_bev_ref(utm, 0.25, (770000, 6277000, 770050, 6277050))
    assert_raster_equal(r, img, pix)
    # same pixels as in the local frame, except for points within rounding of a pixel edge
    assert (r.pixel_index == rl.pixel_index).mean() > 0.999
    np.testing.assert_array_equal(r.image[..., 2].sum(), 4000)


def test_degenerate_inputs():
    e = ops.rasterize_bev(np.zeros((0, 3)), 1.0)
    assert e.image.shape == (0, 0, 3) and e.pixel_index.shape == (0,)
    assert ops.bev_to_uint8(e).shape == (0, 0, 3)
    e = ops.rasterize_bev(np.zeros((0, 3)), 1.0, bounds=(0, 0, 4, 2), attrs=np.zeros((0, 1)))
    assert (
        e.image.shape == (2, 4, 4)
        and (e.image[..., 2] == 0).all()
        and np.isnan(e.image[..., 0]).all()
    )
    assert (ops.bev_to_uint8(e) == 0).all()
    one = ops.rasterize_bev(np.array([[5.0, 5.0, 1.0]]), 0.5)
    assert one.shape == (1, 1) and one.pixel_index.tolist() == [0] and one.image[0, 0, 2] == 1
    same = ops.rasterize_bev(np.tile([[1.0, 2.0, 3.0]], (50, 1)), 0.1)
    assert same.shape == (1, 1) and same.image[0, 0, 2] == 50
    line = np.stack([np.linspace(0, 10, 101), np.zeros(101), np.zeros(101)], 1)
    r = ops.rasterize_bev(line, 1.0)
    assert r.shape == (1, 10) and r.image[0, :, 2].tolist() == [10] * 9 + [11]


def test_array_kinds(rng):
    base = rng.random((3000, 6)) * 20
    ref_img, ref_pix, _ = rasterize_bev_ref(base[:, :3], 0.7, attrs=base[:, 3:5])
    for xyz, att in [
        (base[:, :3], base[:, 3:5]),
        (np.asfortranarray(base[:, :3]), np.asfortranarray(base[:, 3:5])),
    ]:
        assert_raster_equal(ops.rasterize_bev(xyz, 0.7, attrs=att), ref_img, ref_pix)
    torch = pytest.importorskip("torch")
    r = ops.rasterize_bev(
        torch.from_numpy(base[:, :3].copy()), 0.7, attrs=torch.from_numpy(base[:, 3:5].copy())
    )
    assert_raster_equal(r, ref_img, ref_pix)


def test_thread_invariance(rng):
    xyz = rng.random((300000, 3)) * [60, 60, 10]
    attrs = rng.random((300000, 3)).astype(np.float32) * 255
    a = ops.rasterize_bev(xyz, 0.2, attrs=attrs, threads=1)
    for t in (2, 3, 8):
        b = ops.rasterize_bev(xyz, 0.2, attrs=attrs, threads=t)
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.pixel_index, b.pixel_index)
    u1 = ops.bev_to_uint8(a, threads=1)
    np.testing.assert_array_equal(u1, ops.bev_to_uint8(a, threads=2))
    np.testing.assert_array_equal(
        ops.bev_to_uint8(a, mode="color", threads=1), ops.bev_to_uint8(a, mode="color", threads=4)
    )


@given(
    hnp.arrays(
        np.float64, st.tuples(st.integers(1, 80), st.just(3)), elements=st.floats(-50, 50, width=32)
    ),
    st.sampled_from([0.3, 1.0, 4.0]),
    st.booleans(),
)
def test_property_matches_reference(xyz, pixel_size, with_bounds):
    bounds = (-20.0, -10.0, 20.0, 30.0) if with_bounds else None
    attrs = xyz[:, :1] * 2 + 1
    r = ops.rasterize_bev(xyz, pixel_size, bounds=bounds, attrs=attrs, threads=2)
    img, pix, _ = rasterize_bev_ref(xyz, pixel_size, bounds, attrs)
    assert_raster_equal(r, img, pix)
    u = ops.bev_to_uint8(r)
    assert u.shape == r.shape + (3,) and u.dtype == np.uint8


def grid_raster(z, pixel_size=1.0, extra=None, names=None):
    """Raster with one point at each pixel centre of the surface z (H, W); NaN = empty."""
    h, w = z.shape
    rows, cols = np.nonzero(np.isfinite(z))
    xyz = np.stack([(cols + 0.5) * pixel_size, (h - rows - 0.5) * pixel_size, z[rows, cols]], 1)
    attrs = None if extra is None else extra[rows, cols]
    return ops.rasterize_bev(
        xyz,
        pixel_size,
        bounds=(0, 0, w * pixel_size, h * pixel_size),
        attrs=attrs,
        attr_names=names,
    )


def test_hillshade_flat_and_tilted():
    flat = grid_raster(np.full((20, 30), 5.0))
    u = ops.bev_to_uint8(flat)
    assert (u[..., 0] == 180).all()  # 255 * sin(45 deg)
    assert (u[..., 1] == 128).all() and (u[..., 2] == 0).all()
    # rising towards the east: faces west, lit from the north-west
    yy, xx = np.mgrid[0:20, 0:30].astype(float)
    east = grid_raster(xx * 1.0)
    u = ops.bev_to_uint8(east)
    expect = (
        255 * (0.5 + np.sqrt(2) / 2) / np.sqrt(2)
    )  # n = (-1, 0, 1)/sqrt2, L = (-1/2, 1/2, 1/sqrt2)
    assert np.abs(u[..., 0].astype(float) - expect).max() <= 1
    # rising towards the north (row 0): faces south, darker than facing north
    north = ops.bev_to_uint8(grid_raster((20 - yy) * 1.0))
    south = ops.bev_to_uint8(grid_raster(yy * 1.0))
    assert north[..., 0].mean() < 180 < south[..., 0].mean()
    # G rises with height
    assert (np.diff(u[:, :, 1].astype(int), axis=1) >= 0).all()


def test_elevation_stretch_matches_numpy_percentiles(rng):
    z = rng.random((20, 30)) * 10
    z[3, 4] = 500.0  # an outlier does not flatten the stretch
    u = ops.bev_to_uint8(grid_raster(z))
    zz = z.astype(np.float32).astype(np.float64)
    lo, hi = np.percentile(zz, (2, 98))
    want = np.rint(np.clip((zz - lo) / (hi - lo), 0, 1) * 255)
    assert np.abs(u[..., 1].astype(float) - want).max() <= 1


def test_hillshade_matches_reference_with_gaps(rng):
    z = rng.random((25, 25)) * 3
    z[rng.random((25, 25)) < 0.2] = np.nan
    r = grid_raster(z, 0.5)
    valid = (r.image[..., 2] > 0).astype(np.uint8)
    u = ops.bev_to_uint8(r, fill_holes=False)
    want = np.rint(hillshade_ref(np.nan_to_num(r.image[..., 0]), valid, 0.5) * 255)
    assert np.abs(u[..., 0].astype(float) - want).max() <= 1
    assert (u[valid == 0] == 0).all()


def test_fill_holes():
    z = np.full((30, 30), 2.0)
    z[10, 10] = np.nan  # small hole
    z[0:3, 20:30] = np.nan  # 30-pixel gap at the border
    z[15:30, 0:15] = np.nan  # big empty area (225 pixels)
    r = grid_raster(z)
    filled = ops.bev_to_uint8(r)
    assert filled[10, 10, 0] == 180 and (filled[0:3, 20:30, 0] == 180).all()
    assert (filled[15:30, 0:15] == 0).all()
    raw = ops.bev_to_uint8(r, fill_holes=False)
    assert (raw[10, 10] == 0).all() and raw[9, 9, 0] == 180
    small = ops.bev_to_uint8(r, max_hole_area=10)
    assert small[10, 10, 0] == 180 and (small[0:3, 20:30] == 0).all()


def test_blue_channel_intensity_or_height_range():
    z = np.full((10, 10), 1.0)
    inten = np.tile(np.linspace(0, 100, 10), (10, 1))
    r = grid_raster(z, extra=inten[..., None], names=["intensity"])
    b = ops.bev_to_uint8(r)[..., 2].astype(int)
    assert b[:, 0].max() == 0 and b[:, -1].min() == 255 and (np.diff(b, axis=1) >= 0).all()
    # without intensity: height range max_z - min_z, 3 m = 255
    xyz = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.5], [1.5, 0.5, 2.0], [1.5, 0.5, 2.0]])
    u = ops.bev_to_uint8(ops.rasterize_bev(xyz, 1.0, bounds=(0, 0, 2, 1)))
    assert u[0, 0, 2] == 128 and u[0, 1, 2] == 0


def test_color_mode():
    z = np.full((4, 4), 1.0)
    rgb = np.zeros((4, 4, 3))
    rgb[..., 0] = 255
    rgb[..., 2] = 51
    r8 = grid_raster(z, extra=rgb)  # 3 unnamed columns = red, green, blue
    assert r8.channels[3:] == ("red", "green", "blue")
    assert ops.bev_to_uint8(r8, mode="color")[0, 0].tolist() == [255, 0, 51]
    assert ops.bev_to_uint8(r8, mode="auto")[0, 0].tolist() == [255, 0, 51]
    r16 = grid_raster(z, extra=rgb * 257)
    assert ops.bev_to_uint8(r16, mode="color")[0, 0].tolist() == [255, 0, 51]
    with pytest.raises(InputError, match="color"):
        ops.bev_to_uint8(grid_raster(z), mode="color")
    assert ops.bev_to_uint8(grid_raster(z), mode="auto")[0, 0, 0] == 180


def test_works_on_replaced_raster():
    r = grid_raster(np.full((5, 5), 1.0))
    r2 = dataclasses.replace(r, image=r.image.copy())
    np.testing.assert_array_equal(ops.bev_to_uint8(r2), ops.bev_to_uint8(r))


def test_lift_masks(rng):
    lab = rng.integers(-1, 5, (12, 17))
    pix = rng.integers(-1, 12 * 17, 1000)
    out = ops.lift_masks(lab, pix)
    want = np.where(pix >= 0, lab.reshape(-1)[np.maximum(pix, 0)], -1)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(ops.lift_masks(lab.astype(np.int32), pix, threads=2), want)
    np.testing.assert_array_equal(ops.lift_masks(lab.astype(np.int16), pix.astype(np.int32)), want)
    assert ops.lift_masks(lab, np.zeros(0, int)).shape == (0,)
    assert ops.lift_masks(np.zeros((0, 0), int), np.full(3, -1)).tolist() == [-1, -1, -1]
    # round trip with a raster
    xyz = rng.random((500, 3)) * 10
    r = ops.rasterize_bev(xyz, 1.0)
    img = np.arange(r.shape[0] * r.shape[1]).reshape(r.shape)
    np.testing.assert_array_equal(ops.lift_masks(img, r.pixel_index), r.pixel_index)
    torch = pytest.importorskip("torch")
    np.testing.assert_array_equal(
        ops.lift_masks(torch.from_numpy(lab), torch.from_numpy(pix)), want
    )


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        ((np.zeros((3, 2)), 1.0), {}, "xyz.*shape"),
        ((np.array([[0, np.nan, 0.0]]), 1.0), {}, "xyz.*NaN"),
        ((np.zeros((3, 3)), 0.0), {}, "pixel_size"),
        ((np.zeros((3, 3)), -1.0), {}, "pixel_size"),
        ((np.zeros((3, 3)), float("inf")), {}, "pixel_size"),
        ((np.zeros((3, 3)), 1.0, (0, 0, 1)), {}, "bounds"),
        ((np.zeros((3, 3)), 1.0, (0, 0, -1, 1)), {}, "bounds"),
        ((np.zeros((3, 3)), 1.0, (0, 0, np.nan, 1)), {}, "bounds"),
        ((np.zeros((3, 3)), 1e-6, (0, 0, 1000, 1000)), {}, "pixel_size.*2\\*\\*28"),
        ((np.zeros((3, 3)), 1.0, None, np.zeros(2)), {}, "attrs.*one row per point"),
        ((np.zeros((3, 3)), 1.0, None, np.array([1.0, np.inf, 0])), {}, "attrs.*NaN or inf"),
        ((np.zeros((3, 3)), 1.0, None, np.zeros((3, 2))), {"attr_names": ["a"]}, "attr_names"),
        ((np.zeros((3, 3)), 1.0, None, np.zeros((3, 1))), {"attr_names": ["count"]}, "attr_names"),
        ((np.zeros((3, 3)), 1.0), {"threads": -1}, "threads"),
    ],
)
def test_rasterize_bad_input(args, kwargs, match):
    with pytest.raises(InputError, match=match):
        ops.rasterize_bev(*args, **kwargs)


def test_bev_to_uint8_and_lift_bad_input():
    r = ops.rasterize_bev(np.zeros((3, 3)), 1.0)
    with pytest.raises(InputError, match="raster"):
        ops.bev_to_uint8(np.zeros((3, 3, 3)))
    with pytest.raises(InputError, match="mode"):
        ops.bev_to_uint8(r, mode="sepia")
    with pytest.raises(InputError, match="max_hole_area"):
        ops.bev_to_uint8(r, max_hole_area=-1)
    with pytest.raises(InputError, match="azimuth"):
        ops.bev_to_uint8(r, azimuth=float("nan"))
    with pytest.raises(InputError, match="range_scale"):
        ops.bev_to_uint8(r, range_scale=0)
    lab = np.zeros((4, 5), int)
    with pytest.raises(InputError, match="pixel_index.*< 20"):
        ops.lift_masks(lab, [0, 20])
    with pytest.raises(InputError, match="pixel_index.*>= -1"):
        ops.lift_masks(lab, [-2])
    with pytest.raises(InputError, match="label_image.*2-D"):
        ops.lift_masks(np.zeros(20, int), [0])
    with pytest.raises(InputError, match="label_image.*integer"):
        ops.lift_masks(np.full((4, 5), 0.5), [0])
    with pytest.raises(InputError, match="label_image.*>= -1"):
        ops.lift_masks(np.full((4, 5), -3), [0])
    with pytest.raises(InputError, match="pixel_index"):
        ops.lift_masks(lab, np.zeros((2, 2), int))


# ------------------------------------------------------------ point bounds, height over ground


def height_over_ground_ref(xyz, pixel, ground):
    """The numpy expression height_above_ground used before the kernel."""
    g = np.asarray(ground, np.float64).reshape(-1)[np.where(pixel >= 0, pixel, 0)]
    g = np.where(np.isfinite(g), g, float(xyz[:, 2].min()))
    return np.maximum(xyz[:, 2] - g, 0.0).astype(np.float32)


def _height_cases(rng):
    pts = rng.uniform([0, 0, -2], [30, 20, 6], (4000, 3))
    zeros = np.zeros((300, 3))
    zeros[::2, 2] = -0.0  # signed zeros: np.maximum(-0.0 - 0.0, 0.0) is +0.0
    return {
        "scene": pts,
        "duplicates": np.repeat(pts[:400], 3, axis=0),
        "collinear": np.c_[np.linspace(0, 9, 500), np.zeros(500), np.linspace(0, 3, 500)],
        "one point": np.array([[1.0, 2.0, 3.0]]),
        "signed zeros": zeros,
        "utm": pts + [650000.0, 5400000.0, 320.0],
    }


def test_point_bounds_and_height_over_ground_match_numpy(rng):
    for name, xyz in _height_cases(rng).items():
        for dtype in (np.float32, np.float64):
            x = xyz.astype(dtype)
            n = len(x)
            ground = rng.uniform(-3, 3, (7, 5))
            ground[0, 1] = np.inf  # an empty ground cell: the lowest z instead
            ground[2, 2] = -0.0
            pixel = rng.integers(-1, ground.size, n)
            want = height_over_ground_ref(x, pixel, ground)
            for threads in (1, 2, 3, 4):
                lo, hi = ops.point_bounds(x, threads=threads)
                np.testing.assert_array_equal(lo, x.min(axis=0).astype(np.float64), err_msg=name)
                np.testing.assert_array_equal(hi, x.max(axis=0).astype(np.float64), err_msg=name)
                got = ops.height_over_ground(x, pixel, ground, threads=threads)
                assert got.dtype == np.float32 and got.shape == (n,)
                np.testing.assert_array_equal(got, want, err_msg=name)
                assert not np.signbit(got).any()  # +0.0, as np.maximum gives


def test_height_over_ground_large_and_bad_input(rng):
    xyz = rng.uniform([0, 0, 0], [500, 500, 30], (200000, 3)).astype(np.float32)
    ground = rng.uniform(0, 10, (50, 50))
    pixel = rng.integers(0, ground.size, len(xyz))
    want = height_over_ground_ref(xyz, pixel, ground)
    for threads in (1, 2, 4):
        np.testing.assert_array_equal(
            ops.height_over_ground(xyz, pixel, ground, threads=threads), want
        )
    with pytest.raises(InputError, match="pixel"):
        ops.height_over_ground(xyz[:10], pixel[:10] + ground.size, ground)
    with pytest.raises(InputError, match="pixel"):
        ops.height_over_ground(xyz[:10], pixel[:9], ground)
    with pytest.raises(InputError, match="ground"):
        ops.height_over_ground(xyz[:10], pixel[:10], np.zeros(0))
    assert ops.height_over_ground(np.zeros((0, 3)), np.zeros(0, np.int64), ground).shape == (0,)
    lo, hi = ops.point_bounds(np.zeros((0, 3)))
    assert np.isposinf(lo).all() and np.isneginf(hi).all()


@given(
    hnp.arrays(
        np.float64,
        st.integers(1, 50).map(lambda n: (n, 3)),
        elements=st.floats(-1e3, 1e3, width=32),
    ),
    st.sampled_from([0.0, 5.0e5]),
    st.integers(1, 4),
)
def test_property_height_over_ground(xyz, offset, threads):
    xyz = xyz + offset
    ground = np.array([[np.inf, xyz[0, 2] - 1.0], [xyz[:, 2].max(), -0.0]])
    pixel = (np.arange(len(xyz)) % 5) - 1  # -1 .. 3
    got = ops.height_over_ground(xyz, pixel, ground, threads=threads)
    np.testing.assert_array_equal(got, height_over_ground_ref(xyz, pixel, ground))
