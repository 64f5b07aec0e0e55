"""overseg.render: BEV pictures of superpoints and the Fig. 3 error map."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import InputError
from overseg.render import (
    BACKGROUND,
    ERROR,
    error_mask,
    render_bev,
    save_png,
    superpoint_colors,
)
from PIL import Image


def grid_cloud(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.random((n, 2)) * 20.0, rng.random(n) * 0.1] + [500000.0, 4000000.0, 10.0]
    sp = (
        np.floor((xyz[:, 0] - 500000.0) / 5.0) + 4 * np.floor((xyz[:, 1] - 4000000.0) / 5.0)
    ).astype(np.int64)
    return xyz, sp


def test_png_written_and_non_empty(tmp_path):
    xyz, sp = grid_cloud()
    path = tmp_path / "sp.png"
    img = render_bev(xyz, sp, path=path)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert path.stat().st_size > 1000
    back = np.asarray(Image.open(path).convert("RGB"))
    np.testing.assert_array_equal(back, img)
    colored = ~(img == BACKGROUND).all(axis=2)
    assert colored.mean() > 0.8  # the square scene fills the picture
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 16  # 16 superpoints, shaded


def test_boundaries_drawn_between_superpoints():
    xyz, sp = grid_cloud()
    with_b = render_bev(xyz, sp, pixel_size=0.25)
    without = render_bev(xyz, sp, pixel_size=0.25, boundaries=False)
    dark = (with_b.astype(int).sum(axis=2) < 0.6 * without.astype(int).sum(axis=2))
    assert dark.any()
    np.testing.assert_array_equal(with_b[~dark], without[~dark])
    # boundaries are lines at x = 5, 10, 15 m -> pixel columns 20, 40, 60 (1-2 px wide)
    cols = np.flatnonzero(dark.mean(axis=0) > 0.5)
    assert set(cols) <= {19, 20, 39, 40, 59, 60}
    assert dark.mean() < 0.1
    big = render_bev(xyz, sp, pixel_size=0.25, upscale=3)
    np.testing.assert_array_equal(big[::3, ::3], with_b)


def test_error_panel_marks_minority_points():
    xyz, sp = grid_cloud()
    labels = np.zeros(len(sp), np.int64)
    wrong_sp = sp == 5
    labels[wrong_sp] = 1
    labels[np.flatnonzero(wrong_sp)[::2]] = 2  # superpoint 5: half 1, half 2 -> 2s are errors
    img = render_bev(xyz, sp, labels, pixel_size=0.25)
    h, w = img.shape[:2]
    assert w == 2 * 80 + 8 and h == 80
    red = (img[:, 88:] == ERROR).all(axis=2)
    assert 0.01 < red.mean() < 1 / 16
    # red pixels lie inside superpoint 5 (x in [5, 10), y in [5, 10)) -> rows 40..60, cols 20..40
    rr, cc = np.nonzero(red)
    assert rr.min() >= 39 and rr.max() <= 60 and cc.min() >= 19 and cc.max() <= 40


def test_error_mask_and_colors():
    lab = np.array([0, 0, 1, 1, 1, -1, 2])
    sp = np.array([0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(
        error_mask(lab, sp), [False, False, True, False, False, False, True]
    )
    c1 = superpoint_colors(np.arange(100))
    c2 = superpoint_colors(np.arange(100))
    np.testing.assert_array_equal(c1, c2)
    assert len(np.unique(c1, axis=0)) > 90
    np.testing.assert_array_equal(superpoint_colors(np.array([7]))[0], c1[7])


def test_bad_input():
    xyz, sp = grid_cloud(100)
    with pytest.raises(InputError, match="superpoints"):
        render_bev(xyz, sp[:50])
    with pytest.raises(InputError, match="cloud"):
        render_bev(np.zeros((0, 3)), np.zeros(0, np.int64))
    with pytest.raises(InputError, match="pixel_size"):
        render_bev(xyz, sp, pixel_size=-1.0)


@pytest.mark.parametrize(
    "call, pattern",
    [
        (lambda p: save_png(np.zeros((4, 2)), p), r"image: expected an \(H, W, 3\) uint8 array"),
        (lambda p: save_png(np.zeros((4, 4, 3)), p), r"image: .* dtype float64"),
        (lambda p: save_png(np.zeros((4, 4, 3), np.uint8), None), r"path: expected a file"),
        (lambda p: superpoint_colors("ids"), r"ids: expected"),
        (lambda p: superpoint_colors(np.zeros((4, 2), np.int64)), r"ids: expected a 1-D integer"),
        (lambda p: error_mask(np.zeros(4, np.int64), np.zeros(3, np.int64)), r"superpoints: exp"),
        (lambda p: error_mask(None, None), r"labels: expected an array, got None"),
    ],
)
def test_helpers_name_bad_arguments(tmp_path, call, pattern):
    with pytest.raises(InputError, match=pattern):
        call(tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
