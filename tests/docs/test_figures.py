"""Figures a reader can decode: overseg.render.render_figure (titles, legend, scale bar, count)."""

from __future__ import annotations

import numpy as np
import pytest
from overseg.render import BACKGROUND, CORRECT, ERROR, UNLABELED, render_bev, render_figure
from PIL import Image


def grid_cloud(n=20000, seed=0):
    """A 20 m x 20 m flat square cut into 16 superpoints of 5 m x 5 m."""
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.random((n, 2)) * 20.0, rng.random(n) * 0.1] + [500000.0, 4000000.0, 10.0]
    cell = np.floor((xyz[:, :2] - [500000.0, 4000000.0]) / 5.0)
    sp = (cell[:, 0] + 4 * cell[:, 1]).astype(np.int64)
    return xyz, sp


def labels_for(sp):
    labels = np.zeros(len(sp), np.int64)
    labels[sp == 5] = 1
    labels[np.flatnonzero(sp == 5)[::2]] = 2  # half of superpoint 5 disagrees with its majority
    labels[sp == 0] = -1  # superpoint 0 is unlabeled
    return labels


def find_block(image, block):
    """(row, col) of the top-left corner where ``block`` appears in ``image``, or None."""
    h, w = block.shape[:2]
    first = np.all(image == block[0, 0], axis=2)
    for r, c in zip(*np.nonzero(first)):
        if r + h <= image.shape[0] and c + w <= image.shape[1]:
            if np.array_equal(image[r:r + h, c:c + w], block):
                return int(r), int(c)
    return None


def ink_rows(region):
    """Rows of a region that hold dark (text or bar) pixels."""
    return np.flatnonzero((region.astype(int).sum(axis=2) < 200).any(axis=1))


def test_figure_holds_the_bare_panels_with_titles_legend_and_scale_bar(tmp_path):
    xyz, sp = grid_cloud()
    labels = labels_for(sp)
    bare = render_bev(xyz, sp, labels, pixel_size=0.1)  # 200 x 200 panels + 8 px gap
    left, right = bare[:, :200], bare[:, 208:]
    path = tmp_path / "fig.png"
    fig = render_figure(xyz, sp, labels, pixel_size=0.1, title="grid scene", path=path)
    np.testing.assert_array_equal(np.asarray(Image.open(path).convert("RGB")), fig)
    assert fig.dtype == np.uint8 and fig.shape[2] == 3
    assert fig.shape[1] > bare.shape[1] and fig.shape[0] > bare.shape[0] + 80

    # both panels are in the figure, pixel for pixel, apart from the scale bar box at the
    # lower left: compare their upper halves
    at_left = find_block(fig, left[:100])
    at_right = find_block(fig, right[:100])
    assert at_left is not None and at_right is not None
    (r0, c0), (r1, c1) = at_left, at_right
    assert r0 == r1 and c1 > c0 + 200

    # title and panel titles: ink above the panels, in both columns
    assert len(ink_rows(fig[:r0, c0:c0 + 200])) > 10
    assert len(ink_rows(fig[:r0, c1:c1 + 200])) > 10

    # scale bar: a black horizontal bar inside the lower left of each panel, 5 m = 50 px long
    for c in (c0, c1):
        box = fig[r0 + 100:r0 + 200, c:c + 100]
        black = (box.astype(int).sum(axis=2) == 0)
        runs = black.sum(axis=1)
        assert runs.max() == 50, runs.max()

    # legend of the error map: a swatch of each colour below the right panel
    below = fig[r0 + 200:, c1:]
    for color in (ERROR, CORRECT, UNLABELED):
        swatch = np.all(below == color, axis=2)
        assert swatch.sum() >= 50, color
    # and text below the left panel (what colours and dark lines are)
    assert len(ink_rows(fig[r0 + 200:, c0:c0 + 200])) > 5


def drawn_texts(*args, **kwargs):
    """Every string render_figure draws, in order."""
    from PIL import ImageDraw

    seen = []
    original = ImageDraw.ImageDraw.text

    def spy(self, xy, text, *a, **kw):
        seen.append(text)
        return original(self, xy, text, *a, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(ImageDraw.ImageDraw, "text", spy)
    try:
        render_figure(*args, **kwargs)
    finally:
        mp.undo()
    return seen


def test_superpoint_count_and_error_share_in_titles():
    xyz, sp = grid_cloud()
    seen = drawn_texts(xyz, sp, labels_for(sp), pixel_size=0.1, title="grid scene")
    assert seen[0] == "grid scene"
    assert "superpoints: 16" in seen
    share = 100 * (sp == 5).sum() / 2 / (sp != 0).sum()
    assert f"error map: {share:.1f} % of labeled points red" in seen
    assert seen.count("5 m") == 2  # one scale bar per panel
    assert any("majority" in t for t in seen) and "unlabeled point" in seen


def test_figure_without_labels_has_one_panel():
    xyz, sp = grid_cloud()
    fig = render_figure(xyz, sp, pixel_size=0.1)
    bare = render_bev(xyz, sp, pixel_size=0.1)
    assert find_block(fig, bare[:100]) is not None
    assert fig.shape[1] < 2 * bare.shape[1]
    assert not np.all(fig == ERROR, axis=2).any()  # no error legend
    assert (fig == BACKGROUND).all(axis=2).mean() > 0.2


@pytest.mark.parametrize(("side", "bar"), [(3.0, "50 cm"), (2000.0, "500 m"), (9000.0, "2 km")])
def test_scale_bar_is_a_round_length(side, bar):
    rng = np.random.default_rng(1)
    xyz = np.c_[rng.random((5000, 2)) * side, rng.random(5000)]
    sp = (xyz[:, 0] > side / 2).astype(np.int64)
    seen = drawn_texts(xyz, sp)
    assert bar in seen and "superpoints: 2" in seen
