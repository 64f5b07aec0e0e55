"""Point cloud files: the :class:`PointCloud` container.

A :class:`PointCloud` holds float64 coordinates, every other per-point field of its source
under ``attributes`` (original dtypes kept), optional semantic ``labels`` (int64, -1 =
unlabeled) and ``meta`` (format-specific header information needed to write the cloud back
faithfully).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional

import numpy as np

from .errors import InputError

__all__ = ["PointCloud"]


@dataclass
class PointCloud:
    """Points with per-point attributes.

    Attributes
    ----------
    xyz:
        (N, 3) float64 C-contiguous coordinates (scaled real-world values for LAS).
    attributes:
        Per-point arrays of length N, keyed by field name, with the dtypes of the source
        file (e.g. LAS ``intensity`` uint16, ``classification`` uint8, extra bytes).
    labels:
        Optional (N,) int64 semantic labels, -1 for unlabeled points.
    meta:
        Format information: ``format`` ("las", "laz", "ply", "npy", "npz", "text",
        "synthetic", ...) and whatever is needed to write the file back (LAS header with
        scale/offset/point format/version/VLRs, PLY comments, text delimiter, ...).
    """

    xyz: np.ndarray
    attributes: Dict[str, np.ndarray] = field(default_factory=dict)
    labels: Optional[np.ndarray] = None
    meta: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        xyz = np.asarray(self.xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise InputError(f"PointCloud.xyz: expected shape (N, 3), got shape {xyz.shape}")
        if not (np.issubdtype(xyz.dtype, np.floating) or np.issubdtype(xyz.dtype, np.integer)):
            raise InputError(f"PointCloud.xyz: expected a numeric array, got dtype {xyz.dtype}")
        self.xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        n = len(self.xyz)
        attrs = {}
        for name, values in dict(self.attributes).items():
            arr = np.asarray(values)
            if arr.ndim == 0 or arr.shape[0] != n:
                raise InputError(
                    f"PointCloud.attributes[{name!r}]: expected one value per point ({n}), "
                    f"got shape {arr.shape}"
                )
            attrs[str(name)] = arr
        self.attributes = attrs
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != (n,):
                raise InputError(f"PointCloud.labels: expected shape ({n},), got shape {lab.shape}")
            if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
                if not (np.issubdtype(lab.dtype, np.floating) and np.all(lab == np.round(lab))):
                    raise InputError(f"PointCloud.labels: expected integer labels, got dtype {lab.dtype}")
            self.labels = np.ascontiguousarray(lab, dtype=np.int64)
        self.meta = dict(self.meta)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def n_points(self) -> int:
        return len(self)

    def subset(self, index: Any) -> "PointCloud":
        """A new cloud with the points selected by ``index`` (boolean mask, indices or slice)."""
        if isinstance(index, slice):
            sel = index
        else:
            sel = np.asarray(index)
            if sel.dtype == bool:
                if sel.shape != (len(self),):
                    raise InputError(
                        f"index: expected a boolean mask of shape ({len(self)},), got shape {sel.shape}"
                    )
            elif not np.issubdtype(sel.dtype, np.integer):
                raise InputError(f"index: expected a boolean mask or integer indices, got dtype {sel.dtype}")
        return PointCloud(
            xyz=self.xyz[sel],
            attributes={k: v[sel] for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels[sel],
            meta=dict(self.meta),
        )

    def copy(self) -> "PointCloud":
        """A deep copy of the arrays (meta is copied shallowly)."""
        return PointCloud(
            xyz=self.xyz.copy(),
            attributes={k: v.copy() for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels.copy(),
            meta=dict(self.meta),
        )

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}:{v.dtype}" for k, v in self.attributes.items())
        lab = "" if self.labels is None else ", labels"
        return f"PointCloud({len(self)} points, format={self.meta.get('format')!r}, attributes=[{fields}]{lab})"
