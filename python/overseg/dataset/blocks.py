"""Cut a scene into square blocks in the horizontal plane (paper section 3.1).

Blocks are squares of side ``block_size`` laid on a regular grid of step
``block_size - overlap`` aligned on multiples of the step (:func:`overseg.spatial.grid_blocks`,
the alignment of every tiling in overseg), so the same scene always gives the same blocks. With
``overlap > 0`` a point belongs to every block that covers it.
A block covers ``[x0, x0 + size) x [y0, y0 + size)``. Blocks with fewer than ``min_points``
points are dropped.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .. import spatial
from ..errors import InputError
from ..validation import as_index_array, as_points, check_count, check_positive, describe

__all__ = ["Block", "make_blocks", "block_hash"]


@dataclass(frozen=True)
class Block:
    """One square block of a scene.

    Attributes
    ----------
    index : (int, int)
        Grid position (column along x, row along y) of the block: it covers
        ``[column * step, column * step + size)`` along x, likewise along y.
    bounds : (xmin, ymin, xmax, ymax)
        Square footprint in the scene frame (float64).
    point_ids : (n,) int64
        Ids of the scene points inside the footprint, ascending.
    """

    index: tuple[int, int]
    bounds: tuple[float, float, float, float]
    point_ids: np.ndarray

    @property
    def n_points(self) -> int:
        return int(len(self.point_ids))


def block_hash(source: str, index: tuple[int, int]) -> str:
    """Stable hex digest of (scene key, block index): used for the train/val split."""
    if not isinstance(source, str):
        raise InputError(f"source: expected a scene key (str), got {describe(source)}")
    index = as_index_array(index, "index", length=2)
    return hashlib.sha1(f"{source}|{int(index[0])}|{int(index[1])}".encode()).hexdigest()


def make_blocks(
    xyz,
    block_size: float = 50.0,
    overlap: float = 0.0,
    min_points: int = 1000,
    min_coverage: float = 0.0,
) -> list[Block]:
    """Square blocks of a point cloud.

    Parameters
    ----------
    xyz : (N, 3) float array
        Scene coordinates (any frame; float64 keeps UTM precision).
    block_size : float
        Side of a block in scene units (metres), > 0.
    overlap : float
        Overlap between neighbouring blocks, 0 <= overlap < block_size.
    min_points : int
        Blocks with fewer points are dropped.
    min_coverage : float
        Blocks whose points cover less than this share of the footprint (counted in 1 m
        cells, capped at 1) are dropped too: thin slivers at a scene's edge.

    Returns
    -------
    list of Block
        Sorted by (row, column); deterministic for a given input.
    """
    pts = as_points(xyz, "xyz")
    size = check_positive(block_size, "block_size")
    ov = float(overlap)
    if not (0.0 <= ov < size):
        raise InputError(f"overlap: expected 0 <= overlap < block_size ({size}), got {overlap!r}")
    min_points = check_count(min_points, "min_points", minimum=0)
    n = len(pts)
    if n == 0:
        return []
    stride = size - ov
    x = pts[:, 0].astype(np.float64)
    y = pts[:, 1].astype(np.float64)
    cells, pids = spatial.grid_blocks(pts[:, :2], size, ov)
    ncol_min = int(cells[:, 0].min())
    nrow_min = int(cells[:, 1].min())
    ncol = int(cells[:, 0].max()) - ncol_min + 1
    keys = (cells[:, 1] - nrow_min) * ncol + (cells[:, 0] - ncol_min)
    uniq, start, counts = np.unique(keys, return_index=True, return_counts=True)
    if not (0.0 <= float(min_coverage) <= 1.0):
        raise InputError(f"min_coverage: expected a share in [0, 1], got {min_coverage!r}")
    cell = min(1.0, size)
    n_cells = float(np.ceil(size / cell - 1e-9)) ** 2
    blocks: list[Block] = []
    for key, s, c in zip(uniq.tolist(), start.tolist(), counts.tolist()):
        if c < min_points:
            continue
        row, col = divmod(int(key), ncol)
        row += nrow_min
        col += ncol_min
        bx0 = col * stride
        by0 = row * stride
        ids_b = pids[s : s + c].copy()
        if min_coverage > 0:
            cx_b = np.floor((x[ids_b] - bx0) / cell).astype(np.int64)
            cy_b = np.floor((y[ids_b] - by0) / cell).astype(np.int64)
            covered = len(np.unique(cy_b * (int(cx_b.max()) + 1) + cx_b))
            if covered < min_coverage * n_cells:
                continue
        blocks.append(Block((col, row), (bx0, by0, bx0 + size, by0 + size), ids_b))
    return blocks
