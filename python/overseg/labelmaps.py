"""Label maps: raw per-point class codes -> contiguous evaluation classes.

A :class:`LabelMap` turns the raw class codes stored in a file (LAS ``classification``,
a dataset's label ids) into class ids ``0..C-1`` with ``-1`` for points that are ignored by
the metrics (unclassified, noise, classes a benchmark leaves out). Mapping is vectorised
through a lookup table, so it costs one gather per point.

Built-in maps (``get(name)``):

``asprs-default``
    ASPRS LAS classes grouped for superpoint evaluation: ground=2,
    vegetation=3,4,5 (merged), building=6, water=9, bridge=17, structure=64; everything
    else (0/1 never classified/unclassified, 7/18 noise, ...) is ignored.
``sensaturban``
    SensatUrban's 13 classes (ids 0..12), identity.
``toronto3d``
    Toronto-3D: raw 0 = unclassified (ignored), 1..8 -> 0..7.
``dales``
    DALES: raw 0 = unknown (ignored), 1..8 -> 0..7.
``s3dis``
    S3DIS's 13 classes (ids 0..12), identity.
``stpls3d``
    STPLS3D's semantic classes (ids 0..19), identity.
``synthetic``
    Identity over :data:`SYNTHETIC_CLASSES`, the classes of :mod:`overseg.synthetic`.
``identity``
    Every non-negative code is its own class (class names are the codes).

Custom maps: :func:`parse` accepts a JSON object (string or file path) of the form
``{"classes": {"ground": [2], "vegetation": [3, 4, 5]}}`` (class ids follow the order of
the keys) or ``{"mapping": {"2": 0, "3": 1}, "names": ["ground", "vegetation"]}``.
Codes not named are ignored.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .validation import as_array, describe

__all__ = ["LabelMap", "SYNTHETIC_CLASSES", "get", "parse", "resolve", "available"]


@dataclass(frozen=True)
class LabelMap:
    """A mapping from raw class codes to class ids ``0..C-1`` (``-1`` = ignored).

    Attributes
    ----------
    name : str
    mapping : dict[int, int]
        Raw code -> class id. Codes absent from the mapping map to -1.
    class_names : tuple[str, ...]
        Name of each class id.
    identity : bool
        When True every non-negative raw code maps to itself (``mapping`` is empty) and
        negative codes to -1.
    """

    name: str
    mapping: dict[int, int]
    class_names: tuple[str, ...]
    identity: bool = False
    _lut: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.class_names)
        for raw, cls in self.mapping.items():
            if not (0 <= int(cls) < n):
                raise InputError(
                    f"label map {self.name!r}: class id {cls} for raw code {raw} "
                    f"is outside 0..{n - 1}"
                )
            if int(raw) < 0:
                raise InputError(f"label map {self.name!r}: raw codes must be >= 0, got {raw}")
        if not self.identity:
            size = (max(self.mapping) + 1) if self.mapping else 1
            lut = np.full(size, -1, dtype=np.int64)
            for raw, cls in self.mapping.items():
                lut[int(raw)] = int(cls)
            object.__setattr__(self, "_lut", lut)

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    def apply(self, raw: Any) -> np.ndarray:
        """Map raw codes (any integer array or tensor) to int64 class ids, -1 = ignored."""
        arr = as_array(raw, "labels")
        if arr.size and not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool):
            floating = np.issubdtype(arr.dtype, np.floating)
            if floating and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
                arr = arr.astype(np.int64)
            else:
                raise InputError(f"labels: expected integer class codes, got {describe(arr)}")
        codes = np.asarray(arr, dtype=np.int64)
        if self.identity:
            out = codes.copy()
            out[out < 0] = -1
            if self.class_names:
                out[out >= len(self.class_names)] = -1
            return out
        lut = self._lut
        assert lut is not None
        valid = (codes >= 0) & (codes < len(lut))
        out = np.full(codes.shape, -1, dtype=np.int64)
        out[valid] = lut[codes[valid]]
        return out

    def class_name(self, cls: int) -> str:
        if 0 <= cls < len(self.class_names):
            return self.class_names[cls]
        return str(cls)

    def to_json(self) -> str:
        classes: dict[str, list] = {name: [] for name in self.class_names}
        for raw, cls in sorted(self.mapping.items()):
            classes[self.class_names[cls]].append(int(raw))
        return json.dumps({"name": self.name, "classes": classes})


def _from_groups(name: str, groups: Sequence[tuple[str, Sequence[int]]]) -> LabelMap:
    mapping: dict[int, int] = {}
    for cls, (_, codes) in enumerate(groups):
        for c in codes:
            if int(c) in mapping:
                raise InputError(f"label map {name!r}: raw code {c} is listed twice")
            mapping[int(c)] = cls
    return LabelMap(name, mapping, tuple(g[0] for g in groups))


def _enumerated(name: str, names: Sequence[str], start: int = 0) -> LabelMap:
    """Raw code ``start + i`` -> class ``i``."""
    return LabelMap(name, {start + i: i for i in range(len(names))}, tuple(names))


# ASPRS LAS 1.4 standard classes, grouped as the evaluation protocol uses them.
_ASPRS_DEFAULT = [
    ("ground", [2]),
    ("vegetation", [3, 4, 5]),
    ("building", [6]),
    ("water", [9]),
    ("bridge", [17]),
    ("structure", [64]),
]

# SensatUrban (Hu et al., CVPR 2021), ids 0..12.
_SENSATURBAN = [
    "ground", "vegetation", "building", "wall", "bridge", "parking", "rail",
    "traffic_road", "street_furniture", "car", "footpath", "bike", "water",
]

# Toronto-3D (Tan et al., 2020): 0 = unclassified, 1..8 classes.
_TORONTO3D = [
    "road", "road_marking", "natural", "building", "utility_line", "pole", "car", "fence",
]

# DALES (Varney et al., 2020): 0 = unknown, 1..8 classes.
_DALES = [
    "ground", "vegetation", "car", "truck", "power_line", "fence", "pole", "building",
]

# S3DIS (Armeni et al., 2016), 13 classes, ids 0..12 (clutter included as a class).
_S3DIS = [
    "ceiling", "floor", "wall", "beam", "column", "window", "door", "table", "chair",
    "sofa", "bookcase", "board", "clutter",
]

# STPLS3D real+synthetic semantic classes (Chen et al., 2022), ids 0..19.
_STPLS3D = [
    "ground", "building", "low_vegetation", "medium_vegetation", "high_vegetation", "vehicle",
    "truck", "aircraft", "military_vehicle", "bike", "motorcycle", "light_pole", "street_sign",
    "clutter", "fence", "road", "windows", "dirt", "grass", "stairs",
]


#: Classes of the procedural scenes of :mod:`overseg.synthetic` (label id = position); the one
#: home of that table (``overseg.synthetic.CLASS_NAMES`` is built from it).
SYNTHETIC_CLASSES: tuple[str, ...] = (
    "ground",
    "building",
    "vegetation",  # trees: crowns and trunks
    "low_vegetation",  # bushes
    "car",
    "pole",  # poles and street lights
    "floor",
    "wall",
    "ceiling",
    "furniture",
)


def _synthetic() -> LabelMap:
    return LabelMap("synthetic", {i: i for i in range(len(SYNTHETIC_CLASSES))}, SYNTHETIC_CLASSES)


_BUILTIN = {
    "asprs-default": lambda: _from_groups("asprs-default", _ASPRS_DEFAULT),
    "sensaturban": lambda: _enumerated("sensaturban", _SENSATURBAN, 0),
    "toronto3d": lambda: _enumerated("toronto3d", _TORONTO3D, 1),
    "dales": lambda: _enumerated("dales", _DALES, 1),
    "s3dis": lambda: _enumerated("s3dis", _S3DIS, 0),
    "stpls3d": lambda: _enumerated("stpls3d", _STPLS3D, 0),
    "synthetic": _synthetic,
    "identity": lambda: LabelMap("identity", {}, (), identity=True),
}


def available() -> tuple[str, ...]:
    """Names accepted by :func:`get`."""
    return tuple(_BUILTIN)


def get(name: str) -> LabelMap:
    """A built-in label map by name (see the module docstring)."""
    key = str(name).strip().lower().replace("_", "-")
    if key == "toronto-3d":
        key = "toronto3d"
    if key not in _BUILTIN:
        raise InputError(
            f"label_map: expected one of {', '.join(_BUILTIN)} or a JSON mapping, got {name!r}"
        )
    return _BUILTIN[key]()


def _from_obj(obj: Any, name: str) -> LabelMap:
    if not isinstance(obj, Mapping):
        raise InputError(f"label_map: expected a JSON object, got {type(obj).__name__}")
    name = str(obj.get("name", name))
    if "classes" in obj:
        classes = obj["classes"]
        if not isinstance(classes, Mapping):
            raise InputError("label_map: 'classes' must map class names to lists of raw codes")
        groups = []
        for cls_name, codes in classes.items():
            if isinstance(codes, (int, float)):
                codes = [codes]
            try:
                groups.append((str(cls_name), [int(c) for c in codes]))
            except (TypeError, ValueError):
                raise InputError(
                    f"label_map: codes of class {cls_name!r} must be integers, got {codes!r}"
                ) from None
        return _from_groups(name, groups)
    if "mapping" in obj:
        raw_map = obj["mapping"]
        if not isinstance(raw_map, Mapping):
            raise InputError("label_map: 'mapping' must be an object of raw code -> class id")
        try:
            mapping = {int(k): int(v) for k, v in raw_map.items() if int(v) >= 0}
        except (TypeError, ValueError):
            raise InputError("label_map: 'mapping' keys and values must be integers") from None
        n = (max(mapping.values()) + 1) if mapping else 0
        names = obj.get("names") or [str(i) for i in range(n)]
        if len(names) < n:
            raise InputError(
                f"label_map: 'names' lists {len(names)} classes but the mapping uses {n}"
            )
        return LabelMap(name, mapping, tuple(str(s) for s in names))
    raise InputError("label_map: JSON object needs a 'classes' or a 'mapping' key")


def parse(text_or_path: str) -> LabelMap:
    """A label map from a JSON string or a path to a JSON file (see the module docstring)."""
    s = str(text_or_path)
    if os.path.isfile(s):
        with open(s, encoding="utf-8") as fh:
            text = fh.read()
        name = os.path.splitext(os.path.basename(s))[0]
    else:
        text = s
        name = "custom"
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"label_map: {s[:60]!r} is neither a built-in name, a JSON file nor valid JSON ({exc})"
        ) from None
    return _from_obj(obj, name)


def resolve(spec: Any) -> LabelMap:
    """A LabelMap from a LabelMap, a built-in name, a JSON string/file or a dict."""
    if isinstance(spec, LabelMap):
        return spec
    if isinstance(spec, Mapping):
        return _from_obj(spec, "custom")
    if isinstance(spec, str):
        key = spec.strip().lower().replace("_", "-")
        if key in _BUILTIN or key == "toronto-3d":
            return get(key)
        return parse(spec)
    raise InputError(
        "label_map: expected a name, JSON string/file, dict or LabelMap, "
        f"got {type(spec).__name__}"
    )
