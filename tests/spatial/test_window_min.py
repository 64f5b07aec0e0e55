"""spatial.window_min (the ground estimate's window minimum) is scipy's minimum_filter with
mode="nearest", bit for bit, on degenerate images too (one row, one pixel, empty cells)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from overseg.spatial import window_min

ndimage = pytest.importorskip("scipy.ndimage")


@settings(max_examples=80, deadline=None)
@given(
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=40),
               elements=st.one_of(st.just(np.inf), st.floats(-1e6, 1e6))),
    st.integers(0, 12),
)
def test_equals_scipy_minimum_filter(image, half):
    size = 2 * half + 1
    expect = ndimage.minimum_filter(image, size=size, mode="nearest")
    got = window_min(image, size)
    assert got.shape == image.shape
    np.testing.assert_array_equal(got, expect)


def test_large_window_and_utm_values(rng):
    image = rng.uniform(4e6, 4e6 + 50, (300, 200))
    image[rng.random(image.shape) < 0.3] = np.inf
    for size in (1, 3, 21, 601):
        np.testing.assert_array_equal(window_min(image, size),
                                      ndimage.minimum_filter(image, size=size, mode="nearest"))
