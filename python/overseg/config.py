"""Segmentation settings as data: :class:`SegmentConfig`, the one place defaults live.

``overseg.segment(points, config=SegmentConfig(...))`` reads every tuning knob from the
config it is given (or :data:`DEFAULT_CONFIG`); no module global is read as a knob. A config
is frozen: derive variants with :meth:`SegmentConfig.replace`::

    cfg = overseg.SegmentConfig().replace(coarsen=None, weights={"height": 1.0})
    labels = overseg.segment(xyz, 1000, model=None, config=cfg)

The fields group into the voxel rule, the neighbourhoods, the geometric descriptor recipe,
the default superpoint count and the clustering. Where a value was chosen by a measurement,
the measurement is in ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Tuple

from .errors import InputError
from .validation import check_count, check_nonnegative, check_positive

__all__ = ["DescriptorWeights", "SegmentConfig", "DEFAULT_CONFIG"]


@dataclass(frozen=True)
class DescriptorWeights:
    """Weight of each column group of the geometric descriptors (0 leaves a group out).

    Attributes
    ----------
    xyz : coordinates / spatial scale (compactness of the superpoints)
    eigen : linearity, planarity, scattering, verticality (each in [0, 1])
    normal : ``|normal|`` components
    height : log1p(height above the local ground / ``height_scale``)
    features : robust-standardised per-point attributes (intensity, colour); the group has
        unit total variance whatever its number of columns
    """

    xyz: float = 1.0
    eigen: float = 1.0
    normal: float = 0.0
    height: float = 2.0
    features: float = 0.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = check_nonnegative(getattr(self, f.name), f"weights.{f.name}")
            object.__setattr__(self, f.name, value)


@dataclass(frozen=True)
class SegmentConfig:
    """Every knob of :func:`overseg.segment`, frozen and validated on construction.

    Voxel rule
    ----------
    auto_voxel_sizes : candidate voxel edges (m) for ``voxel_size=None`` in geometric mode;
        the largest whose point-weighted occupancy (points sharing an average point's
        voxel, itself included) is at most ``auto_occupancy`` is used (the smallest when none
        is). A voxel far below the point spacing only copies the points into the graph.
    auto_occupancy : the occupancy bound of that rule.
    auto_sample : points sampled (fixed seed) to estimate the occupancy.
    model_voxel_size : voxel edge for an encoder that does not state its own grid.

    Neighbourhoods
    --------------
    k : neighbours per voxel in the adjacency graph handed to the clustering.
    feature_k : neighbours per voxel for the covariance (normals, eigen-features).
    smoothing : rounds of neighbourhood averaging of the eigen-features / ``|normal|``.

    Descriptors
    -----------
    weights : :class:`DescriptorWeights` of the geometric descriptor groups (a mapping of
        some group names is accepted and completed with the defaults).
    height_scale : metres of the log-compressed height above ground.
    ground_cell, ground_window : cell (m) and window (m) of the local ground estimate
        (:func:`overseg.spatial.height_above_ground`).
    spatial_alpha : the xyz columns are divided by ``spatial_alpha`` x the expected
        superpoint side.
    model_xyz_weight : weight of the xyz columns appended to learned embeddings.

    Count
    -----
    resolution : metres per superpoint side of the default count (occupied
        ``resolution``-m cubes) when neither ``n_superpoints`` nor ``regularization`` is given.
    area_cell : cell (m) used to estimate the scanned surface area.

    Clustering (:func:`overseg.ops.cluster_superpoints`)
    ----------------------------------------------------
    coarsen : parallel coarsening rounds down to ``coarsen`` x the target before the exact
        greedy; None = exact greedy from the first merge.
    size_exponent, boundary_weight : merge-cost modifiers (0 keeps the merge keys local,
        which tiling relies on).
    """

    auto_voxel_sizes: Tuple[float, ...] = (0.1, 0.12, 0.15, 0.2, 0.25, 0.3)
    auto_occupancy: float = 3.0
    auto_sample: int = 1 << 17
    model_voxel_size: float = 0.1
    k: int = 8
    feature_k: int = 12
    smoothing: int = 1
    weights: DescriptorWeights = field(default_factory=DescriptorWeights)
    height_scale: float = 4.0
    ground_cell: float = 1.0
    ground_window: float = 25.0
    spatial_alpha: float = 30.0
    model_xyz_weight: float = 1.0
    resolution: float = 2.0
    area_cell: float = 0.5
    coarsen: Optional[float] = 1.5
    size_exponent: float = 0.0
    boundary_weight: float = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        sizes = tuple(check_positive(v, "auto_voxel_sizes") for v in tuple(self.auto_voxel_sizes))
        if not sizes:
            raise InputError("auto_voxel_sizes: expected at least one voxel size")
        set_(self, "auto_voxel_sizes", tuple(sorted(sizes)))
        for name in ("auto_occupancy", "model_voxel_size", "height_scale", "ground_cell",
                     "ground_window", "spatial_alpha", "resolution", "area_cell"):
            set_(self, name, check_positive(getattr(self, name), name))
        for name in ("auto_sample", "k", "feature_k"):
            set_(self, name, check_count(getattr(self, name), name))
        set_(self, "smoothing", check_count(self.smoothing, "smoothing", minimum=0))
        for name in ("model_xyz_weight", "size_exponent", "boundary_weight"):
            set_(self, name, check_nonnegative(getattr(self, name), name))
        if self.coarsen is not None:
            c = check_positive(self.coarsen, "coarsen")
            if c < 1:
                raise InputError(f"coarsen: expected None or a number >= 1, got {self.coarsen!r}")
            set_(self, "coarsen", c)
        w = self.weights
        if isinstance(w, Mapping):
            unknown = set(w) - {f.name for f in dataclasses.fields(DescriptorWeights)}
            if unknown:
                raise InputError(f"weights: unknown descriptor groups {sorted(unknown)}")
            w = DescriptorWeights(**dict(w))
        if not isinstance(w, DescriptorWeights):
            raise InputError(
                f"weights: expected DescriptorWeights or a mapping, got {type(w).__name__}"
            )
        set_(self, "weights", w)

    def replace(self, **changes: Any) -> "SegmentConfig":
        """A copy with some fields changed; ``weights`` may be a partial mapping."""
        w = changes.get("weights")
        if isinstance(w, Mapping):
            changes["weights"] = dataclasses.replace(self.weights, **dict(w))
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise InputError(f"config: unknown fields {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-Python form (JSON-serialisable), e.g. for logs and result files."""
        d = dataclasses.asdict(self)
        d["auto_voxel_sizes"] = list(self.auto_voxel_sizes)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SegmentConfig":
        d = dict(d)
        if "auto_voxel_sizes" in d:
            d["auto_voxel_sizes"] = tuple(d["auto_voxel_sizes"])
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise InputError(f"config: unknown fields {sorted(unknown)}")
        return cls(**d)


#: the configuration ``segment()`` uses when none is given
DEFAULT_CONFIG = SegmentConfig()
