"""The :class:`PointCloud` container and the checks every format shares: paths,
superpoint ids, field names, labels, dtype fits and flat columns."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from .. import validation
from ..errors import InputError

PathLike = Union[str, "os.PathLike[str]"]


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
    las_xyz:
        Optional (N, 3) int32: a LAS file's stored integer X/Y/Z, kept only when its scale
        and offset are such that float64 ``xyz`` cannot give them back exactly (offsets
        like 1e16). The LAS writers copy them, instead of recomputing them from ``xyz``,
        when the header is kept and ``xyz`` still equals what they scale to.
    """

    xyz: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    labels: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    las_xyz: np.ndarray | None = field(default=None, repr=False, compare=False)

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
                    raise InputError(
                        f"PointCloud.labels: expected integer labels, got dtype {lab.dtype}"
                    )
            self.labels = np.ascontiguousarray(lab, dtype=np.int64)
        self.meta = dict(self.meta)
        if self.las_xyz is not None:
            raw = np.asarray(self.las_xyz)
            if raw.shape != (n, 3) or not np.issubdtype(raw.dtype, np.integer):
                raise InputError(
                    f"PointCloud.las_xyz: expected ({n}, 3) integers, got {raw.dtype} {raw.shape}"
                )
            self.las_xyz = np.ascontiguousarray(raw, dtype=np.int32)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def n_points(self) -> int:
        return len(self)

    def subset(self, index: Any) -> PointCloud:
        """A new cloud with the points selected by ``index`` (boolean mask, indices or slice)."""
        if isinstance(index, slice):
            sel = index
        else:
            sel = np.asarray(index)
            if sel.dtype == bool:
                if sel.shape != (len(self),):
                    raise InputError(
                        f"index: expected a boolean mask of shape ({len(self)},), "
                        f"got shape {sel.shape}"
                    )
            elif not np.issubdtype(sel.dtype, np.integer):
                raise InputError(
                    f"index: expected a boolean mask or integer indices, got dtype {sel.dtype}"
                )
        return PointCloud(
            xyz=self.xyz[sel],
            attributes={k: v[sel] for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels[sel],
            meta=dict(self.meta),
            las_xyz=None if self.las_xyz is None else self.las_xyz[sel],
        )

    def copy(self) -> PointCloud:
        """A deep copy of the arrays (meta is copied shallowly)."""
        return PointCloud(
            xyz=self.xyz.copy(),
            attributes={k: v.copy() for k, v in self.attributes.items()},
            labels=None if self.labels is None else self.labels.copy(),
            meta=dict(self.meta),
            las_xyz=None if self.las_xyz is None else self.las_xyz.copy(),
        )

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}:{v.dtype}" for k, v in self.attributes.items())
        lab = "" if self.labels is None else ", labels"
        return (
            f"PointCloud({len(self)} points, format={self.meta.get('format')!r}, "
            f"attributes=[{fields}]{lab})"
        )


def as_path(path: Any, name: str = "path") -> Path:
    """``path`` as a Path (:func:`overseg.validation.as_path`: a non-empty str or PathLike)."""
    return Path(validation.as_path(path, name, "a file path (str or os.PathLike)"))


#: the fields overseg writes: ``superpoint`` and the nested levels ``superpoint_N``
SUPERPOINT_FIELDS = re.compile(r"^superpoint(_\d+)?$")


def check_superpoints(superpoints: Any, n: int) -> np.ndarray | None:
    if superpoints is None:
        return None
    mod = type(superpoints).__module__
    sp = superpoints.detach().cpu().numpy() if mod.startswith("torch") else np.asarray(superpoints)
    if sp.ndim != 1 or sp.shape[0] != n:
        raise InputError(
            f"superpoints: expected one id per point, shape ({n},), got shape {sp.shape}"
        )
    if not (np.issubdtype(sp.dtype, np.integer) or sp.dtype == bool):
        if (
            np.issubdtype(sp.dtype, np.floating)
            and np.all(np.isfinite(sp))
            and np.all(sp == np.round(sp))
        ):
            pass
        else:
            raise InputError(f"superpoints: expected integer ids, got dtype {sp.dtype}")
    if n and (sp.min() < 0 or sp.max() > np.iinfo(np.uint32).max):
        raise InputError(
            f"superpoints: expected ids in [0, 2**32), got range [{int(sp.min())}, {int(sp.max())}]"
        )
    return sp.astype(np.uint32)


def check_field(fieldname: Any) -> str:
    if not isinstance(fieldname, str) or not re.fullmatch(
        r"[A-Za-z_][A-Za-z0-9_]{0,31}", fieldname
    ):
        raise InputError(
            f"field: expected an identifier of at most 32 characters, got {fieldname!r}"
        )
    if fieldname.lower() in ("x", "y", "z"):
        raise InputError(f"field: {fieldname!r} is a coordinate name")
    return fieldname


def with_labels(cloud: PointCloud) -> dict[str, np.ndarray]:
    """The attributes to write: the cloud's attributes, plus ``label`` when the labels are
    not already one of them."""
    attrs = dict(cloud.attributes)
    if cloud.labels is not None:
        src = cloud.meta.get("labels_field")
        if not (
            src in attrs and np.array_equal(np.asarray(attrs[src]).astype(np.int64), cloud.labels)
        ):
            name = "label" if "label" not in attrs else "semantic_label"
            lab = cloud.labels
            if lab.size == 0 or (
                lab.min() >= np.iinfo(np.int32).min and lab.max() <= np.iinfo(np.int32).max
            ):
                lab = lab.astype(np.int32)
            attrs[name] = lab
    return attrs


def find_name(names: Iterable[str], wanted: str, what: str) -> str | None:
    """The name among ``names`` that stands for ``wanted``: ``wanted`` itself when present,
    else the one name equal to it ignoring case, else None. Several names that differ from
    ``wanted`` only in case, and no exact one, are ambiguous: InputError (``what`` names
    the file or container)."""
    names = list(names)
    if wanted in names:
        return wanted
    hits = [n for n in names if n.lower() == wanted.lower()]
    if len(hits) > 1:
        raise InputError(
            f"{what}: ambiguous names for {wanted!r}: {', '.join(map(repr, hits))} differ "
            "only in case and none is exactly the name; rename all but one"
        )
    return hits[0] if hits else None


def apply_labels(cloud: PointCloud, labels: Any, p: Path) -> PointCloud:
    if labels is None:
        return cloud
    if not isinstance(labels, str):
        raise InputError(f"labels: expected None or a field name, got {labels!r}")
    key = find_name(cloud.attributes, labels, f"labels: {p}")
    if key is None:
        raise InputError(
            f"labels: {p} has no field {labels!r}; "
            f"fields: {', '.join(cloud.attributes) or 'none'}"
        )
    arr = np.asarray(cloud.attributes[key])
    if arr.ndim != 1:
        raise InputError(
            f"labels: field {key!r} of {p} is not one value per point (shape {arr.shape})"
        )
    if not np.issubdtype(arr.dtype, np.integer):
        if not (
            np.issubdtype(arr.dtype, np.floating)
            and np.all(np.isfinite(arr))
            and np.all(arr == np.round(arr))
        ):
            raise InputError(
                f"labels: field {key!r} of {p} is not integer-valued (dtype {arr.dtype})"
            )
    cloud.labels = arr.astype(np.int64)
    cloud.meta["labels_field"] = key
    return cloud


def fits_dtype(a: np.ndarray, dt: np.dtype) -> bool:
    if np.can_cast(a.dtype, dt, "safe"):
        return True
    if a.size == 0:
        return True
    if np.issubdtype(dt, np.integer):
        if np.issubdtype(a.dtype, np.floating):
            if not (np.all(np.isfinite(a)) and np.all(a == np.round(a))):
                return False
        elif not np.issubdtype(a.dtype, np.integer) and a.dtype != bool:
            return False
        info = np.iinfo(dt)
        return bool(a.min() >= info.min and a.max() <= info.max)
    return np.issubdtype(dt, np.floating) and (np.issubdtype(a.dtype, np.number) or a.dtype == bool)


def flat_columns(
    cloud: PointCloud, attrs: dict[str, np.ndarray]
) -> tuple[list[str], list[np.ndarray]]:
    names, cols = ["x", "y", "z"], [cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]]
    for k, v in attrs.items():
        a = np.asarray(v)
        if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
            raise InputError(
                f"cloud.attributes[{k!r}]: dtype {a.dtype} cannot be written as a column"
            )
        if a.ndim == 1:
            names.append(k)
            cols.append(a)
        else:
            a2 = a.reshape(len(a), -1)
            for j in range(a2.shape[1]):
                names.append(f"{k}_{j}")
                cols.append(a2[:, j])
    return names, cols
