"""Tile-wise segmentation of scans too large for one call: :func:`segment_tiles`.

The plane is cut into square tiles of ``tile_size`` metres aligned on multiples of
``tile_size`` (so tilings of neighbouring scans line up, and so do the voxel grids, because
``tile_size`` and ``halo`` are snapped to multiples of ``voxel_size``). Every point belongs to
exactly one tile's *core* (its ``floor(x / tile_size), floor(y / tile_size)`` cell). A tile is
segmented on its core plus a ``halo`` band of the neighbouring tiles' points, which gives the
clustering context at the border; only the ids of the core points are kept. Tile ids are made
globally unique by offsetting each tile's compacted ids with the number of superpoints of the
tiles before it (tiles in row-major order of their grid index), so the result is deterministic
and independent of the executor and of the completion order.

Superpoints never cross tile borders (they are cut at the core boundary). With a fixed
``regularization`` the clustering is local, so superpoints well inside a tile core are the same
as in an untiled run; with ``n_superpoints`` each tile gets a share of the target proportional
to its points (the total is approximate: cut superpoints at the borders add a few).

Executors: ``scheduler=None`` or "processes" -> a local ``concurrent.futures`` process pool;
"serial" -> in this process; "dask" -> a ``distributed.LocalCluster``; any other string -> the
address of a running Dask scheduler; a ``distributed.Client`` is used as is.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from ._pipeline import choose_voxel_size, resolve_model
from ._validate import as_array, as_float_matrix, check_positive, check_threads, describe
from .errors import InputError
from .spatial import Tile, tile_members
from .spatial import plan_tiles as _plan_grid

__all__ = ["Tile", "plan_tiles", "segment_tiles", "DEFAULT_TILE_SIZE", "DEFAULT_HALO"]

DEFAULT_TILE_SIZE = 100.0
DEFAULT_HALO = 5.0


def _snap(value: float, step: float) -> float:
    snapped = max(1, round(value / step)) * step
    return float(snapped)


def plan_tiles(
    xyz: Any, tile_size: float = DEFAULT_TILE_SIZE, halo: float = DEFAULT_HALO, *, voxel_size: float | None = None
) -> list[Tile]:
    """Non-empty tiles covering ``xyz``, in row-major order of (iy, ix).

    ``tile_size`` and ``halo`` are snapped to multiples of ``voxel_size`` (None:
    :func:`overseg.segment.choose_voxel_size` of the geometric mode on ``xyz``).
    """
    pts = as_float_matrix(as_array(xyz, "xyz"), "xyz")
    if pts.shape[1] < 2:
        raise InputError(f"xyz: expected shape (N, 3), got {describe(pts)}")
    if voxel_size is None:
        if pts.shape[1] < 3:
            raise InputError(f"xyz: voxel_size=None needs (N, 3) coordinates, got {describe(pts)}")
        voxel_size = choose_voxel_size(pts)
    voxel_size = check_positive(voxel_size, "voxel_size")
    tile_size = _snap(check_positive(tile_size, "tile_size"), voxel_size)
    halo = 0.0 if halo == 0 else _snap(check_positive(halo, "halo"), voxel_size)
    if len(pts) == 0:
        return []
    return _plan_grid(pts[:, :2], tile_size, halo)[0]


def _segment_tile(xyz: np.ndarray, feats: np.ndarray | None, n_core: int, target: int | None, kwargs: dict) -> np.ndarray:
    """Segment one tile (core points first, then halo) and return compact ids of the core points."""
    import warnings

    from ._pipeline import segment

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the fallback warning is issued once by the caller
        labels = segment(xyz, target, features=feats, **kwargs)
    core = labels[:n_core]
    _, compact = np.unique(core, return_inverse=True)
    return compact.reshape(-1).astype(np.int64)


def _check_fallback(kwargs: dict) -> None:
    """Resolve model='default' once here so a missing model warns once, not once per tile."""
    model = kwargs.get("model", "default")
    if isinstance(model, str) and model == "default" and resolve_model(model, caller="overseg.segment_tiles", stacklevel=4) is None:
        kwargs["model"] = None


def segment_tiles(
    points: Any,
    n_superpoints: int | None = None,
    *,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    scheduler: Any = None,
    workers: int | None = None,
    features: Any = None,
    voxel_size: float | None = None,
    threads: int = 1,
    progress: bool = False,
    **segment_kwargs: Any,
) -> np.ndarray:
    """Segment a large scan tile by tile and stitch one global numbering.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array/tensor (extra columns are features)
    n_superpoints : int, optional
        Total target; each tile gets a share proportional to its point count (core + halo).
        Default: the default resolution of :func:`overseg.segment` counted on the whole scan
        (unless ``regularization`` is given).
    tile_size, halo : float
        Tile edge and halo width in metres (snapped to multiples of ``voxel_size``).
    scheduler : None | "processes" | "serial" | "dask" | address | distributed.Client
    workers : int, optional
        Pool size (processes / LocalCluster workers); default: CPU count.
    features : (N,) or (N, C) array, optional
    voxel_size : float, optional
        One voxel edge for every tile (so their grids line up); None:
        :func:`overseg.segment.choose_voxel_size` on the whole scan.
    threads : int
        Kernel threads inside each tile task (default 1: parallelism comes from the pool).
    progress : bool
        tqdm bar over tiles.
    **segment_kwargs
        Passed to :func:`overseg.segment` (model, k, resolution, regularization).

    Returns
    -------
    (N,) int64 global ids 0..S-1; every point gets exactly one id.
    """
    arr = as_array(points, "points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3) or (N, 3 + C), got {describe(arr)}")
    arr = as_float_matrix(arr, "points")
    xyz = arr[:, :3]
    n = len(xyz)
    feats = None
    if arr.shape[1] > 3:
        feats = arr[:, 3:]
    if features is not None:
        f = as_array(features, "features")
        f = as_float_matrix(f[:, None] if f.ndim == 1 else f, "features")
        if len(f) != n:
            raise InputError(f"features: expected one row per point ({n}), got {describe(f)}")
        feats = f if feats is None else np.concatenate([feats, f], axis=1)
    threads = check_threads(threads)
    if n_superpoints is not None and (isinstance(n_superpoints, bool) or int(n_superpoints) != n_superpoints or n_superpoints < 1):
        raise InputError(f"n_superpoints: expected a positive integer or None, got {n_superpoints!r}")
    if voxel_size is None:
        voxel_size = choose_voxel_size(xyz, model=segment_kwargs.get("model", "default"))
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    voxel_size = check_positive(voxel_size, "voxel_size")
    tile_size = _snap(check_positive(tile_size, "tile_size"), voxel_size)
    halo = 0.0 if halo == 0 else _snap(check_positive(halo, "halo"), voxel_size)
    tiles, order, spans = _plan_grid(xyz[:, :2], tile_size, halo)
    kwargs = dict(segment_kwargs, voxel_size=voxel_size, threads=threads)
    _check_fallback(kwargs)
    if n_superpoints is None and kwargs.get("regularization") is None:
        # the default resolution, counted once on the whole scan (halos would count twice)
        from ._pipeline import default_n_superpoints
        from .config import DEFAULT_CONFIG

        cfg = kwargs.get("config") or DEFAULT_CONFIG
        resolution = kwargs.get("resolution") or cfg.resolution
        n_superpoints = default_n_superpoints(xyz, resolution, threads=threads)

    jobs = []
    for t in tiles:
        core, halo_ids = tile_members(t, order, spans, xyz)
        members = np.concatenate([core, halo_ids])
        target = None
        if n_superpoints is not None:
            target = max(1, int(round(n_superpoints * len(members) / n)))
        jobs.append((core, members, target))

    def payload(job):
        core, members, target = job
        return (xyz[members], None if feats is None else feats[members], len(core), target, kwargs)

    results = _run(jobs, payload, scheduler, workers, progress)

    labels = np.full(n, -1, dtype=np.int64)
    offset = 0
    for (core, _, _), res in zip(jobs, results):
        labels[core] = res + offset
        offset += int(res.max()) + 1 if len(res) else 0
    if (labels < 0).any():  # pragma: no cover - guarded by construction
        raise RuntimeError("segment_tiles: some points were not assigned to a tile")
    return labels


def _run(jobs: list, payload, scheduler: Any, workers: int | None, progress: bool) -> list:
    """Execute _segment_tile over the jobs on the chosen executor, results in job order."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs), desc="tiles", unit="tile", disable=not progress, leave=False)
    try:
        if isinstance(scheduler, str) and scheduler == "serial":
            out = []
            for j in jobs:
                out.append(_segment_tile(*payload(j)))
                bar.update(1)
            return out
        if scheduler is None or (isinstance(scheduler, str) and scheduler == "processes"):
            import multiprocessing as mp

            nw = workers or min(len(jobs), os.cpu_count() or 1)
            with ProcessPoolExecutor(max_workers=max(1, nw), mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_segment_tile, *payload(j)) for j in jobs]
                out = []
                for f in futs:
                    out.append(f.result())
                    bar.update(1)
                return out
        return _run_dask(jobs, payload, scheduler, workers, bar)
    finally:
        bar.close()


def _run_dask(jobs: list, payload, scheduler: Any, workers: int | None, bar) -> list:
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise InputError(f'scheduler: Dask distributed is not installed: pip install "overseg[dask]" ({exc})') from None
    own_client = own_cluster = None
    if isinstance(scheduler, Client):
        client = scheduler
    elif isinstance(scheduler, str) and scheduler == "dask":
        own_cluster = LocalCluster(
            n_workers=workers or min(len(jobs), os.cpu_count() or 1),
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
        )
        client = own_client = Client(own_cluster)
    elif isinstance(scheduler, str):
        try:
            client = own_client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"scheduler: could not connect to Dask scheduler at {scheduler!r} ({exc})") from None
    else:
        raise InputError(f"scheduler: expected None, 'processes', 'serial', 'dask', an address or a distributed.Client, got {scheduler!r}")
    try:
        futs = []
        for j in jobs:
            xyz_t, f_t, n_core, target, kw = payload(j)
            data = client.scatter([xyz_t, f_t] if f_t is not None else [xyz_t])
            futs.append(client.submit(_segment_tile, data[0], data[1] if f_t is not None else None, n_core, target, kw, pure=False))
        out = []
        for f in futs:
            out.append(f.result())
            bar.update(1)
        return out
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
