""":func:`segment`: raw points to superpoints, a short composition of the stages.

``voxelize -> neighbours -> describe -> cluster [-> nest] -> propagate``
(:mod:`overseg.pipeline.stages`),
with the descriptor provider of ``model`` (:func:`overseg.providers.resolve`), the voxel
edge of :func:`choose_voxel_size` and the target count / spatial scale of
:func:`~overseg.pipeline.stages.target_and_scale`. Without details, arrays no later stage
needs are dropped from the graph as soon as possible (bounded memory on 10M+ points).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from ..config import DEFAULT_CONFIG, SegmentConfig
from ..errors import InputError
from ..hierarchy import Hierarchy, check_counts, check_regularizations
from ..providers import check_config, check_model, provider_edge_weights, resolve
from ..validation import (
    check_count,
    check_positive,
    check_threads,
    result_count_note,
    warn_result_count,
)
from ..voxel_graph import GraphFields, VoxelGraph
from . import stages as st
from .inputs import as_features, attribute_columns, is_level_list, split_points
from .timing import StageTimer
from .voxel_size import provider_voxel_size

__all__ = [
    "segment",
    "Segmentation",
    "DEFAULT_MODEL",
    "DEFAULT_ATTRIBUTES",
    "resolve_model",
    "voxel_descriptors",
]

#: what ``segment(points)`` (and the CLI's ``--model``) use when no model is named: None =
#: geometric descriptors, "default" = the bundled learned encoder. Chosen by the held-back
#: comparison of the model card (``overseg/weights/README.md``).
DEFAULT_MODEL: Optional[str] = None

#: which attributes of a PointCloud ``segment()`` (``attributes=``) and the CLI
#: (``overseg segment --features``) use when none are named: "none" = geometry only, "auto" =
#: every attribute the scan has (:func:`overseg.pipeline.inputs.attribute_columns`). Decided by
#: the held-back measurement of ``benchmarks/bench_attributes.py`` under the defaults' rule
#: (``overseg.train.boundary.DEFAULT_RULE``): on the test files of the model card the attribute
#: columns do not beat xyz only on OOA and BR at 1050 superpoints and at one superpoint per
#: 25 m^2 and 100 m^2, so the default is geometry only (``benchmarks/attributes/``).
DEFAULT_ATTRIBUTES: str = "none"


@dataclass
class Segmentation(GraphFields):
    """Detailed result of :func:`segment` (``return_details=True``).

    Attributes
    ----------
    labels : (N,) int64
        Superpoint id of every input point, 0..S-1.
    centroids : (S, 3) float64
        Mean input coordinate of each superpoint's points (input frame).
    sizes : (S,) int64
        Points per superpoint.
    n_superpoints : int
        S.
    voxel_labels : (M,) int64
        Superpoint id of every voxel.
    graph : VoxelGraph
        The voxel graph of the run (:mod:`overseg.voxel_graph`): inverse, centroids, counts,
        int64 edges, voxel size, origin, descriptor layout (descriptors and the k-NN table
        are not kept). ``voxel_inverse``, ``voxel_centroids``, ``voxel_counts``, ``edges``,
        ``voxel_size`` and ``origin`` read it.
    mode : str
        "geometric", "model" or "boundary" (the learned contour prior).
    timings : dict[str, float]
        Wall-clock seconds per stage (load model and embed (model mode), voxelize, knn,
        descriptors, cluster, levels (several counts), propagate, total).
    cpu_timings : dict[str, float]
        Process CPU seconds (all threads) per stage, same keys: robust on a loaded machine.
    config : SegmentConfig
        The configuration the run used.
    attributes : tuple of str
        The names of the extra (non-geometric) columns the call segmented with, in column
        order: the scan's attribute columns (``attributes=``, e.g. ``("intensity", "red",
        "green", "blue", "return_ratio", ...)``), then ``feature_0``, ``feature_1``, ... for
        ``features=`` and the extra columns of an (N, 3 + C) array; empty for geometry only.
        With the learned contour prior (``mode="boundary"``): the attribute groups
        ("intensity", "rgb") the prior read.
    """

    labels: np.ndarray
    centroids: np.ndarray
    sizes: np.ndarray
    n_superpoints: int
    voxel_labels: np.ndarray
    graph: VoxelGraph
    mode: str
    timings: dict = field(default_factory=dict)
    cpu_timings: dict = field(default_factory=dict)
    config: SegmentConfig = DEFAULT_CONFIG
    attributes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(len(self.labels))


def resolve_model(model: Any, *, caller: str = "overseg.segment", stacklevel: int = 3) -> Any:
    """The encoder ``model`` names (loaded), or None for geometric mode.

    ``model="default"`` that cannot be loaded (torch missing, weights missing) warns once
    with a ``RuntimeWarning`` naming the reason and falls back to geometric mode (None);
    any other model that cannot be loaded raises :class:`InputError`. The descriptor
    provider itself: :func:`overseg.providers.resolve`.
    """
    return resolve(model, caller=caller, stacklevel=stacklevel + 1).net


def _summary(labels, vlab, graph: VoxelGraph, mode, timer, cfg, attributes=()) -> Segmentation:
    m = graph.n_voxels
    s = int(vlab.max()) + 1 if m else 0
    vc = graph.counts.astype(np.float64)
    if m:
        sizes = np.bincount(vlab, weights=vc, minlength=s).astype(np.int64)
        # centroid from the voxel sums (means * counts), relative to origin for precision
        rel = graph.centroids - graph.origin
        cen = np.stack(
            [np.bincount(vlab, weights=rel[:, c] * vc, minlength=s) for c in range(3)], axis=1
        )
        centroids = cen / np.maximum(sizes, 1)[:, None] + graph.origin
    else:
        sizes = np.zeros(0, dtype=np.int64)
        centroids = np.zeros((0, 3), dtype=np.float64)
    return Segmentation(
        labels=labels,
        centroids=centroids,
        sizes=sizes,
        n_superpoints=s,
        voxel_labels=vlab,
        graph=graph,
        mode=mode,
        timings=timer.timings,
        cpu_timings=timer.cpu_timings,
        config=cfg,
        attributes=tuple(attributes),
    )


def _check_levels(n_superpoints, regularization):
    """(first count, first regularization, level counts, level regularizations)."""
    level_counts = level_regs = None
    if is_level_list(n_superpoints):
        level_counts = check_counts(n_superpoints, "n_superpoints")
        n_superpoints = level_counts[0]
    if is_level_list(regularization):
        level_regs = check_regularizations(regularization, "regularization")
        regularization = level_regs[0]
        if not regularization > 0:
            raise InputError(f"regularization: expected positive values, got {level_regs!r}")
    several = level_counts is not None or level_regs is not None
    if several and (n_superpoints is not None) == (regularization is not None):
        raise InputError(
            "n_superpoints/regularization: give the levels as a list in one of them "
            "and leave the other out"
        )
    n_superpoints = check_count(n_superpoints, "n_superpoints", allow_none=True)
    if regularization is not None:
        regularization = check_positive(regularization, "regularization")
    return n_superpoints, regularization, level_counts, level_regs


def segment(
    points: Any,
    n_superpoints: int | Sequence[int] | None = None,
    *,
    voxel_size: float | None = None,
    model: Any = DEFAULT_MODEL,
    features: Any = None,
    attributes: Any = DEFAULT_ATTRIBUTES,
    threads: int = 0,
    progress: bool = False,
    return_details: bool = False,
    k: int | None = None,
    resolution: float | None = None,
    regularization: float | Sequence[float] | None = None,
    config: SegmentConfig | None = None,
) -> np.ndarray | list[np.ndarray] | Segmentation | Hierarchy:
    """Partition a point cloud into spatially connected superpoints.

    Parameters
    ----------
    points : (N, 3) or (N, 3 + C) array or tensor, float32/float64, or a PointCloud
        Coordinates at any scale (UTM is fine); extra columns are used as features. A
        PointCloud (``overseg.load``) brings its attribute fields (see ``attributes``); an
        array has none (geometry only).
    n_superpoints : int or sequence of ints, optional
        Target number of superpoints; the result is within +-10 %. By default the number of
        occupied ``resolution``-metre cubes (about one superpoint per 2 m x 2 m of surface).
        A strictly decreasing list (finest first, e.g. ``[20000, 4000, 1000]``) gives nested
        levels from one clustering pass (:mod:`overseg.hierarchy`): level ``l + 1`` is a
        union of level-``l`` superpoints, every superpoint is connected, every count is hit
        unless the voxel graph has more connected components. An unsorted list is refused
        (InputError), not reordered.
    voxel_size : float, optional
        Edge of the voxels the graph is built on (metres). Points in one voxel share an id.
        None (default): :func:`choose_voxel_size` -- chosen from the point density in
        geometric mode, the encoder's grid with a learned model.
    model : None (the default), "default", path, module or DescriptorProvider
        None/"none": geometric descriptors (the default: on held-back scans the bundled
        encoder does not beat them, see the model card); "default": the bundled learned
        encoder (falls back to geometric descriptors with a RuntimeWarning when
        unavailable); a checkpoint path or an ``nn.Module``: that encoder; an object with
        the :class:`overseg.providers.DescriptorProvider` methods: its descriptors.
    features : (N,) or (N, C) array, optional
        Per-point columns of your own (any values); standardised per column, after the
        ``attributes`` columns.
    attributes : "none", "auto" or a list of field names
        Which fields of a PointCloud become columns, by the one rule of
        :func:`overseg.pipeline.inputs.attribute_columns` (the CLI's ``--features``): "auto"
        = intensity, red, green, blue, nir and the return columns that the scan has and that
        vary; names = those fields (a field the scan lacks raises InputError); each robustly
        normalised per scan, intensity per flight line (``point_source_id``); absent fields
        are absent, never zero-filled. Default :data:`DEFAULT_ATTRIBUTES` ("none": on the
        held-back test files the columns did not beat geometry only). Arrays: "auto" and
        "none" mean geometry only, names raise InputError. ``Segmentation.attributes``
        names the columns used.
    threads : int
        Worker threads for the kernels, 0 = all cores.
    progress : bool
        Show a tqdm bar over the stages.
    return_details : bool
        Return a :class:`Segmentation` instead of the id array (with several levels a
        :class:`overseg.hierarchy.Hierarchy`: per level labels, centroids, sizes, parents).
    k : int, optional
        Neighbours per voxel in the adjacency graph (default ``config.k``).
    resolution : float, optional
        Metres per superpoint side for the default count (default ``config.resolution``;
        ignored when ``n_superpoints`` or ``regularization`` is given).
    regularization : float or sequence of floats, optional
        Fixed clustering regularisation instead of a target count (locality-preserving:
        used by :mod:`overseg.tiles` so that tiles agree with an untiled run). A strictly
        increasing list gives nested levels, as a list of counts does.
    config : SegmentConfig, optional
        Every other knob (:mod:`overseg.config`); default :data:`overseg.config.DEFAULT_CONFIG`.

    Returns
    -------
    (N,) int64 ids 0..S-1, or a :class:`Segmentation`; with several levels a list of
    (N,) int64 arrays (finest first) or a :class:`overseg.hierarchy.Hierarchy`.

    Raises
    ------
    InputError
        Wrong shape/dtype, NaN or inf coordinates, bad parameters.
    """
    cfg = check_config(config)
    xyz, extra = split_points(points)
    n = len(xyz)
    feats = as_features(features, n)
    if extra is not None:
        feats = extra if feats is None else np.concatenate([extra, feats], axis=1)
    cols = attribute_columns(points, attributes)
    used = () if feats is None else tuple(f"feature_{i}" for i in range(feats.shape[1]))
    column_names = None  # set when attribute columns lead: providers read them by name
    if cols is not None and cols.features is not None:
        used = column_names = cols.names + used
        feats = cols.values if feats is None else np.concatenate([cols.values, feats], axis=1)
    if voxel_size is not None:
        voxel_size = check_positive(voxel_size, "voxel_size")
    threads = check_threads(threads)
    resolution = cfg.resolution if resolution is None else check_positive(resolution, "resolution")
    k = st.check_k(k, cfg)
    n_superpoints, regularization, level_counts, level_regs = _check_levels(
        n_superpoints, regularization
    )
    model = check_model(model)
    if n_superpoints is not None and regularization is not None:
        warn_result_count(
            result_count_note(n_superpoints, 0, n_points=n, regularization=regularization)
        )

    multi = level_counts is not None or level_regs is not None
    load = ["load model"] if model is not None else []
    tail = ["cluster"] + (["levels"] if multi else []) + ["propagate"]
    names = load + ["voxelize", "knn"] + (["embed"] if model is not None else []) + ["descriptors"]
    timer = StageTimer(names + tail, progress and n > 0)
    # the provider loads first (its own stage): its grid is the default voxel, and a
    # default model that cannot load falls back to geometric mode before any work
    provider = resolve(model)
    if model is not None:
        timer.done("load model")
    names = load + ["voxelize", "knn"] + list(provider.stage_names) + tail
    timer.reorder(names)
    if voxel_size is None:
        voxel_size = provider_voxel_size(provider, xyz, cfg)

    keep_centroids = return_details or provider.needs_centroids
    graph = st.voxelize_checked(xyz, feats, voxel_size, not return_details, threads, keep_centroids)
    graph = graph.replace(feature_names=column_names)
    timer.done("voxelize")
    if graph.n_voxels <= 1:
        n_lv = len(level_counts or level_regs or [0])
        vlabs = [np.zeros(graph.n_voxels, dtype=np.int64)] * n_lv
        parents = [np.zeros(graph.n_voxels, dtype=np.int64)] * (n_lv - 1)
        graph = graph.replace(edges=np.zeros((0, 2), dtype=np.int64), features=None, local=None)
        for s in names[names.index("voxelize") + 1 : -1]:
            timer.done(s)
    else:
        graph = st.neighbours(graph, k, provider=provider, config=cfg, threads=threads)
        timer.done("knn")
        target, scale = st.target_and_scale(
            graph, n_superpoints, regularization, resolution, cfg, threads
        )
        graph = st.describe(
            graph,
            spatial_scale=scale,
            provider=provider,
            config=cfg,
            threads=threads,
            progress=progress,
            done=timer.done,
        )
        ew = provider_edge_weights(provider, graph, cfg)  # None in geometric mode
        # not needed by the clustering (the float64 centroids only by the details)
        graph = graph.replace(
            neighbors=None,
            features=None,
            local=None,
            centroids=graph.centroids if return_details else None,
        )
        vlab = st.cluster(
            graph, target, regularization=regularization, config=cfg, threads=threads,
            edge_weights=ew,
        )  # fmt: skip
        timer.done("cluster")
        vlabs, parents = [vlab], []
        if multi:
            # the coarser levels continue the greedy on the contracted graph of the finest
            counts = None if level_counts is None else [target] + level_counts[1:]
            vlabs, parents = st.nest(graph, vlab, counts, level_regs, config=cfg, threads=threads)
            timer.done("levels")
        graph = graph.replace(descriptors=None)

    labels_per_level = [st.propagate(graph, v) for v in vlabs]
    timer.done("propagate")
    timer.close()
    if return_details:
        graph = graph.replace(edges=graph.edges.astype(np.int64, copy=False))
    if multi:
        if not return_details:
            return labels_per_level
        segs = [
            _summary(lab, v, graph, provider.mode, timer, cfg, used)
            for lab, v in zip(labels_per_level, vlabs)
        ]
        n_lv = len(vlabs)
        return Hierarchy.from_segmentations(
            segs, parents, level_counts or [None] * n_lv, level_regs or [None] * n_lv
        )
    vlab, labels = vlabs[0], labels_per_level[0]
    if regularization is None:
        got = int(vlab.max()) + 1 if len(vlab) else 0
        warn_result_count(
            result_count_note(
                n_superpoints, got, n_points=n, n_voxels=len(vlab), voxel_size=voxel_size
            )
        )
    if not return_details:
        return labels
    seg = _summary(labels, vlab, graph, provider.mode, timer, cfg, used)
    if hasattr(provider, "last_attributes"):  # the learned contour prior / embedding
        seg = dataclasses.replace(seg, attributes=tuple(provider.last_attributes))
    return seg


def voxel_descriptors(
    xyz: np.ndarray,
    features: np.ndarray | None,
    *,
    voxel_size: float,
    model: Any = None,
    k: int | None = None,
    spatial_scale: float = 1.0,
    config: SegmentConfig | None = None,
    threads: int = 0,
) -> VoxelGraph:
    """Deprecated: the stages ``voxelize``, ``neighbours`` and ``describe`` of
    :mod:`overseg.pipeline` (this returns their :class:`VoxelGraph`, edges and inverse int64).
    """
    warnings.warn(
        "overseg.pipeline.voxel_descriptors is deprecated: compose the stages "
        "voxelize, neighbours and describe of overseg.pipeline",
        DeprecationWarning,
        stacklevel=2,
    )
    cfg = check_config(config)
    pts, _ = split_points(xyz)
    feats = as_features(features, len(pts))
    voxel_size = check_positive(voxel_size, "voxel_size")
    threads = check_threads(threads)
    k = st.check_k(k, cfg)
    provider = resolve(model, caller="overseg.voxel_descriptors")
    graph = st.voxelize_checked(pts, feats, voxel_size, False, threads)
    graph = st.neighbours(graph, k, provider=provider, config=cfg, threads=threads)
    graph = st.describe(
        graph, spatial_scale=spatial_scale, provider=provider, config=cfg, threads=threads
    )
    return graph.replace(inverse=graph.inverse.astype(np.int64), edges=graph.edges.astype(np.int64))
