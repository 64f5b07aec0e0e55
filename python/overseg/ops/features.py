"""Covariance features of neighbourhoods and neighbour smoothing
(``cpp/bindings/features.cpp``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..errors import InputError
from ..validation import (
    as_array,
    as_points,
    check_count,
    check_threads,
    describe,
)
from .common import call, float32_rows, index_table

__all__ = [
    "GeometricFeatures",
    "geometric_features",
    "geometric_block",
    "smooth_rows",
    "FEATURE_NAMES",
]


FEATURE_NAMES = ("linearity", "planarity", "scattering", "verticality")


@dataclass(frozen=True)
class GeometricFeatures:
    """Result of :func:`geometric_features` (all float32).

    Attributes
    ----------
    linearity, planarity, scattering : (N,)
        ``(s1 - s2) / s1``, ``(s2 - s3) / s1``, ``s3 / s1`` with ``s_i = sqrt(l_i)`` the
        square roots of the covariance eigenvalues ``l1 >= l2 >= l3`` (as in SPG); they
        sum to 1.
    verticality : (N,)
        ``|u_z| / |u|`` with ``u = l1 |v1| + l2 |v2| + l3 |v3|`` (eigenvectors v_i,
        component-wise absolute values), as in SPG: near 1 for poles, ~0.7 for walls,
        near 0 for horizontal surfaces.
    normals : (N, 3)
        Unit eigenvector of the smallest eigenvalue, oriented so that ``n_z >= 0``.
    eigenvalues : (N, 3)
        ``l1, l2, l3`` of the population covariance (divided by the point count).
    """

    linearity: np.ndarray
    planarity: np.ndarray
    scattering: np.ndarray
    verticality: np.ndarray
    normals: np.ndarray
    eigenvalues: np.ndarray

    def as_array(self) -> np.ndarray:
        """(N, 4) float32 columns ``[linearity, planarity, scattering, verticality]``."""
        return np.stack([self.linearity, self.planarity, self.scattering, self.verticality], axis=1)

    def __len__(self) -> int:
        return int(len(self.linearity))


def geometric_features(xyz: Any, neighbors: Any, *, threads: int = 0) -> GeometricFeatures:
    """Covariance (eigenvalue) features of each point's neighbourhood.

    The neighbourhood of point i is i itself plus every valid entry of ``neighbors[i]``
    (-1 padding and entries equal to i are ignored; repeated entries count repeatedly).
    Offsets from the point are taken in float64, the population covariance is
    decomposed with Eigen's ``SelfAdjointEigenSolver<Matrix3d>``; negative round-off
    eigenvalues are clamped to 0.

    A neighbourhood without extent (no valid neighbour, or all its points identical)
    gets ``linearity = planarity = 0``, ``scattering = 1``, ``verticality = 0``,
    ``normal = (0, 0, 1)`` and zero eigenvalues, never NaN. Collinear neighbourhoods
    give linearity 1 and a normal perpendicular to the line (which one is arbitrary).

    Parameters
    ----------
    xyz : (N, 3) float32 or float64 array or tensor
    neighbors : (N, k) integer array (int32 or int64), values in [-1, N)
        E.g. the indices returned by :func:`knn`.
    threads : int

    Returns
    -------
    GeometricFeatures
    """
    pts = as_points(xyz, "xyz")
    idx = index_table(neighbors, "neighbors", len(pts), len(pts))
    threads = check_threads(threads)
    if idx.dtype == np.int32:
        fn = (
            _core.geometric_features_f32_i32
            if pts.dtype == np.float32
            else _core.geometric_features_f64_i32
        )
    else:
        fn = (
            _core.geometric_features_f32
            if pts.dtype == np.float32
            else _core.geometric_features_f64
        )
    lin, plan, scat, vert, normals, eig = call(fn, pts, idx, threads)
    return GeometricFeatures(lin, plan, scat, vert, normals, eig)


def _feature_kernel(name: str, pts: np.ndarray, idx: np.ndarray):
    """The ``_core`` variant ``name`` + ``_f32``/``_f64`` + ``_i32`` for these dtypes."""
    suffix = ("_f32" if pts.dtype == np.float32 else "_f64") + (
        "_i32" if idx.dtype == np.int32 else ""
    )
    return getattr(_core, name + suffix)


def geometric_block(
    xyz: Any, neighbors: Any, *, threads: int = 0, normals: bool = True
) -> np.ndarray:
    """(N, 7) float32 ``[linearity, planarity, scattering, verticality, |n_x|, |n_y|, |n_z|]``.

    The columns of :func:`geometric_features` that the geometric descriptors smooth, computed
    in one pass into one array (the same values bit for bit: ``as_array()`` and
    ``abs(normals)``), without the six separate arrays and their copies.

    Parameters
    ----------
    xyz, neighbors, threads
        As in :func:`geometric_features`.
    normals : bool
        False: the (N, 4) eigen-features alone (the same values as the first four columns).
    """
    pts = as_points(xyz, "xyz")
    idx = index_table(neighbors, "neighbors", len(pts), len(pts))
    threads = check_threads(threads)
    cols = 7 if normals else 4
    return call(_feature_kernel("geometric_block", pts, idx), pts, idx, threads, cols)


def smooth_rows(
    values: Any,
    neighbors: Any,
    rounds: int = 1,
    *,
    threads: int = 0,
    out: Any = None,
    scale: Any = None,
) -> np.ndarray:
    """``rounds`` passes of averaging each row with its neighbours' rows.

    One pass: ``out[i] = (values[i] + sum(values[j] for valid j in neighbors[i])) / (valid + 1)``
    (-1 entries ignored), summed in float32 in column order, then the row itself, then one
    division: for C >= 2 columns bit-identical to the numpy expression
    ``((values[nb] * valid[..., None]).sum(1) + values) / (valid.sum(1) + 1)`` (for C == 1
    numpy sums pairwise, so the two agree to float32 rounding).
    Each pass reads the previous pass's rows (Jacobi style).

    Parameters
    ----------
    values : (N,) or (N, C) float array (computed in float32); float32 columns of a wider
        array (contiguous columns, any row stride) are read in place, without a copy
    neighbors : (N, k) integer array, values in [-1, N) (int32 is used without a copy)
    rounds : int >= 0 (0 returns a float32 copy)
    threads : int
    out : optional (N, C) float32 array the result is written into (e.g. columns of a wider
        descriptor array: contiguous columns, any row stride; it must not overlap ``values``),
        and returned; 2-D ``values`` only
    scale : optional C factors (or one): the result times ``np.float32(scale)``, one float32
        product per value (bit-identical to ``smooth_rows(...) * np.float32(scale)``)

    Returns
    -------
    (N, C) float32 (or (N,) for 1-D input); ``out`` when given
    """

    arr = as_array(values, "values")
    if arr.ndim not in (1, 2):
        raise InputError(f"values: expected shape (N,) or (N, C), got {describe(arr)}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"values: expected a numeric array, got {describe(arr)}")
    v = arr if float32_rows(arr) else None
    if v is None:
        v = np.ascontiguousarray(arr if arr.ndim == 2 else arr[:, None], dtype=np.float32)
    rounds = check_count(rounds, "rounds", minimum=0)
    idx = index_table(neighbors, "neighbors", len(v), len(v))
    threads = check_threads(threads)
    i32 = idx.dtype == np.int32
    if out is None and scale is None:
        fn = _core.smooth_rows_i32 if i32 else _core.smooth_rows
        res = call(fn, v, idx, int(rounds), threads)
        return res[:, 0] if arr.ndim == 1 else res
    if arr.ndim != 2:
        raise InputError(f"values: out and scale need 2-D values, got {describe(arr)}")
    c = v.shape[1]
    factors = np.ones(c, np.float32) if scale is None else np.asarray(scale, dtype=np.float32)
    if factors.ndim == 0:
        factors = np.full(c, factors, dtype=np.float32)
    if factors.shape != (c,):
        raise InputError(f"scale: expected one factor or {c}, got {describe(factors)}")
    if out is None:
        out = np.empty((len(v), c), dtype=np.float32)
    if not isinstance(out, np.ndarray) or out.shape != v.shape or not float32_rows(out):
        raise InputError(
            f"out: expected a float32 array of shape {v.shape} with contiguous columns, "
            f"got {describe(out)}"
        )
    if not out.flags.writeable:
        raise InputError("out: expected a writable array")
    if np.may_share_memory(out, v):
        raise InputError("out: must not overlap values")
    fn = _core.smooth_rows_into_i32 if i32 else _core.smooth_rows_into
    call(fn, v, idx, int(rounds), factors, out, threads)
    return out
