"""Descriptor providers: what turns a :class:`~overseg.voxel_graph.VoxelGraph` into descriptors.

The describe stage of :mod:`overseg.pipeline` asks one :class:`DescriptorProvider` for the
per-voxel descriptors the clustering sees. This module holds the interface, the registry
and the geometric provider (``model=None``: covariance features, height above ground,
standardised point features; :func:`geometric_descriptors`). The learned providers (the
hybrid encoder, the PTv3-family encoders) live in :mod:`overseg.model.provider`, which
registers them; the pipeline never imports model code and the model never imports the
pipeline: both sit on this module.

How a model finds its provider. ``resolve(model)``: None (or "none" / "geometric") gives
the geometric provider; an object with the provider methods is used as it is; anything else
("default", a checkpoint path, an ``nn.Module``) goes to the factory registered under
:data:`LEARNED` (``register_provider(LEARNED, factory)``). When no factory of that name is
registered yet, the module named for it in :data:`PROVIDER_MODULES` is imported with
:mod:`importlib` on first use and registers itself. This keeps model loading lazy (no torch
import in geometric mode), keeps the import graph one-way (model -> providers, never
providers -> model at import time), and needs no package metadata: entry points would only
work for an installed distribution, while overseg is also run from a checkout
(``PYTHONPATH=python``). A third party replaces or adds a provider with
:func:`register_provider`.
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol, runtime_checkable

import numpy as np

from . import ops
from .config import DEFAULT_CONFIG, SegmentConfig
from .errors import InputError
from .spatial import height_above_ground
from .validation import as_array, as_float_array, check_count, describe
from .voxel_graph import DescriptorLayout, VoxelGraph, check_graph

__all__ = [
    "DescriptorProvider",
    "DescribeRequest",
    "GeometricProvider",
    "LEARNED",
    "PROVIDER_MODULES",
    "register_provider",
    "registered_providers",
    "resolve",
    "check_model",
    "check_config",
    "geometric_descriptors",
    "geometric_layout",
    "descriptor_offsets",
    "robust_center_spread",
    "robust_scale",
    "feature_count",
    "BOUNDARY",
    "provider_edge_weights",
]

#: registry name of the factory that loads "default", checkpoint paths and nn.Modules
LEARNED = "learned"
#: provider modules imported on first use of their name (they call register_provider)
PROVIDER_MODULES = {LEARNED: "overseg.model.provider", "boundary": "overseg.model.boundary"}
#: registry name of the learned contour prior (``model="boundary"``, a prior's ``.npz`` file
#: or a :class:`overseg.model.boundary.BoundaryPrior`): geometric descriptors + per-edge
#: boundary weights (:func:`provider_edge_weights`)
BOUNDARY = "boundary"

Done = Callable[[str], None]


def _no_stage(name: str) -> None:
    return None


@dataclass(frozen=True)
class DescribeRequest:
    """What the describe stage gives a provider's :meth:`~DescriptorProvider.describe` with
    the graph (one object, so a provider's signature does not grow with the stage's).

    Attributes
    ----------
    spatial_scale : float
        Metres per unit of the xyz columns (:func:`overseg.pipeline.spatial_scale`; a tiled
        run gives one common value).
    config : SegmentConfig
        The run's settings (checked).
    threads : int
        Kernel threads (checked; 0 = all cores).
    progress : bool
        Whether a model provider shows a progress bar.
    done : callable
        ``done(name)``, called as each of the provider's ``stage_names`` finishes (timings).
    """

    spatial_scale: float
    config: SegmentConfig = DEFAULT_CONFIG
    threads: int = 0
    progress: bool = False
    done: Done = _no_stage


@runtime_checkable
class DescriptorProvider(Protocol):
    """What the describe stage needs from a descriptor source.

    Attributes
    ----------
    name : str
        Registry name ("geometric", "hybrid", "encoder", ...).
    mode : str
        "geometric" or "model" (``overseg.Segmentation.mode``).
    net : object or None
        The loaded encoder, None for geometric descriptors.
    uses_neighbourhoods : bool
        Whether :meth:`describe` reads ``graph.neighbors`` (the k-NN query then takes
        ``max(k, config.feature_k)`` neighbours; otherwise ``k`` and no table is kept).
    needs_centroids : bool
        Whether :meth:`describe` reads the float64 ``graph.centroids`` (else only the
        float32 ``graph.local``: a labels-only run drops the centroids before the k-NN).
    stage_names : tuple of str
        Timing stages :meth:`describe` reports through ``done``, in order.
    """

    name: str
    mode: str
    net: Any
    uses_neighbourhoods: bool
    needs_centroids: bool
    stage_names: tuple

    def voxel_size(self, config: SegmentConfig) -> Optional[float]:
        """The voxel edge this provider needs, or None for geometric mode's automatic one."""
        ...

    def layout(self, config: SegmentConfig, n_features: int) -> DescriptorLayout:
        """Column layout of the descriptors of a graph with ``n_features`` feature columns."""
        ...

    def describe(self, graph: VoxelGraph, request: DescribeRequest) -> np.ndarray:
        """(M, layout.width) float32 descriptors of ``graph`` (M > 1)."""
        ...


# ------------------------------------------------------------------ geometric descriptors


def check_config(config: Any) -> SegmentConfig:
    """``config`` as a SegmentConfig (None: the default); InputError for anything else."""
    if config is None:
        return DEFAULT_CONFIG
    if not isinstance(config, SegmentConfig):
        raise InputError(f"config: expected an overseg.SegmentConfig, got {type(config).__name__}")
    return config


def robust_center_spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column: median and a robust spread (IQR/1.35, falling back to std, then 1)."""
    x = as_array(x, "x")  # any numeric dtype as it is (the statistics follow its precision)
    if x.ndim not in (1, 2) or x.dtype.kind not in "biuf" or len(x) == 0:
        raise InputError(f"x: expected a non-empty numeric (N,) or (N, C) array, got {describe(x)}")
    med = np.median(x, axis=0)
    q75, q25 = np.percentile(x, [75, 25], axis=0)
    spread = (q75 - q25) / 1.349
    std = x.std(axis=0)
    return med, np.where(spread > 1e-9, spread, np.where(std > 1e-9, std, 1.0))


def robust_scale(x: np.ndarray) -> np.ndarray:
    """Columns standardised by their median and robust spread (:func:`robust_center_spread`)."""
    x = as_float_array(x, "x")
    if x.ndim == 1:
        x = x[:, None]
    if len(x) == 0:
        return x.astype(np.float32)
    med, spread = robust_center_spread(x)
    return ((x - med) / spread).astype(np.float32)


def descriptor_offsets(config: SegmentConfig, n_features: int) -> np.ndarray:
    """Column offsets of the groups of :func:`geometric_descriptors`: xyz, eigen, normal,
    height, features (a group of weight 0 has width 0)."""
    w = check_config(config).weights
    n_features = check_count(n_features, "n_features", minimum=0)
    widths = [
        3 if w.xyz else 0,
        4 if w.eigen else 0,
        3 if w.normal else 0,
        1 if w.height else 0,
        n_features if w.features else 0,
    ]
    return np.cumsum([0] + widths)


def geometric_layout(config: SegmentConfig, n_features: int, extra: int = 0) -> DescriptorLayout:
    """Layout of :func:`geometric_descriptors` (plus ``extra`` columns on the right)."""
    config = check_config(config)
    col = descriptor_offsets(config, n_features)
    feat = slice(int(col[4]), int(col[5])) if col[5] > col[4] else None
    w = config.weights
    extra = check_count(extra, "extra", minimum=0)
    return DescriptorLayout(
        width=int(col[-1]) + int(extra),
        xyz_columns=slice(0, 3) if w.xyz else None,
        xyz_weight=float(w.xyz),
        feature_columns=feat,
        feature_weight=float(w.features),
    )


def _aligned_rows(m: int, width: int) -> np.ndarray:
    """An uninitialised C-contiguous (m, width) float32 array whose first row starts on a
    64-byte boundary: the clustering gathers the rows of its neighbours, and a row of 16
    (8) values then lies in one cache line instead of straddling two (numpy's own buffers
    start 16 bytes past one)."""
    buf = np.empty(m * width + 16, dtype=np.float32)
    skip = (-buf.ctypes.data % 64) // 4
    return buf[skip : skip + m * width].reshape(m, width)


def geometric_descriptors(
    local_xyz: np.ndarray,
    neighbors: np.ndarray,
    features: np.ndarray | None = None,
    *,
    spatial_scale: float,
    origin: Any = None,
    config: Optional[SegmentConfig] = None,
    threads: int = 0,
    extra_cols: int = 0,
    parts: Optional[dict] = None,
) -> np.ndarray:
    """Per-voxel geometric descriptors used by ``segment(model=None)``.

    Columns (each group times its ``config.weights`` entry; groups of weight 0 are left out):
    ``xyz / spatial_scale`` (compactness), linearity, planarity, scattering, verticality
    (``ops.geometric_features`` over the k-NN neighbourhood, averaged ``config.smoothing``
    times over the neighbours), ``|normal|``, log-compressed height above the local ground
    (:func:`overseg.spatial.height_above_ground`), and robust-standardised ``features``
    columns (the feature group has unit total variance whatever the number of columns).

    Parameters
    ----------
    local_xyz : (M, 3) float32 recentred voxel centroids
    neighbors : (M, k) int32 or int64 k-NN indices (-1 padded, self excluded)
    features : (M, C) per-voxel attributes or None
    spatial_scale : float
        Metres per unit of the coordinate features.
    origin : (3,) float64 offset of ``local_xyz`` (aligns the ground cells); default 0
    config : SegmentConfig, optional
    extra_cols : uninitialised columns appended on the right for the caller (the hybrid
        encoder's embedding), so no (M, D) concatenation copy is made
    parts : optional dict that receives the unsmoothed ``"eigen"`` (M, 4) features (a
        float32 column view of ``ops.geometric_block``'s result) and the ``"height"`` above
        ground (M,) (both computed when absent from the weights), for reuse
    """
    cfg = check_config(config)
    w = cfg.weights
    # the kernels check shapes and dtypes; the arrays are used as they are (no copies)
    for name, arr in (("local_xyz", local_xyz), ("neighbors", neighbors), ("features", features)):
        if not isinstance(arr, np.ndarray) and (arr is not None or name != "features"):
            raise InputError(f"{name}: expected a numpy array, got {describe(arr)}")
    # each group is written into its columns of one preallocated float32 array (no concat)
    m = len(local_xyz)
    use_feat = features is not None and features.shape[1] and w.features
    col = descriptor_offsets(cfg, features.shape[1] if use_feat else 0)
    out = _aligned_rows(m, int(col[-1]) + int(extra_cols))
    if w.eigen or w.normal or parts is not None:
        # both groups from one (M, 7) block (ops.geometric_block: the features and |normal|
        # in one pass; (M, 4) without |normal| when its weight is 0) and one smoothing pass
        # over the neighbour table, which writes the weighted columns straight into their
        # place in ``out`` (smooth_rows averages every column on its own and then multiplies
        # by its float32 weight: the values of the smoothed group times the weight). Its
        # threads are the first to write ``out``, so the fresh pages are touched in
        # parallel; the parts get a view of the eigen columns
        block = ops.geometric_block(local_xyz, neighbors, threads=threads, normals=bool(w.normal))
        if parts is not None:
            parts["eigen"] = block[:, :4]
        lo, hi = (4 if not w.eigen else 0), (4 if not w.normal else 7)
        if w.eigen or w.normal:
            scale = [w.eigen] * (4 if w.eigen else 0) + [w.normal] * (3 if w.normal else 0)
            ops.smooth_rows(
                block[:, lo:hi],
                neighbors,
                cfg.smoothing,
                threads=threads,
                out=out[:, col[1] : col[3]],
                scale=scale,
            )
        del block
    if w.xyz:
        np.multiply(local_xyz, np.float32(w.xyz / spatial_scale), out=out[:, col[0] : col[1]])
    if w.height or parts is not None:
        h = height_above_ground(
            local_xyz,
            cell=cfg.ground_cell,
            window=cfg.ground_window,
            origin=origin,
            threads=threads,
        )
        if parts is not None:
            parts["height"] = h
        if w.height:
            # w.height * log1p(h / height_scale) in float32 with one (M,) temporary
            t = np.divide(h, np.float32(cfg.height_scale))
            np.log1p(t, out=t)
            np.multiply(t, w.height, out=t)
            out[:, col[3]] = t
    if use_feat:
        scaled = robust_scale(features) / math.sqrt(features.shape[1])
        out[:, col[4] : col[5]] = w.features * scaled
    return out


def feature_count(graph: VoxelGraph) -> int:
    """Feature columns of a graph (0 without features)."""
    graph = check_graph(graph, "feature_count")
    return 0 if graph.features is None else int(graph.features.shape[1])


class GeometricProvider:
    """``model=None``: :func:`geometric_descriptors` of the voxel graph."""

    name = "geometric"
    mode = "geometric"
    net = None
    uses_neighbourhoods = True
    needs_centroids = False
    stage_names = ("descriptors",)

    def voxel_size(self, config: SegmentConfig) -> Optional[float]:
        return None

    def layout(self, config: SegmentConfig, n_features: int) -> DescriptorLayout:
        return geometric_layout(config, n_features)

    def describe(self, graph: VoxelGraph, request: DescribeRequest) -> np.ndarray:
        r = request
        desc = self.columns(graph, r.spatial_scale, r.config, r.threads)
        r.done("descriptors")
        return desc

    def columns(
        self,
        graph: VoxelGraph,
        spatial_scale: float,
        config: SegmentConfig,
        threads: int = 0,
        extra_cols: int = 0,
        parts: Optional[dict] = None,
    ) -> np.ndarray:
        """:func:`geometric_descriptors` of ``graph`` (``extra_cols`` / ``parts`` as there:
        what a provider that adds columns on the right reuses)."""
        return geometric_descriptors(
            graph.local,
            graph.neighbors,
            graph.features,
            spatial_scale=spatial_scale,
            origin=graph.origin,
            config=config,
            threads=threads,
            extra_cols=extra_cols,
            parts=parts,
        )

    def __repr__(self) -> str:
        return "GeometricProvider()"


# ------------------------------------------------------------------ registry

_FACTORIES: dict[str, Callable[[Any], DescriptorProvider]] = {
    "geometric": lambda model: GeometricProvider(),
}


def register_provider(name: str, factory: Callable[[Any], DescriptorProvider]) -> None:
    """Register ``factory(model) -> DescriptorProvider`` under ``name`` (replaces an earlier one).

    :data:`LEARNED` is the factory :func:`resolve` calls for "default", checkpoint paths and
    ``nn.Module`` s; :mod:`overseg.model.provider` registers it when imported.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"name: expected a non-empty string, got {name!r}")
    if not callable(factory):
        raise InputError(f"factory: expected a callable, got {type(factory).__name__}")
    _FACTORIES[name] = factory


def registered_providers() -> list[str]:
    """Names of the registered factories (the lazily imported ones once imported)."""
    return sorted(_FACTORIES)


def _factory(name: str) -> Callable[[Any], DescriptorProvider]:
    if name not in _FACTORIES and name in PROVIDER_MODULES:
        importlib.import_module(PROVIDER_MODULES[name])  # registers itself (may raise ImportError)
    try:
        return _FACTORIES[name]
    except KeyError:
        raise InputError(f"model: no descriptor provider registered as {name!r}") from None


def check_model(model: Any) -> Any:
    """``model`` normalised: None for geometric mode, else "default", a path or an object."""
    if model is None:
        return None
    if isinstance(model, os.PathLike):
        model = os.fspath(model)
    if isinstance(model, str):
        if model.lower() in ("none", "geometric", ""):
            return None
        if model not in ("default", BOUNDARY) and not os.path.exists(model):
            raise InputError(
                f"model: expected 'default', None or an existing checkpoint path, got {model!r} "
                "(file not found)"
            )
    return model


def _is_boundary(model: Any) -> bool:
    if isinstance(model, str):
        return model == BOUNDARY or model.lower().endswith(".npz")
    if isinstance(model, tuple):  # (prior, embedding)
        return any(getattr(m, "provider", None) == BOUNDARY for m in model)
    return getattr(model, "provider", None) == BOUNDARY


def provider_edge_weights(
    provider: Any, graph: VoxelGraph, config: Optional[SegmentConfig] = None
) -> Optional[tuple[np.ndarray, float]]:
    """``provider.edge_weights(graph, config)`` -> (per-edge weights, boundary_exponent) for
    the cluster stage, or None when the provider has no such method or returns None (the
    geometric provider: the clustering runs exactly as without it)."""
    fn = getattr(provider, "edge_weights", None)
    if fn is None or graph.edges is None or len(graph.edges) == 0:
        return None
    return fn(graph, check_config(config))


def _check_describe(provider: Any) -> None:
    """InputError unless ``provider.describe`` takes ``(graph, request)``."""
    try:
        sig = inspect.signature(provider.describe)
    except (TypeError, ValueError):  # no signature to read (a C method): let the call tell
        return
    try:
        sig.bind(None, None)
    except TypeError:
        raise InputError(
            f"model: {type(provider).__name__}.describe{sig} must take (graph, request), "
            "request an overseg.providers.DescribeRequest"
        ) from None


def resolve(
    model: Any, *, caller: str = "overseg.segment", stacklevel: int = 3
) -> DescriptorProvider:
    """The descriptor provider of ``model`` (see the module docstring).

    ``model="default"`` that cannot be loaded (torch missing, weights missing) warns once
    with a ``RuntimeWarning`` naming the reason and falls back to the geometric provider;
    any other model that cannot be loaded raises :class:`InputError`.
    """
    model = check_model(model)
    if model is None:
        return GeometricProvider()
    if isinstance(model, DescriptorProvider):  # every attribute and method of the protocol
        _check_describe(model)
        return model
    if _is_boundary(model):
        try:
            return _factory(BOUNDARY)(model)
        except (ImportError, FileNotFoundError) as exc:
            raise InputError(f"model: could not load {model!r}: {exc}") from None
    try:
        return _factory(LEARNED)(model)
    except (ImportError, FileNotFoundError, AttributeError) as exc:
        if not (isinstance(model, str) and model == "default"):
            raise InputError(f"model: could not load {model!r}: {exc}") from None
        warnings.warn(
            f"{caller}: the bundled learned model is not available ({type(exc).__name__}: "
            f"{exc}); falling back to geometric descriptors (model=None)",
            RuntimeWarning,
            stacklevel=stacklevel,
        )
        return GeometricProvider()
