"""Scene preparation for the evaluation protocol: load a scene (file, PointCloud or
``synthetic:`` spec), map its labels, sample it and build the evaluation graph
(:mod:`overseg.protocol`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import labelmaps, ops, protocol
from ..errors import InputError
from ..validation import as_path, check_count, check_positive, check_threads, describe

__all__ = ["EvalScene", "prepare_scene"]


@dataclass
class EvalScene:
    """A sampled, labeled scene ready for evaluation."""

    name: str
    xyz: np.ndarray  # (M, 3) float64, recentred on `origin`
    labels: np.ndarray  # (M,) int64, -1 ignored
    edges: np.ndarray  # (E, 2) int64 directed kNN edges
    origin: np.ndarray  # (3,) float64
    n_raw_points: int
    colors: np.ndarray | None = None  # (M, 3) float64 (raw units)
    intensity: np.ndarray | None = None  # (M,) float64
    class_names: tuple[str, ...] = ()
    grid: float = protocol.DEFAULT_GRID
    k: int = protocol.DEFAULT_K

    @property
    def n_points(self) -> int:
        return int(len(self.xyz))

    def features(self) -> np.ndarray | None:
        cols = []
        if self.intensity is not None:
            cols.append(self.intensity.reshape(-1, 1))
        if self.colors is not None:
            cols.append(self.colors)
        return np.concatenate(cols, axis=1) if cols else None


#: what a scene argument of the evaluation may be
SCENE_KINDS = "a path, a 'synthetic:KIND[:N[:SEED]]' spec, a PointCloud or an EvalScene"


def check_scene(sc: Any, name: str = "sc") -> EvalScene:
    """``sc`` when it is an :class:`EvalScene` (of :func:`prepare_scene`); InputError otherwise."""
    if not isinstance(sc, EvalScene):
        raise InputError(
            f"{name}: expected an overseg.evaluate.EvalScene (from prepare_scene), "
            f"got {describe(sc)}"
        )
    return sc


def _load_cloud(spec: Any):
    """A PointCloud from a path, a 'synthetic:...' spec or a PointCloud."""
    if hasattr(spec, "xyz"):
        return spec, getattr(spec, "meta", {}).get("name", "cloud")
    s = os.fspath(as_path(spec, "scene", SCENE_KINDS))
    if s.startswith("synthetic:"):
        from .. import synthetic

        parts = s.split(":")
        kind = parts[1] if len(parts) > 1 and parts[1] else "urban"
        try:
            n = int(float(parts[2])) if len(parts) > 2 and parts[2] else 200_000
            seed = int(parts[3]) if len(parts) > 3 and parts[3] else 0
        except ValueError:
            raise InputError(
                f"scene: expected synthetic:KIND[:N_POINTS[:SEED]], got {s!r}"
            ) from None
        return synthetic.generate_scene(kind, n_points=n, seed=seed), s
    if not os.path.exists(s):
        raise InputError(f"scene: {s}: no such file")
    from .. import io

    return io.read(s), os.path.basename(s)


def _raw_labels(cloud: Any, label_field: str | None, name: str) -> np.ndarray:
    n = len(cloud.xyz)
    attrs = getattr(cloud, "attributes", {}) or {}
    if label_field in (None, "labels", "auto"):
        lab = getattr(cloud, "labels", None)
        if lab is not None:
            return np.asarray(lab)
        if label_field in ("labels",):
            raise InputError(f"label_field: scene {name} has no labels")
        if "classification" in attrs:
            return np.asarray(attrs["classification"])
        raise InputError(f"label_field: scene {name} has neither labels nor a classification field")
    if label_field not in attrs:
        if label_field == "classification" and getattr(cloud, "labels", None) is not None:
            return np.asarray(cloud.labels)
        raise InputError(
            f"label_field: scene {name} has no field {label_field!r} "
            f"(fields: {', '.join(sorted(attrs)) or 'none'})"
        )
    arr = np.asarray(attrs[label_field])
    if len(arr) != n:
        raise InputError(
            f"label_field: field {label_field!r} of {name} has {len(arr)} values for {n} points"
        )
    return arr


def prepare_scene(
    scene: Any,
    *,
    label_field: str | None = "classification",
    label_map: Any = "asprs-default",
    grid: float = protocol.DEFAULT_GRID,
    k: int = protocol.DEFAULT_K,
    name: str | None = None,
    threads: int = 0,
) -> EvalScene:
    """Load, sample, label and build the k-NN graph of one scene (see the module docstring).

    ``synthetic:...`` scenes and PointClouds that carry ``labels`` with ``label_field`` left
    at "classification" use their ``labels`` with the ``synthetic`` map when the
    label map is "asprs-default" and the cloud is synthetic. An :class:`EvalScene` is
    already prepared and is returned as it is.
    """
    if isinstance(scene, EvalScene):
        return scene
    threads = check_threads(threads)
    grid = check_positive(grid, "grid")
    k = check_count(k, "k")
    cloud, default_name = _load_cloud(scene)
    name = name or default_name
    is_synth = (getattr(cloud, "meta", {}) or {}).get("format") == "synthetic" or str(
        default_name
    ).startswith("synthetic:")
    lmap_spec = label_map
    field_name = label_field
    if (
        is_synth
        and getattr(cloud, "labels", None) is not None
        and label_map == "asprs-default"
        and label_field == "classification"
    ):
        lmap_spec, field_name = "synthetic", "labels"
    lmap = labelmaps.resolve(lmap_spec)
    raw = _raw_labels(cloud, field_name, name)
    lab_full = lmap.apply(raw)
    xyz = np.asarray(cloud.xyz, dtype=np.float64)
    if len(xyz) == 0:
        raise InputError(f"scene: {name} has no points")
    smp = protocol.sample(xyz, lab_full, grid=grid, k=k, threads=threads)
    g = smp.voxels
    local, lab, edges, origin = smp.xyz, smp.labels, smp.edges, smp.origin
    attrs = getattr(cloud, "attributes", {}) or {}
    colors = None
    if all(c in attrs for c in ("red", "green", "blue")):
        rgb = np.stack(
            [np.asarray(attrs[c], dtype=np.float64) for c in ("red", "green", "blue")], axis=1
        )
        colors = ops.voxel_mean(rgb, g, threads=threads)
    intensity = None
    if "intensity" in attrs:
        intensity = ops.voxel_mean(
            np.asarray(attrs["intensity"], dtype=np.float64), g, threads=threads
        )
    return EvalScene(
        name, local, lab, edges, origin, int(len(xyz)), colors, intensity, lmap.class_names, grid, k
    )
