"""The neighbourhood averages behind the hybrid encoder's inputs
(``cpp/bindings/hybrid_rounds.cpp``).

Three rounds of :func:`overseg.ops.smooth_rows`' averaging over ``[eigen, zc, zc^2]``:
:class:`HybridRounds` stores rounds 1 and 2 (the only whole-graph arrays the third round
reads) and computes round 3 and the height-step arguments for a range of rows into buffers
of the caller (the hybrid encoder's block loop); :func:`hybrid_rounds` is the three rounds
over the whole graph.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import as_array, as_points, check_positive, check_threads, describe
from .common import call, float32_rows, index_table

__all__ = ["hybrid_rounds", "HybridRounds"]

_NO_S1 = np.zeros((0, 4), dtype=np.float32)  # eigen_s1 with 0 rows: none


def _rows(x: Any, name: str, n: int, width: int, writable: bool = False) -> np.ndarray:
    """The (N, ``width``) ``x`` as float32 rows with contiguous columns and any row stride,
    without a copy when it already is one (e.g. columns of a wider float32 array), else a
    C-contiguous copy; a ``writable`` buffer must be one (InputError otherwise)."""
    arr = as_array(x, name)
    if arr.ndim != 2 or arr.shape != (n, width):
        raise InputError(f"{name}: expected shape ({n}, {width}), got {describe(arr)}")
    in_place = float32_rows(arr)
    if writable:
        if not (in_place and arr.flags.writeable):
            raise InputError(
                f"{name}: expected writable float32 rows with contiguous columns (written in "
                f"place), got {describe(arr)}"
            )
        return arr
    if in_place:
        return arr
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"{name}: expected a float array, got {describe(arr)}")
    return np.ascontiguousarray(arr, dtype=np.float32)


class HybridRounds:
    """The three rounds of :func:`hybrid_rounds` with the third one left to the caller, a
    range of rows at a time (the hybrid encoder's block loop: no (N, 4) and (4, N) outputs).

    The constructor checks the arguments once and runs rounds 1 and 2 over the whole graph:
    ``rows1``, ``rows2`` are the (N, 6) float32 averaged rows ``[eigen (4), zc, zc^2]``
    (``zc = z - z_mean``), bit for bit ``smooth_rows(rows, 1)`` and ``smooth_rows(rows, 2)``,
    and ``eigen_s1`` the (N, 4) eigen-features after round 1 (a column view: of ``rows1``, or
    of the ``eigen_s1`` given). :meth:`third` computes round 3 and the height-step arguments
    of both scales for rows ``start:stop`` into buffers of the caller.

    ``eigen`` and ``eigen_s1`` ((N, 4)) are read in place when they are float32 rows with
    contiguous columns (a column view of ``ops.geometric_block``'s result, the geometric
    descriptors' eigen columns), else copied. With ``eigen_s1`` (one round of
    ``smooth_rows`` of ``eigen``, already computed) round 1 averages only zc and zc^2.
    ``rows1_out``: optional (N, 6) float32 buffer (rows with contiguous columns, any row
    stride: e.g. 6 columns of a wider array) that receives ``rows1`` (default: a new
    array). After the constructor only :meth:`third` reads it, each call at its own rows:
    a caller may overwrite rows ``start:stop`` once their third round has run (the hybrid
    encoder writes its embedding there: no (N, 6) array of its own). Other parameters as
    in :func:`hybrid_rounds`.
    """

    def __init__(
        self,
        eigen: Any,
        xyz: Any,
        neighbors: Any,
        *,
        eigen_s1: Any = None,
        rows1_out: Optional[np.ndarray] = None,
        z_mean: float,
        voxel_size: float,
        threads: int = 0,
    ):
        pts = as_points(xyz, "xyz")
        if pts.dtype != np.float32:
            raise InputError(f"xyz: expected float32 coordinates, got {describe(pts)}")
        n = len(pts)
        eig = _rows(eigen, "eigen", n, 4)
        self._idx = index_table(neighbors, "neighbors", n, n)
        threads = check_threads(threads)
        self._inv_voxel = float(np.float32(1.0 / check_positive(voxel_size, "voxel_size")))
        self._z_mean = float(np.float32(z_mean))
        s1 = _NO_S1 if eigen_s1 is None else _rows(eigen_s1, "eigen_s1", n, 4)
        i32 = self._idx.dtype == np.int32
        fn = _core.hybrid_averages_i32 if i32 else _core.hybrid_averages
        if rows1_out is None:
            rows1_out = np.empty((n, 6), dtype=np.float32)
        self.rows1 = _rows(rows1_out, "rows1_out", n, 6, writable=True)
        self.rows2 = call(fn, eig, s1, pts, self._z_mean, self._idx, self.rows1, threads)
        self.eigen_s1 = self.rows1[:, :4] if eigen_s1 is None else s1
        self._xyz = pts
        self._third = _core.hybrid_third_round_i32 if i32 else _core.hybrid_third_round

    def __len__(self) -> int:
        return int(len(self._xyz))

    def third(
        self,
        start: int,
        stop: int,
        eigen_out: np.ndarray,
        steps_out: np.ndarray,
        *,
        eigen_col: int = 0,
        threads: int = 1,
    ) -> None:
        """Rows ``start:stop`` of round 3: their eigen-features into
        ``eigen_out[:stop - start, eigen_col:eigen_col + 4]`` and their step arguments into
        ``steps_out[:, :stop - start]`` (rows 0, 1: scale 1; rows 2, 3: scale 3, as the
        ``steps`` of :func:`hybrid_rounds`). Both buffers: writable C-contiguous float32
        arrays (``steps_out`` with 4 rows)."""
        for name, buf in (("eigen_out", eigen_out), ("steps_out", steps_out)):
            if not (
                isinstance(buf, np.ndarray)
                and buf.dtype == np.float32
                and buf.ndim == 2
                and buf.flags.c_contiguous
                and buf.flags.writeable
            ):
                raise InputError(f"{name}: expected a writable C-contiguous 2-D float32 array")
        call(
            self._third,
            self.rows1,
            self.rows2,
            self._xyz,
            self._z_mean,
            self._inv_voxel,
            self._idx,
            int(start),
            int(stop),
            eigen_out,
            int(eigen_col),
            steps_out,
            check_threads(threads),
        )


def hybrid_rounds(
    eigen: Any,
    xyz: Any,
    neighbors: Any,
    *,
    z_mean: float,
    voxel_size: float,
    eigen_s1: Any = None,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three rounds of neighbourhood averaging of ``[eigen, zc, zc^2]``, ``zc = z - z_mean``.

    Each round is :func:`overseg.ops.smooth_rows`' ``out[i] = (v[i] + sum of v[j] over the
    valid neighbours j) / (valid + 1)`` with the same float32 arithmetic, so round 1 and
    round 3 equal ``smooth_rows(rows, 1)`` and ``smooth_rows(smooth_rows(rows, 1), 2)``
    bit for bit (``rows`` = the (N, 6) float32 array ``[eigen, zc, zc * zc]``).

    Parameters
    ----------
    eigen : (N, 4) float array: linearity, planarity, scattering, verticality.
    xyz : (N, 3) float32 voxel centroids (only z is read).
    neighbors : (N, k) integer array, values in [-1, N).
    z_mean : float32 value subtracted from z.
    voxel_size : the unit of the height steps (``inv_voxel = float32(1 / voxel_size)``).
    eigen_s1 : optional (N, 4) float array, ``smooth_rows(eigen, neighbors, 1)`` already
        computed (e.g. geometric mode's smoothed columns; a float32 column view is read in
        place): round 1 then averages only zc, zc^2.
    threads : int

    Returns
    -------
    eigen_s1 : (N, 4) float32
        The eigen-features after 1 round (``eigen_s1`` itself when it was given, else a
        column view of round 1's rows).
    eigen_s3 : (N, 4) float32
        The eigen-features after 3 rounds.
    steps : (4, N) float32
        Rows ``2 r``, ``2 r + 1`` for the scales r = 0 (1 round), 1 (3 rounds):
        ``((zc - mean_z) * inv_voxel) / 4`` and ``sqrt(max(mean_z2 - mean_z^2, 0)) *
        inv_voxel``, with ``mean_z``, ``mean_z2`` the averages of zc, zc^2 at that scale.
    """
    rounds = HybridRounds(
        eigen, xyz, neighbors, z_mean=z_mean, voxel_size=voxel_size, eigen_s1=eigen_s1,
        threads=threads,
    )  # fmt: skip
    n = len(rounds)
    e3 = np.empty((n, 4), dtype=np.float32)
    steps = np.empty((4, n), dtype=np.float32)
    rounds.third(0, n, e3, steps, threads=threads)
    return rounds.eigen_s1, e3, steps
