"""Build a distillation dataset from scenes: the whole of paper section 3.1.

Per scene (one task each, serial or on Dask distributed):
scene -> per-scene features -> blocks -> BEV image per block -> teacher masks -> lift (Eq. 2)
-> split by GT label and 3D connectivity -> merge small regions -> samples in sharded npz
files -> done marker. The driver then writes the manifest from the markers, so a build that
is interrupted or has a failing scene can be resumed: finished scenes are skipped, failed ones
are retried, and one scene's failure never loses the others.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..executors import Scatter, TaskFailure, run_tasks
from ..validation import as_list, as_path, check_count, check_mapping, check_positive, describe
from .bev import choose_pixel_size, render_block
from .blocks import block_hash, make_blocks
from .features import DEFAULT_FEATURES, FEATURE_NAMES, point_features
from .refine import lift, refine_regions
from .store import (
    FORMAT,
    MANIFEST,
    VERSION,
    Manifest,
    atomic_write_json,
    content_hash,
    sample_hash,
    write_manifest,
    write_shard,
)
from .teachers import MaskGenerator, get_teacher

__all__ = ["build_dataset", "process_scene", "SceneSpec", "scene_specs", "load_scene_labels",
           "refined_blocks"]  # fmt: skip

log = logging.getLogger("overseg.dataset")

LAS_SUFFIXES = (".las", ".laz")


# ---------------------------------------------------------------- scenes


@dataclass
class SceneSpec:
    """One scene to process: a file path or an in-memory point cloud."""

    key: str
    source: str
    path: str | None = None
    cloud: Any = None


def _safe(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return (s or "scene")[:60]


def _cloud_digest(cloud: Any) -> str:
    h = hashlib.sha1()
    xyz = np.ascontiguousarray(np.asarray(cloud.xyz))
    h.update(f"{xyz.dtype.str}{xyz.shape}".encode())
    h.update(xyz.tobytes())
    lab = getattr(cloud, "labels", None)
    if lab is not None:
        h.update(np.ascontiguousarray(np.asarray(lab)).tobytes())
    return h.hexdigest()


def _is_cloud(obj: Any) -> bool:
    return hasattr(obj, "xyz") and hasattr(obj, "attributes")


def scene_specs(scenes: Any) -> list[SceneSpec]:
    """Normalise the ``scenes`` argument into a list of SceneSpec (paths checked to exist).

    Accepts a path, a PointCloud, ``(name, PointCloud)`` pairs, or a sequence of these.
    """
    if isinstance(scenes, (str, os.PathLike)) or _is_cloud(scenes):
        scenes = [scenes]
    if (
        isinstance(scenes, tuple)
        and len(scenes) == 2
        and isinstance(scenes[0], str)
        and _is_cloud(scenes[1])
    ):
        scenes = [scenes]
    specs: list[SceneSpec] = []
    seen: set[str] = set()
    for i, s in enumerate(as_list(scenes, "scenes", "paths or PointClouds")):
        if isinstance(s, (str, os.PathLike)):
            p = Path(s).expanduser()
            if not p.is_file():
                raise InputError(f"scenes[{i}]: file not found: {os.fspath(s)!r}")
            absp = os.path.abspath(p)
            key = f"{_safe(p.stem)}-{hashlib.sha1(absp.encode()).hexdigest()[:8]}"
            spec = SceneSpec(key=key, source=absp, path=absp)
        elif _is_cloud(s) or (isinstance(s, tuple) and len(s) == 2 and _is_cloud(s[1])):
            name, cloud = (s if isinstance(s, tuple) else (None, s))
            if name is None:
                meta = getattr(cloud, "meta", {}) or {}
                name = str(meta.get("name") or meta.get("kind") or f"cloud{i}")
            key = f"{_safe(str(name))}-{_cloud_digest(cloud)[:8]}"
            spec = SceneSpec(key=key, source=str(name), cloud=cloud)
        else:
            raise InputError(
                f"scenes[{i}]: expected a file path, a PointCloud or a (name, PointCloud) pair, "
                f"got {type(s).__name__}"
            )
        if spec.key in seen:
            log.warning("scene %s given twice; processed once", spec.source)
            continue
        seen.add(spec.key)
        specs.append(spec)
    if not specs:
        raise InputError("scenes: expected at least one scene, got none")
    return specs


def _label_map_spec(label_map: Any) -> Any:
    """JSON-able description of the label map setting (for the manifest and settings hash)."""
    if label_map is None or isinstance(label_map, str):
        return label_map
    if isinstance(label_map, Mapping):
        return {
            str(k): (v if not isinstance(v, (list, tuple)) else list(v))
            for k, v in label_map.items()
        }
    name = getattr(label_map, "name", None)
    mapping = getattr(label_map, "mapping", None)
    if name is not None and mapping is not None:
        return {
            "name": name,
            "mapping": {str(k): int(v) for k, v in mapping.items()},
            "names": list(label_map.class_names),
        }
    raise InputError(
        f"label_map: expected a name, a dict, a LabelMap or None, got {type(label_map).__name__}"
    )


def _apply_label_map(
    raw: np.ndarray, label_map: Any, *, from_las_classification: bool
) -> np.ndarray:
    from .. import labelmaps

    if isinstance(label_map, str) and label_map == "auto":
        label_map = "asprs-default" if from_las_classification else None
    if label_map is None:
        lab = np.asarray(raw)
        if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
            raise InputError(f"labels: expected integer class codes, got dtype {lab.dtype}")
        lab = lab.astype(np.int64)
        return np.where(lab < 0, -1, lab)
    if isinstance(label_map, Mapping) and "classes" not in label_map and "mapping" not in label_map:
        # plain {raw code: class id} dict
        try:
            mapping = {int(k): int(v) for k, v in label_map.items()}
        except (TypeError, ValueError):
            raise InputError(
                "label_map: a plain dict must map integer raw codes to integer class ids"
            ) from None
        label_map = {"mapping": {str(k): v for k, v in mapping.items()}}
    return np.asarray(labelmaps.resolve(label_map).apply(raw), dtype=np.int64)


def load_scene_labels(cloud: Any, labels: str | None, label_map: Any, source: str) -> np.ndarray:
    """Ground-truth labels of a scene (int64, -1 = ignored), or a clear InputError.

    ``labels`` names the attribute holding raw class codes (LAS ``classification``); when the
    cloud has no such attribute its ``labels`` array is used. With ``label_map="auto"`` a LAS
    file's ``classification`` goes through ``asprs-default`` and a non-LAS cloud that carries
    ``labels`` (synthetic scenes) keeps them as they are.
    """
    if not _is_cloud(cloud):
        raise InputError(f"cloud: expected an overseg.io.PointCloud, got {describe(cloud)}")
    n = len(cloud.xyz)
    attrs = getattr(cloud, "attributes", {}) or {}
    meta = getattr(cloud, "meta", {}) or {}
    raw = None
    from_las = False
    is_las = str(meta.get("format", "")).lower() in ("las", "laz")
    own = getattr(cloud, "labels", None)
    if isinstance(label_map, str) and label_map == "auto" and not is_las and own is not None:
        raw = np.asarray(own)  # generated scenes: their semantic labels as they are
    elif labels is not None and labels in attrs:
        raw = np.asarray(attrs[labels])
        from_las = labels == "classification" and is_las
    elif own is not None:
        raw = np.asarray(own)
    if raw is None:
        have = sorted(attrs)
        raise InputError(
            f"scene {source!r}: no labels (no attribute {labels!r} and no cloud.labels; "
            f"attributes: {have}); "
            "dataset construction needs ground-truth labels to refine the teacher's regions"
        )
    if raw.ndim != 1 or len(raw) != n:
        raise InputError(
            f"scene {source!r}: labels: expected one label per point ({n}), "
            f"got shape {tuple(raw.shape)}"
        )
    return _apply_label_map(raw, label_map, from_las_classification=from_las)


def _check_las_header(path: str, labels: str | None) -> None:
    """Cheap up-front check that a LAS/LAZ file has the labels field (header only)."""
    if labels is None or not path.lower().endswith(LAS_SUFFIXES):
        return
    import laspy

    try:
        with laspy.open(path) as f:
            dims = set(f.header.point_format.dimension_names)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"scene {path!r}: cannot read the LAS header ({exc})") from None
    if labels not in dims:
        raise InputError(
            f"scene {path!r}: no labels: field {labels!r} not in the file "
            f"(fields: {sorted(dims)}); "
            "dataset construction needs ground-truth labels"
        )


# ---------------------------------------------------------------- settings


def _settings(**kw: Any) -> dict:
    return dict(kw)


def settings_hash(settings: Mapping[str, Any]) -> str:
    keep = {k: v for k, v in settings.items() if k not in ("threads",)}
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _shash(settings: Mapping[str, Any]) -> str:
    return settings.get("settings_hash") or settings_hash(settings)


# ---------------------------------------------------------------- one scene

_TEACHER_CACHE: dict[str, MaskGenerator] = {}


def _worker_teacher(teacher: MaskGenerator) -> MaskGenerator:
    """Reuse one built teacher per process (a SAM model is loaded once per worker)."""
    key = json.dumps(teacher.config(), sort_keys=True, default=str) + type(teacher).__qualname__
    cached = _TEACHER_CACHE.get(key)
    if cached is None:
        _TEACHER_CACHE.clear()
        _TEACHER_CACHE[key] = teacher
        cached = teacher
    return cached


def _load(spec: SceneSpec, settings: Mapping[str, Any]):
    if spec.cloud is not None:
        return spec.cloud
    from .. import io

    return io.read(spec.path)


def _block_samples(spec, cloud, settings, teacher):
    """Yield (sample arrays, sample metadata) for every kept block of a scene."""
    return ((arrays, meta) for _, arrays, meta in refined_blocks(spec, cloud, settings, teacher))


def refined_blocks(
    spec: SceneSpec, cloud: Any, settings: Mapping[str, Any], teacher: MaskGenerator
):
    """Yield (block, sample arrays, sample metadata) for every kept block of a scene."""
    threads = int(settings.get("threads", 0))
    xyz = np.ascontiguousarray(np.asarray(cloud.xyz, dtype=np.float64))
    labels = load_scene_labels(cloud, settings["labels"], settings["label_map"], spec.source)
    attrs = getattr(cloud, "attributes", {}) or {}
    feats = point_features(xyz, attrs, settings["features"], ground_cell=settings["ground_cell"])
    # BEV attributes: intensity and colour when the scene has them
    bev_names = (("intensity",) if "intensity" in attrs else ()) + (
        ("r", "g", "b") if _has_colour(attrs) else ()
    )
    bev_cols = point_features(xyz, attrs, bev_names) if bev_names else None
    bev_attr_names = tuple({"r": "red", "g": "green", "b": "blue"}.get(n, n) for n in bev_names)
    blocks = make_blocks(
        xyz, settings["block_size"], settings["overlap"], settings["min_points"],
        settings.get("min_coverage", 0.0),
    )
    for b in blocks:
        ids = b.point_ids
        pts = xyz[ids]
        origin = np.array([b.bounds[0], b.bounds[1], float(pts[:, 2].min())], dtype=np.float64)
        local = (pts - origin).astype(np.float32)
        size = settings["block_size"]
        bounds = (0.0, 0.0, float(size), float(size))
        ps = settings["pixel_size"] or choose_pixel_size(
            local[:, :2],
            pixel_range=tuple(settings["pixel_range"]),
            points_per_pixel=settings["points_per_pixel"],
        )
        img = render_block(
            local,
            bounds=bounds,
            pixel_size=ps,
            attrs=None if bev_cols is None else bev_cols[ids],
            attr_names=bev_attr_names or None,
            mode=settings["bev_mode"],
            fill_radius=settings["fill_radius"],
            max_hole_area=settings["max_hole_area"],
            threads=threads,
        )
        masks = np.asarray(teacher.generate(img.image), dtype=np.int32)
        if masks.shape != img.shape:
            raise RuntimeError(
                f"teacher returned a label image of shape {masks.shape}, expected {img.shape}"
            )
        lifted = lift(masks, img.pixel_index, threads=threads)
        ref = refine_regions(
            local,
            lifted,
            labels[ids],
            k=settings["knn"],
            max_radius=settings["max_radius"],
            min_region=settings["min_region"],
            merge_radius=settings["merge_radius"],
            group_radius=settings.get("group_radius", 0.0),
            unlabeled=settings["unlabeled"],
            spacing_factor=settings.get("spacing_factor", 0.0),
            drop_small=settings.get("drop_small", False),
            threads=threads,
        )
        arrays = {
            "coord": local,
            "feat": np.ascontiguousarray(feats[ids], dtype=np.float32),
            "region": ref.region,
            "label": np.ascontiguousarray(labels[ids], dtype=np.int64),
            "origin": origin,
            "bev": img.image,
            "mask2d": masks,
        }
        n_masks = int(masks.max()) + 1 if masks.size and masks.max() >= 0 else 0
        meta = {
            "scene": spec.key,
            "source": spec.source,
            "block": [int(b.index[0]), int(b.index[1])],
            "block_hash": block_hash(spec.key, b.index),
            "bounds": [float(v) for v in b.bounds],
            "origin": [float(v) for v in origin],
            "pixel_size": float(ps),
            "image_shape": [int(img.shape[0]), int(img.shape[1])],
            "n_points": int(len(ids)),
            "n_masks": n_masks,
            "n_lifted_unmasked": int((lifted < 0).sum()),
            "n_split": int(ref.n_split),
            "n_regions": int(ref.n_regions),
            "n_small_points": int(ref.n_small_points),
            "graph_radius": float(ref.radius),
            "hash": sample_hash(arrays),
        }
        yield b, arrays, meta


def _has_colour(attrs: Mapping[str, Any]) -> bool:
    return all(k in attrs for k in ("red", "green", "blue")) or all(
        k in attrs for k in ("r", "g", "b")
    )


def _marker(out: Path, key: str, failed: bool = False) -> Path:
    return out / "scenes" / (f"{key}.failed.json" if failed else f"{key}.json")


def process_scene(
    spec: SceneSpec, out_dir: str, settings: Mapping[str, Any], teacher: MaskGenerator
) -> dict:
    """Run the whole pipeline on one scene and write its shards and done marker.

    Never raises for a problem of the scene itself: the error is written to
    ``scenes/<key>.failed.json`` and returned as a record with ``status="failed"``.
    """
    if not isinstance(spec, SceneSpec):
        raise InputError(f"spec: expected a SceneSpec (scene_specs()), got {describe(spec)}")
    out = Path(as_path(out_dir, "out_dir"))
    check_mapping(settings, "settings", ("shard_size",), "the settings dict of build_dataset")
    if not hasattr(teacher, "generate"):
        raise InputError(f"teacher: expected a MaskGenerator, got {describe(teacher)}")
    t0 = time.perf_counter()
    shards: list[dict] = []
    samples: list[dict] = []
    shard_size = int(settings["shard_size"])
    pending: list[tuple[dict, dict]] = []
    n_points = 0

    def flush():
        if not pending:
            return
        name = f"{spec.key}-{len(shards):04d}.npz"
        write_shard(out / "shards" / name, [a for a, _ in pending])
        for j, (_, m) in enumerate(pending):
            samples.append(dict(m, shard=name, key=j))
        shards.append({"file": name, "scene": spec.key, "n_samples": len(pending),
                       "hash": content_hash(m["hash"] for _, m in pending)})
        pending.clear()

    try:
        # from an earlier, unfinished run
        for stale in (out / "shards").glob(f"{spec.key}-[0-9][0-9][0-9][0-9].npz"):
            stale.unlink()
        teacher = _worker_teacher(teacher)
        cloud = _load(spec, settings)
        n_points = int(len(cloud.xyz))
        for arrays, meta in _block_samples(spec, cloud, settings, teacher):
            pending.append((arrays, meta))
            if len(pending) >= shard_size:
                flush()
        flush()
    except Exception as exc:  # noqa: BLE001 - recorded, the other scenes go on
        for s in shards:
            try:
                (out / "shards" / s["file"]).unlink()
            except FileNotFoundError:
                pass
        record = {
            "key": spec.key,
            "source": spec.source,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "settings_hash": _shash(settings),
            "seconds": round(time.perf_counter() - t0, 3),
        }
        atomic_write_json(_marker(out, spec.key, failed=True), record)
        return record
    record = {
        "key": spec.key,
        "source": spec.source,
        "status": "done",
        "settings_hash": _shash(settings),
        "n_points": n_points,
        "n_samples": len(samples),
        "n_points_in_samples": int(sum(s["n_points"] for s in samples)),
        "n_regions": int(sum(s["n_regions"] for s in samples)),
        "n_small_points": int(sum(s.get("n_small_points", 0) for s in samples)),
        "seconds": round(time.perf_counter() - t0, 3),
        "shards": shards,
        "samples": samples,
    }
    failed = _marker(out, spec.key, failed=True)
    if failed.exists():
        failed.unlink()
    atomic_write_json(_marker(out, spec.key), record)
    return record


# ---------------------------------------------------------------- driver


def _finished(out: Path, spec: SceneSpec, shash: str) -> dict | None:
    path = _marker(out, spec.key)
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if rec.get("settings_hash") != shash or rec.get("status") != "done":
        return None
    if not all((out / "shards" / s["file"]).is_file() for s in rec.get("shards", [])):
        return None
    return rec


def _assemble(
    out: Path,
    settings: dict,
    teacher_cfg: dict,
    specs: Sequence[SceneSpec],
    records: Mapping[str, dict],
) -> Manifest:
    shash = settings_hash(settings)
    scenes = []
    shards = []
    samples = []
    ordered = [records[s.key] for s in specs if s.key in records]
    # scenes finished by earlier calls into the same directory (same settings) are kept
    given = {s.key for s in specs}
    for path in sorted((out / "scenes").glob("*.json")):
        if path.name.endswith(".failed.json") or path.stem in given:
            continue
        try:
            rec = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if rec.get("settings_hash") == shash and rec.get("status") == "done":
            ordered.append(rec)
    for rec in ordered:
        scenes.append({k: v for k, v in rec.items() if k not in ("shards", "samples", "traceback")})
        if rec.get("status") == "done":
            shards.extend(rec["shards"])
            samples.extend(rec["samples"])
    done = [s for s in scenes if s["status"] == "done"]
    man = Manifest(
        {
            "format": FORMAT,
            "version": VERSION,
            "settings": settings,
            "settings_hash": shash,
            "teacher": teacher_cfg,
            "feature_names": list(settings["features"]),
            "label_map": settings["label_map"],
            "counts": {
                "scenes": len(done),
                "scenes_failed": len(scenes) - len(done),
                "samples": len(samples),
                "points": int(sum(s["n_points"] for s in samples)),
                "regions": int(sum(s["n_regions"] for s in samples)),
                "masks": int(sum(s["n_masks"] for s in samples)),
            },
            "scenes": scenes,
            "shards": shards,
            "samples": samples,
            "content_hash": content_hash(s["hash"] for s in samples),
        }
    )
    write_manifest(out, man)
    return man


def _clear(out: Path) -> None:
    for sub in ("shards", "scenes"):
        d = out / sub
        if d.is_dir():
            shutil.rmtree(d)
    m = out / MANIFEST
    if m.exists():
        m.unlink()


def build_dataset(
    scenes: Any,
    out_dir: str | os.PathLike,
    *,
    teacher: str | MaskGenerator = "classical",
    teacher_options: Mapping[str, Any] | None = None,
    block_size: float = 50.0,
    overlap: float = 0.0,
    pixel_size: float | None = None,
    pixel_range: tuple[float, float] = (0.1, 0.25),
    points_per_pixel: float = 2.0,
    bev_mode: str = "hillshade",
    fill_radius: float | str = "auto",
    max_hole_area: int = 64,
    min_points: int = 1000,
    min_coverage: float = 0.1,
    min_region: int = 20,
    merge_radius: float = 2.0,
    group_radius: float | None = None,
    knn: int = 10,
    max_radius: float = 1.0,
    unlabeled: str = "propagate",
    spacing_factor: float = 3.0,
    drop_small: bool = True,
    labels: str | None = "classification",
    label_map: Any = "auto",
    features: Sequence[str] = DEFAULT_FEATURES,
    ground_cell: float = 10.0,
    val_fraction: float = 0.1,
    shard_size: int = 32,
    workers: int = 1,
    scheduler: str | None = None,
    threads: int = 0,
    resume: bool = True,
    progress: bool = True,
) -> Manifest:
    """Turn labelled scenes into a distillation dataset in ``out_dir``.

    Parameters
    ----------
    scenes : file paths (LAS/LAZ/PLY/NPZ... read with :func:`overseg.io.read`), PointCloud
        objects, ``(name, PointCloud)`` pairs, or a list of these.
    out_dir : dataset directory (created).
    teacher : ``"classical"`` (offline default), ``"sam"`` or a :class:`MaskGenerator`.
    teacher_options : keyword arguments of the named teacher (``checkpoint``, ``model_type``,
        ``points_per_side``... for SAM; ``segment_area``... for classical).
    block_size, overlap : square block side and overlap (m).
    pixel_size : BEV pixel (m); None = from density within ``pixel_range`` aiming at
        ``points_per_pixel`` points per occupied pixel.
    bev_mode : teacher image: ``"hillshade"`` (shaded top surface, height, intensity),
        ``"color"`` (the points' RGB) or ``"auto"`` (colour when the scene has it).
    fill_radius : BEV gaps within this many pixels of a point are filled (``"auto"``: from
        the density, 1-4 px), so sparse or scan-line patterned scans give solid images.
    max_hole_area : enclosed empty BEV holes up to this many pixels are filled too.
    min_points : blocks with fewer points are dropped.
    min_coverage : blocks whose points cover less than this share of the footprint (1 m
        cells) are dropped: slivers at the edge of a scene or tile.
    min_region : refined regions with fewer points are merged into a same-label neighbour.
    merge_radius : small regions without a same-label graph neighbour join the nearest large
        same-label region within this distance (m); 0 = off.
    group_radius : small same-label regions still left within this distance of each other
        are grouped into one (None = 1.5 x the spacing-raised ``merge_radius``; 0 = off).
    knn, max_radius : 3D graph (k nearest neighbours within max_radius m) for refinement.
    unlabeled : ``"propagate"``: unlabeled points follow their labelled neighbours and do not
        cut regions; ``"class"``: they are a class of their own.
    spacing_factor : the refinement graph radius is at least this many median point
        spacings (sparse scans keep a connected graph); 0 = ``max_radius`` as given.
    drop_small : regions still below ``min_region`` after merging get region -1 (left out of
        the loss) instead of staying as fragments.
    labels : attribute holding the raw class codes (LAS ``classification``); scenes without it
        use ``cloud.labels``; scenes with neither are rejected.
    label_map : ``"auto"`` (``asprs-default`` for LAS classification; a non-LAS cloud's own
        ``labels`` when it has them, e.g. synthetic scenes; identity otherwise), a
        name of :mod:`overseg.labelmaps`, a JSON string/file, a dict ``{raw: class}``, or None
        (labels as they are).
    features : per-point features stored with each sample (see :mod:`overseg.dataset.features`).
    val_fraction : share of blocks that ``DistillationDataset(split="val")`` returns.
    shard_size : samples per npz shard.
    workers : > 1 runs scenes on a Dask LocalCluster with this many worker processes.
    scheduler : address of a running Dask scheduler (``tcp://host:8786``) to run on instead.
    threads : kernel threads per task (0 = all cores, divided among local workers).
    resume : skip scenes already finished in ``out_dir`` with the same settings; False
        rebuilds from scratch.
    progress : tqdm progress bar (quiet when not a terminal).

    Returns
    -------
    Manifest
        Also written to ``out_dir/manifest.json``. Failed scenes are listed with their error
        (``manifest.failed``) and logged; they do not stop the others.
    """
    specs = scene_specs(scenes)
    features = tuple(features)
    bad = [f for f in features if f not in FEATURE_NAMES]
    if bad:
        raise InputError(f"features: expected names from {FEATURE_NAMES}, got unknown {bad}")
    workers = check_count(workers, "workers")
    if not (0.0 <= float(val_fraction) <= 1.0):
        raise InputError(f"val_fraction: expected a number in [0, 1], got {val_fraction!r}")
    if pixel_size is not None:
        pixel_size = check_positive(pixel_size, "pixel_size")
    if unlabeled not in ("propagate", "class"):
        raise InputError(f"unlabeled: expected 'propagate' or 'class', got {unlabeled!r}")
    if bev_mode not in ("hillshade", "color", "auto"):
        raise InputError(f"bev_mode: expected 'hillshade', 'color' or 'auto', got {bev_mode!r}")
    shard_size = check_count(shard_size, "shard_size")
    if isinstance(label_map, str) and label_map not in ("auto",):
        from .. import labelmaps

        labelmaps.resolve(label_map)  # unknown names / bad JSON fail now, not in every task
    tch = get_teacher(teacher, **dict(teacher_options or {}))
    teacher_cfg = tch.config()

    # cheap checks before any work: labels present and of the right length
    for spec in specs:
        if spec.cloud is not None:
            load_scene_labels(spec.cloud, labels, label_map, spec.source)
        else:
            _check_las_header(spec.path, labels)

    use_dask = scheduler is not None or workers > 1
    n_local = workers if scheduler is None else 1
    if threads == 0 and use_dask and scheduler is None:
        threads = max(1, (os.cpu_count() or 1) // n_local)
    settings = _settings(
        version=VERSION,
        block_size=float(block_size),
        overlap=float(overlap),
        pixel_size=None if pixel_size is None else float(pixel_size),
        pixel_range=[float(pixel_range[0]), float(pixel_range[1])],
        points_per_pixel=float(points_per_pixel),
        bev_mode=str(bev_mode),
        fill_radius=fill_radius if isinstance(fill_radius, str) else float(fill_radius),
        max_hole_area=int(max_hole_area),
        min_points=int(min_points),
        min_coverage=float(min_coverage),
        min_region=int(min_region),
        merge_radius=float(merge_radius),
        group_radius=None if group_radius is None else float(group_radius),
        knn=int(knn),
        max_radius=float(max_radius),
        unlabeled=str(unlabeled),
        spacing_factor=float(spacing_factor),
        drop_small=bool(drop_small),
        labels=labels,
        label_map=_label_map_spec(label_map),
        features=list(features),
        ground_cell=float(ground_cell),
        val_fraction=float(val_fraction),
        shard_size=int(shard_size),
        teacher=teacher_cfg,
        threads=int(threads),
    )
    shash = settings_hash(settings)
    out = Path(out_dir)
    if not resume:
        _clear(out)
    elif (out / MANIFEST).is_file():
        try:
            old = json.loads((out / MANIFEST).read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("format") == FORMAT and old.get("settings_hash") not in (None, shash):
            prev = old.get("settings", {})
            diff = sorted(
                k
                for k in set(prev) | set(settings)
                if k != "threads" and prev.get(k) != settings.get(k)
            )
            raise InputError(
                f"out_dir: {os.fspath(out)!r} holds a dataset built with other settings "
                f"(differ: {diff}); "
                "use another directory or resume=False to rebuild"
            )
    (out / "shards").mkdir(parents=True, exist_ok=True)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    # the label map and teacher are recorded as given; each task resolves them itself
    task_settings = dict(settings, label_map=label_map, settings_hash=shash)

    records: dict[str, dict] = {}
    todo: list[SceneSpec] = []
    for spec in specs:
        rec = _finished(out, spec, shash) if resume else None
        if rec is not None:
            records[spec.key] = rec
            log.info("skipping finished scene %s", spec.source)
        else:
            todo.append(spec)

    bar = _progress(len(specs), progress, initial=len(specs) - len(todo))

    def done(rec: dict) -> None:
        records[rec["key"]] = rec
        if rec["status"] == "failed":
            log.error("scene %s failed: %s", rec["source"], rec["error"])
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(
                f"{os.path.basename(rec['source'])}: {rec.get('n_samples', 'failed')} blocks"
            )
        _assemble(out, settings, teacher_cfg, specs, records)

    def failed(spec: SceneSpec, exc: BaseException) -> dict:
        rec = {
            "key": spec.key,
            "source": spec.source,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "settings_hash": _shash(task_settings),
        }
        atomic_write_json(_marker(out, spec.key, failed=True), rec)
        return rec

    def finished(i: int, value: Any) -> None:
        done(failed(todo[i], value.error) if isinstance(value, TaskFailure) else value)

    try:
        if todo:
            # in-memory clouds go to a Dask cluster as data, not inside the task graph
            tasks = [(Scatter(spec) if spec.cloud is not None else spec, os.fspath(out),
                      task_settings, tch) for spec in todo]
            run_tasks(
                process_scene,
                tasks,
                scheduler=(scheduler or "dask") if use_dask else "serial",
                workers=workers,
                retries=0 if not use_dask else None,
                errors="return" if use_dask else "raise",
                on_done=finished,
            )
    finally:
        if bar is not None:
            bar.close()
    man = _assemble(out, settings, teacher_cfg, specs, records)
    if man.failed:
        log.error("%d of %d scenes failed: %s", len(man.failed), len(specs),
                  ", ".join(s["source"] for s in man.failed))
    return man


def _progress(total: int, enabled: bool, initial: int = 0):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="scene", desc="build-dataset", disable=None)
