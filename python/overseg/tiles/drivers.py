"""The public drivers: :func:`segment_tiles` (an array in memory) and :func:`segment_files`
(LAS/LAZ/COPC files and folders of adjacent tiles, streamed)."""

from __future__ import annotations

import dataclasses
import os
import shutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..attributes import AttributeNormaliser, fit_attributes, parse_spec, spec_fields
from ..errors import InputError
from ..executors import check_scheduler, check_scheduler_reachable
from ..hierarchy import check_counts
from ..pipeline import DEFAULT_ATTRIBUTES
from ..pipeline.inputs import attribute_columns, is_cloud
from ..validation import (
    as_array,
    as_float_matrix,
    check_count,
    check_positive,
    check_threads,
    describe,
)
from . import levels, seams, stages, writing
from .copc import CopcFiles, CopcSource, copc_cells
from .lasfiles import (
    LAS_SUFFIXES,
    AttributeSample,
    Input,
    SpillSource,
    expand_inputs,
    first_points,
    open_input,
    output_name,
    sample_file,
    spill,
)
from .manifest import STATE_DIR, STATE_VERSION, Manifest
from .outdir import (
    FolderLock,
    NoSpaceError,
    is_no_space,
    no_space,
    open_ids,
    remove_stale_partials,
)
from .planning import DEFAULT_HALO, DEFAULT_TILE_SIZE, grid, origin
from .records import Execution, LevelSettings, TileSettings, segment_args
from .results import Results
from .sources import AttributeSource, MemorySource

__all__ = ["segment_tiles", "segment_files", "FilesReport"]


def tile_settings(
    tile_size: float,
    halo: float,
    band: float | None,
    voxel_size: float,
    n_superpoints: int | None,
    n_total: int,
    segment_kwargs: dict,
    threads: int,
    caller: str = "segment_tiles",
) -> TileSettings:
    """The task record of passes 1 and 2 (model='default' resolved once here)."""
    args = segment_args(segment_kwargs, voxel_size, threads, caller)
    density = None
    if n_superpoints is not None and args.regularization is None and n_total:
        density = n_superpoints / n_total
    band = 2.0 * halo if band is None else check_positive(band, "band")
    return TileSettings(
        tile_size, halo, float(band), float(voxel_size), density, args.without_fallback()
    )


def check_levels(n_superpoints: Any, segment_kwargs: dict) -> tuple[int | None, list[int] | None]:
    """(finest count, every level's count or None) of a tiled run."""
    reg = segment_kwargs.get("regularization")
    if isinstance(reg, (list, tuple, np.ndarray)):
        raise InputError(
            "regularization: tiled runs take one value; "
            "nested levels come from a list of n_superpoints"
        )
    if isinstance(n_superpoints, (list, tuple, np.ndarray)):
        counts = check_counts(n_superpoints, "n_superpoints")
        if reg is not None:
            raise InputError(
                "n_superpoints/regularization: "
                "a list of counts and a regularization exclude each other"
            )
        return counts[0], counts
    return check_count(n_superpoints, "n_superpoints", allow_none=True), None


def segment_tiles(
    points: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    scheduler: Any = None,
    workers: int | None = None,
    features: Any = None,
    voxel_size: float | None = None,
    threads: int = 1,
    progress: bool = False,
    stitch: bool = True,
    band: float | None = None,
    return_graphs: bool = False,
    graph_labels: Any = None,
    feature_names: Sequence[str] | None = None,
    attributes: Any = DEFAULT_ATTRIBUTES,
    **segment_kwargs: Any,
) -> Any:
    """Segment a large scan tile by tile into one global partition without seams.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array/tensor (extra columns are features), or a PointCloud
    n_superpoints : int or sequence of ints, optional
        Total target: every tile and border window gets the same count per point. Default:
        the default resolution of :func:`overseg.segment`, counted per tile. A strictly
        decreasing list (finest first) gives nested levels with global ids: the finest is
        the tiled partition, the coarser ones come from one agglomeration of the global
        region graph of the finest superpoints (pass 3, :mod:`overseg.hierarchy`), so a
        coarse superpoint may span tiles.
    tile_size, halo : float
        Tile edge and halo width in metres (snapped to multiples of ``voxel_size``).
    scheduler : see :mod:`overseg.executors` ("serial", "processes", "dask", an address, a Client)
    workers : int, optional
        Pool size (processes / LocalCluster workers); default: CPU count.
    features : (N,) or (N, C) array, optional
    voxel_size : float, optional
        One voxel edge for every tile; None: :func:`overseg.choose_voxel_size` on the scan.
    threads : int
        Kernel threads inside each task (default 1: parallelism comes from the pool).
    progress : bool
        tqdm bars over tiles and windows.
    stitch : bool
        Re-cluster the border bands so that superpoints cross tile borders (pass 2); False:
        superpoints stop at the borders.
    band : float, optional
        Half-width of the re-clustered border bands in metres (default ``2 * halo``).
    return_graphs : bool
        Also return the superpoint graph of every level (:mod:`overseg.graph`), built from
        per-tile statistics over global ids (edges across tile borders included).
    graph_labels : (N,) integer array, optional
        Semantic labels for the graphs' majority label (negative = unlabelled).
    feature_names : names of the feature columns in the graphs (default: the attribute
        columns' names for ``attributes``, else attr0, attr1, ...)
    attributes : "auto", "none" or field names, for a PointCloud
        The attribute columns of :func:`overseg.segment`'s ``attributes=`` (the rule of
        :func:`overseg.attributes.point_attributes`, fitted on the whole cloud, so every
        tile gets the columns the untiled run would), before ``features``; default
        :data:`overseg.pipeline.DEFAULT_ATTRIBUTES`; a bare array has no attributes.
    **segment_kwargs
        Passed to :func:`overseg.segment` (model, k, resolution, regularization, config).

    Returns
    -------
    (N,) int64 global ids 0..S-1 (every point gets exactly one id); with a list of counts a
    list of those, finest first; with ``return_graphs`` a pair (ids, list of SuperpointGraph).
    """
    cols = attribute_columns(points, attributes)
    arr = as_array(points.xyz if is_cloud(points) else points, "points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"points: expected shape (N, 3) or (N, 3 + C), got {describe(arr)}")
    arr = as_float_matrix(arr, "points")
    xyz = np.ascontiguousarray(arr[:, :3], dtype=np.float64)
    n = len(xyz)
    feats = arr[:, 3:].astype(np.float64) if arr.shape[1] > 3 else None
    if features is not None:
        f = as_array(features, "features")
        f = as_float_matrix(f[:, None] if f.ndim == 1 else f, "features")
        if len(f) != n:
            raise InputError(f"features: expected one row per point ({n}), got {describe(f)}")
        f = f.astype(np.float64)
        feats = f if feats is None else np.concatenate([feats, f], axis=1)
    if cols is not None and cols.features is not None:  # first, as segment() orders them
        other = 0 if feats is None else feats.shape[1]
        a = cols.values.astype(np.float64)
        feats = a if feats is None else np.concatenate([a, feats], axis=1)
        if feature_names is None:
            feature_names = (*cols.names, *(f"feature_{i}" for i in range(other)))
    threads = check_threads(threads)
    n_superpoints, counts = check_levels(n_superpoints, segment_kwargs)
    glab = None
    if graph_labels is not None:
        glab = as_array(graph_labels, "graph_labels")
        if glab.shape != (n,) or not (np.issubdtype(glab.dtype, np.integer) or glab.size == 0):
            raise InputError(f"graph_labels: expected ({n},) integer labels, got {describe(glab)}")
        glab = glab.astype(np.int64)
    check_scheduler(scheduler)
    check_scheduler_reachable(scheduler)
    if voxel_size is None:
        model = segment_kwargs.get("model", stages.DEFAULT_MODEL)
        voxel_size = stages.choose_voxel_size(xyz, model=model) if n else 0.1
    ts, halo = grid(tile_size, halo, voxel_size)
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        out = [empty] * len(counts) if counts else empty
        return (out, []) if return_graphs else out
    settings = tile_settings(ts, halo, band, voxel_size, n_superpoints, n, segment_kwargs, threads)
    execution = Execution(scheduler, workers, progress)
    source = MemorySource(xyz, feats, ts, labels=glab)
    results = Results(None)
    cells, corners, offsets = seams.run_passes(
        source, sorted(source.counts()), settings, results, execution, stitch
    )
    labels = np.full(n, -1, dtype=np.int64)
    used = seams.assemble(labels, results, cells, corners, offsets)
    if (labels < 0).any():  # pragma: no cover - guarded by construction
        raise RuntimeError("segment_tiles: some points were not assigned to a tile")
    final = (np.cumsum(used) - 1)[labels]
    if counts is None and not return_graphs:
        return final
    n_sp = int(final.max()) + 1
    lsettings = LevelSettings(settings, bool(return_graphs), origin(cells, ts))
    lv = levels.run_levels(
        source,
        cells,
        lsettings,
        results,
        lambda src: levels.IdsInMemory(src.ref, final[src.ref]),
        n_sp,
        counts,
        execution,
        threads=threads,
        attribute_names=feature_names,
    )
    out = [mp[final] for mp in levels.level_maps(lv.parents, n_sp)] if counts else final
    return (out, lv.graphs) if return_graphs else out


@dataclass
class FilesReport:
    """What :func:`segment_files` did: outputs written, per-file errors, sizes."""

    outputs: dict[str, str]  # input path -> output path
    errors: dict[str, str]  # input path -> message
    n_points: int
    n_superpoints: int
    n_tiles: int
    n_windows: int
    voxel_size: float
    skipped: bool = False  # everything was already done by an earlier run
    level_superpoints: list = field(default_factory=list)  # per nested level (finest first)
    graph: str | None = None  # the superpoint graph file, when asked
    attributes: tuple = ()  # the attribute / feature columns segmented with (as Segmentation's)

    @property
    def ok(self) -> bool:
        return not self.errors


def segment_files(
    inputs: Any,
    output: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    tile_size: float = DEFAULT_TILE_SIZE,
    halo: float = DEFAULT_HALO,
    scheduler: Any = None,
    workers: int | None = None,
    features: Sequence[str] = (),
    voxel_size: float | None = None,
    threads: int = 1,
    progress: bool = False,
    stitch: bool = True,
    band: float | None = None,
    resume: bool = True,
    chunk_size: int = 1_000_000,
    keep_state: bool = False,
    graph: str | os.PathLike | None = None,
    wait: bool = False,
    attributes: Any = None,
    **segment_kwargs: Any,
) -> FilesReport:
    """Segment LAS/LAZ/COPC files (a file, a folder, a glob or a list) as one scan, streamed.

    Adjacent files are one scan: halos and border windows take points from the neighbouring
    files, and ids are unique over all outputs. Every input gets one output (``output`` is a
    folder; with a single input it may be the output file) holding every input point and
    attribute in the input's order plus a ``superpoint`` field. A re-run with the same
    settings reuses the finished tiles from ``OUTDIR/.overseg-state``; a file that is
    missing or corrupt is reported in ``FilesReport.errors`` and the others still finish.

    ``features``: per-point dimensions of the files used as features, raw (e.g.
    ("intensity",)). ``attributes``: "auto" or field names: the attribute columns of
    :func:`overseg.segment`'s ``attributes=`` instead
    (:func:`overseg.attributes.point_attributes`: robust per scan, intensity per flight line),
    fitted once on the whole scan during the planning pass, on every k-th point (at most
    :data:`overseg.tiles.lasfiles.ATTRIBUTE_SAMPLE`; a smaller scan on all of its points, so
    its columns are those of the in-memory rule exactly) and applied in every tile; "auto"
    reads the fields every input has. ``FilesReport.attributes`` names the columns.
    ``n_superpoints``: total target over all files; a strictly decreasing list gives nested
    levels with ids global over all files (written as ``superpoint_0``, ``superpoint_1``, ...;
    ``superpoint`` = the finest), from one agglomeration of the global region graph (pass 3).
    ``graph``: also write the superpoint graph of every level of the whole job to this
    ``.npz`` (:func:`overseg.graph.load_graphs`; majority labels from the LAS
    classification, mapped with ``asprs-default``, except for COPC inputs). Pass 3 results
    are kept in the state folder like those of passes 1 and 2, so a re-run skips them.
    Other parameters as :func:`segment_tiles`.
    The scratch copy (coordinates, point index and features, 32 bytes per point + 8 per
    feature) and the results are removed after a complete run unless ``keep_state``.

    One run at a time writes into an output folder: a second run into it raises InputError
    at once, or with ``wait`` waits until the first is done. An input without points is
    skipped with a warning (no output); the voxel size (``voxel_size=None``) is chosen from
    points of every input. A full disk (outputs, scratch or state files) raises one
    InputError naming the file ("no space left on device"); nothing about the inputs is
    recorded then, so a re-run after space is freed goes on where this one stopped.
    """
    check_scheduler(scheduler)
    threads = check_threads(threads)
    n_superpoints, level_counts = check_levels(n_superpoints, segment_kwargs)
    mode, names = parse_spec(attributes)
    if mode != "none" and features:
        raise InputError("features/attributes: raw features and the attribute rule exclude "
                         "each other; list the fields in attributes")  # fmt: skip
    graph_path = _check_graph_path(graph)
    check_scheduler_reachable(scheduler)  # before the spill, not after it
    chunk_size = check_count(chunk_size, "chunk_size")
    paths = expand_inputs(inputs)
    out = Path(output) if isinstance(output, (str, os.PathLike)) else None
    if out is None:
        raise InputError(f"output: expected a folder or file path, got {type(output).__name__}")
    single_file = len(paths) == 1 and out.suffix.lower() in LAS_SUFFIXES and not out.is_dir()
    out_dir = out.parent if single_file else out
    if not single_file:
        with no_space(out_dir):
            out_dir.mkdir(parents=True, exist_ok=True)
    elif not out_dir.exists():
        raise InputError(f"{out}: directory {out_dir} does not exist")
    # absolute paths: tasks on remote workers read them (the folder must be shared)
    paths = [Path(os.path.abspath(p)) for p in paths]
    out_dir = Path(os.path.abspath(out_dir))
    targets = {
        str(p): str(out_dir / out.name if single_file else out_dir / output_name(p)) for p in paths
    }
    if len(set(targets.values())) != len(targets):
        raise InputError("inputs: two inputs have the same file name; their outputs would collide")
    job = FilesJob(
        targets=targets,
        state=out_dir / STATE_DIR / (out.name if single_file else "scan"),
        n_superpoints=n_superpoints,
        level_counts=level_counts,
        graph=graph_path,
        features=tuple(features or ()),
        attributes=None if mode == "none" else mode if mode == "auto" else list(names),
        tile_size=tile_size,
        halo=halo,
        band=band,
        voxel_size=voxel_size,
        threads=threads,
        stitch=stitch,
        resume=resume,
        chunk_size=int(chunk_size),
        keep_state=keep_state,
        segment_kwargs=segment_kwargs,
        execution=Execution(scheduler, workers, progress),
    )
    with no_space(job.state.parent):
        job.state.parent.mkdir(exist_ok=True)
    with FolderLock(job.state.parent / f"{job.state.name}.lock", wait=wait), no_space(out_dir):
        return _run_files(job)


@dataclass(frozen=True)
class FilesJob:
    """The checked arguments of one :func:`segment_files` run."""

    targets: dict  # input path -> output path
    state: Path  # the state folder of this run (scratch, results, manifest)
    n_superpoints: int | None
    level_counts: list | None
    graph: Path | None
    features: tuple
    tile_size: float
    halo: float
    band: float | None
    voxel_size: float | None
    threads: int
    stitch: bool
    resume: bool
    chunk_size: int
    keep_state: bool
    segment_kwargs: dict
    execution: Execution
    attributes: Any = None  # the attribute spec ("auto" or a list of names), None: raw features

    def settings(self, inputs_ok: list[Input]) -> dict:
        """What a re-run must share with this one to reuse its state."""
        return {
            "version": STATE_VERSION,
            "inputs": [
                (i.path, os.path.getsize(i.path), os.stat(i.path).st_mtime_ns) for i in inputs_ok
            ],
            "tile_size": self.tile_size,
            "halo": self.halo,
            "band": self.band,
            "voxel_size": self.voxel_size,
            "n_superpoints": self.level_counts or self.n_superpoints,
            "graph": self.graph is not None,
            "features": self.features,
            "stitch": self.stitch,
            "segment": {k: str(v) for k, v in sorted(self.segment_kwargs.items())},
            **({"attributes": self.attributes} if self.attributes is not None else {}),
        }


def _run_files(job: FilesJob) -> FilesReport:
    """segment_files once the output folder is locked."""
    if job.attributes is not None:  # the raw fields the rule reads, copied per point
        job = dataclasses.replace(job, features=_attribute_fields(job.attributes, job.targets))
    targets, state, names, graph_path = job.targets, job.state, job.features, job.graph
    # temporaries of runs that were killed while writing (also with resume=False)
    for target in [*map(Path, targets.values()), *([graph_path] if graph_path else [])]:
        remove_stale_partials(target.parent, target.name)
    for folder in (state, state / "results"):
        remove_stale_partials(folder)
    errors: dict[str, str] = {}
    inputs_ok = _open_inputs([Path(p) for p in targets], names, errors)
    n_total = sum(i.count for i in inputs_ok)
    copc_mode = bool(inputs_ok) and all(i.copc for i in inputs_ok)
    manifest = Manifest(state, job.settings(inputs_ok), job.resume)
    if manifest.all_done({i.path: targets[i.path] for i in inputs_ok}, graph_path):
        plan = manifest.plan
        return FilesReport(
            {i.path: targets[i.path] for i in inputs_ok},
            errors,
            n_total,
            int(plan["n_superpoints"]),
            int(plan["n_tiles"]),
            int(plan["n_windows"]),
            float(plan["voxel_size"]),
            skipped=True,
            level_superpoints=list(plan.get("levels", [])),
            graph=None if graph_path is None else str(graph_path),
            attributes=_columns(plan, names),
        )
    if not inputs_ok:
        return FilesReport({}, errors, 0, 0, 0, 0, float(job.voxel_size or 0.0))

    # plan: the voxel size, the grid, and per-tile scratch files (not for COPC)
    plan = manifest.plan
    if plan is None:
        plan = _plan(job, inputs_ok, copc_mode, errors)
        manifest.plan = plan  # the scratch files are complete: a re-run starts from here
        manifest.save()
    else:
        errors.update(plan["errors"])
    voxel, ts, hl = float(plan["voxel_size"]), float(plan["tile_size"]), float(plan["halo"])
    files = {(a, b): v for a, b, v in plan["files"]}
    good = [inputs_ok[i] for i in plan["good"]]
    n_good = sum(i.count for i in good)
    labels = graph_path is not None
    if copc_mode:
        source = CopcFiles(
            [(CopcSource(i.path, i.base, names, labels=labels), i.mins, i.maxs) for i in good],
            len(names),
        )
    else:
        source = SpillSource(str(state / "points"), ts, len(names), files, labels=labels)
    if "attributes" in plan:  # the rule fitted on the scan, applied in every tile
        source = AttributeSource(source, names, AttributeNormaliser.from_dict(plan["attributes"]))
    columns = _columns(plan, names)
    cells = [(a, b) for a, b, c in plan["cells"] if c > 0]

    tsettings = tile_settings(
        ts,
        hl,
        job.band,
        voxel,
        job.n_superpoints,
        n_good,
        job.segment_kwargs,
        job.threads,
        caller="segment_files",
    )
    execution = job.execution
    results = Results(str(state / "results"))
    cells, corners, offsets = seams.run_passes(
        source, cells, tsettings, results, execution, job.stitch
    )
    total = offsets["_total"]
    dtype = np.int32 if total < 2**31 else np.int64
    ids = open_ids(state / "ids.npy", n_total, dtype)
    used = seams.assemble(ids, results, cells, corners, offsets)
    remap = (np.cumsum(used) - 1).astype(dtype)
    n_sp = int(used.sum())
    plan.update(n_superpoints=n_sp, n_tiles=len(cells), n_windows=len(corners))
    maps = None
    lv = None
    if (job.level_counts is not None or graph_path is not None) and n_sp:
        # pass 3 reads the final finest ids by path: compact them in place first
        writing.compact_ids(ids, remap)
        remap = None
        lsettings = LevelSettings(tsettings, labels, origin(cells, ts))
        ids_file = levels.IdsFile(str(state / "ids.npy"))
        lv = levels.run_levels(
            source,
            cells,
            lsettings,
            results,
            lambda src: ids_file,
            n_sp,
            job.level_counts,
            execution,
            threads=job.threads,
            attribute_names=columns,
        )
        if job.level_counts is not None:
            maps = levels.level_maps(lv.parents, n_sp)
            plan["levels"] = [int(mp.max()) + 1 if len(mp) else 0 for mp in maps]
    manifest.plan = plan
    manifest.save()

    outputs: dict[str, str] = {}
    for inp in good:
        target = targets[inp.path]
        try:
            writing.write_output(inp, target, ids, remap, job.chunk_size, maps,
                                 threads=job.threads)
        except NoSpaceError:
            raise
        except InputError as exc:
            if is_no_space(exc, Path(target).parent):
                raise NoSpaceError(f"{target}: cannot write (no space left on device)") from None
            errors[inp.path] = str(exc)
            continue
        outputs[inp.path] = target
        manifest.outputs[inp.path] = target
        manifest.save()
    del ids
    if graph_path is not None and lv is not None and lv.graphs is not None:
        writing.write_graphs(graph_path, lv.graphs)
        manifest.graph = str(graph_path)
        manifest.save()
    if not errors and not job.keep_state:
        writing.remove_scratch(state)
    return FilesReport(
        outputs,
        errors,
        n_good,
        n_sp,
        len(cells),
        len(corners),
        voxel,
        level_superpoints=list(plan.get("levels", [])),
        graph=str(graph_path) if graph_path is not None and manifest.graph else None,
        attributes=columns,
    )


def _columns(plan: dict, names: tuple) -> tuple[str, ...]:
    """The columns a planned run segments with: the fitted rule's, else the raw features."""
    if "attributes" in plan:
        return tuple(plan["attributes"]["report"]["columns"])
    return tuple(names)


def _attribute_fields(spec: Any, targets: dict) -> tuple[str, ...]:
    """The raw fields the attribute rule of ``spec`` reads
    (:func:`overseg.attributes.spec_fields`): among the dimensions of every readable input
    ("auto"), or of any (a list: an input that lacks one is reported per file). One value per
    point each."""
    dims = []
    for p in targets:
        try:
            header, _ = open_input(Path(p))
        except InputError:
            continue  # reported per file by _open_inputs
        dims.append(header.point_format)
    if not dims:
        return ()
    names = [list(pf.dimension_names) for pf in dims]
    every = [d for d in names[0] if all(d in n for n in names)]
    fields = spec_fields(spec, every if spec == "auto" else dict.fromkeys(sum(names, [])))
    for pf in dims:
        for f in fields:
            if f in pf.dimension_names and pf.dimension_by_name(f).num_elements != 1:
                raise InputError(f"attributes: {f!r} has several values per point; "
                                 "pass it as features")  # fmt: skip
    return fields


def _check_graph_path(graph: Any) -> Path | None:
    if graph is None:
        return None
    if not isinstance(graph, (str, os.PathLike)) or not os.fspath(graph).lower().endswith(".npz"):
        raise InputError(f"graph: expected a .npz path, got {graph!r}")
    graph_path = Path(os.path.abspath(graph))
    if not graph_path.parent.is_dir():
        raise InputError(f"graph: directory {graph_path.parent} does not exist")
    return graph_path


def _open_inputs(paths: list[Path], names: tuple, errors: dict[str, str]) -> list[Input]:
    """The readable inputs with their first global point index; the others go to
    ``errors``; an input without points is skipped with a warning."""
    inputs_ok: list[Input] = []
    base = 0
    for p in paths:
        try:
            header, is_copc = open_input(p)
            missing = [nm for nm in names if nm not in header.point_format.dimension_names]
            if missing:
                raise InputError(f"{p}: has no dimension {missing[0]!r} for the features")
        except InputError as exc:
            errors[str(p)] = str(exc)
            continue
        count = int(header.point_count)
        if count == 0:
            warnings.warn(
                f"{p}: no points, skipped (no output is written for it)", UserWarning, stacklevel=5
            )
            continue
        inputs_ok.append(
            Input(str(p), base, count, is_copc, tuple(header.mins), tuple(header.maxs))
        )
        base += count
    return inputs_ok


def _voxel_sample(inputs: list[Input], chunk_size: int) -> np.ndarray:
    """Full-density points of every input to choose the voxel size from: the first points
    of each (about ``chunk_size`` in all; COPC: each file's densest node)."""
    share = -(-chunk_size // len(inputs))
    parts = [first_points(inp, share) for inp in inputs]
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


def _plan(job: FilesJob, inputs_ok: list[Input], copc_mode: bool, errors: dict[str, str]) -> dict:
    """The voxel size, the grid, the non-empty tiles and (not for COPC) the per-tile scratch
    files of every input; an input that cannot be read goes to ``errors`` (a full disk
    stops the run and records nothing)."""
    state, names = job.state, job.features
    if job.voxel_size is None:
        model = job.segment_kwargs.get("model", stages.DEFAULT_MODEL)
        sample = _voxel_sample(inputs_ok, job.chunk_size)
        voxel = stages.choose_voxel_size(sample, model=model) if len(sample) else 0.1
    else:
        voxel = check_positive(job.voxel_size, "voxel_size")
    ts, hl = grid(job.tile_size, job.halo, voxel)
    counts: dict = {}
    files: dict = {}
    shutil.rmtree(state / "points", ignore_errors=True)
    (state / "points").mkdir()
    spilled = SpillSource(
        str(state / "points"), ts, len(names), files, labels=job.graph is not None
    )
    good = []
    sample = None
    if job.attributes is not None:
        sample = AttributeSample(sum(i.count for i in inputs_ok), names)
    for no, inp in enumerate(inputs_ok):
        try:
            if copc_mode:
                if sample is not None:  # first: a file that fails it adds no tiles
                    sample_file(inp, no, names, job.chunk_size, sample)
                copc_cells(inp, ts, counts, files, no)
            else:
                spill(inp, no, spilled, ts, names, job.chunk_size, counts, sample)
            good.append(no)
        except NoSpaceError:
            raise
        except InputError as exc:
            errors[inp.path] = str(exc)
    fitted = {}
    if sample is not None:  # the rule fitted on the whole scan's sample
        fitted["attributes"] = fit_attributes(sample.cloud(), job.attributes).to_dict()
    return {
        **fitted,
        "voxel_size": voxel,
        "tile_size": ts,
        "halo": hl,
        "good": good,
        "cells": [[k[0], k[1], c] for k, c in sorted(counts.items())],
        "files": [[k[0], k[1], v] for k, v in sorted(files.items())],
        "errors": dict(errors),  # what the inputs are: a later output failure is not
    }
