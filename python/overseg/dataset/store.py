"""On-disk layout of a distillation dataset, and its torch Dataset.

::

    DIR/manifest.json            settings, teacher, counts, shards, samples, content hash
    DIR/shards/<scene>-0000.npz  up to ``shard_size`` samples of one scene (uncompressed npz)
    DIR/scenes/<scene>.json      per-scene done marker (written last: a scene is finished
                                 exactly when its marker exists); failed scenes get
                                 DIR/scenes/<scene>.failed.json with the error

Sample ``j`` of a shard is stored under the keys ``j/coord`` (n, 3) float32 coordinates
relative to the block origin, ``j/feat`` (n, C) float32, ``j/region`` (n,) int64 refined
region ids 0..K-1, ``j/label`` (n,) int64 ground truth (kept for validation metrics only,
-1 = unlabeled), ``j/origin`` (3,) float64 block origin in the scene frame, ``j/bev``
(H, W, 3) uint8 the teacher's image and ``j/mask2d`` (H, W) int32 the teacher's masks.
Its metadata (source file, block index, bounds, counts, hash) lives in the manifest.

The content hash is computed from the arrays (not the npz bytes, which hold timestamps),
so two builds of the same scenes with the same settings have the same hash whatever ran them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections import OrderedDict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path
from ..validation import as_path, check_mapping, check_nonnegative, check_records

__all__ = [
    "MANIFEST",
    "FORMAT",
    "sample_hash",
    "write_shard",
    "Manifest",
    "load_manifest",
    "write_manifest",
    "split_of",
    "DistillationDataset",
    "collate_blocks",
]

MANIFEST = "manifest.json"
FORMAT = "overseg-distillation"
VERSION = 1
ARRAY_KEYS = ("coord", "feat", "region", "label", "origin", "bev", "mask2d")


def _hash_array(h, key: str, arr: np.ndarray) -> None:
    a = np.ascontiguousarray(arr)
    h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())


def sample_hash(sample: Mapping[str, np.ndarray]) -> str:
    """sha256 of a sample's arrays (keys in :data:`ARRAY_KEYS` order, dtype, shape, bytes)."""
    h = hashlib.sha256()
    for key in ARRAY_KEYS:
        if key in sample:
            _hash_array(h, key, np.asarray(sample[key]))
    return h.hexdigest()


def _atomic_write_bytes(path: Path, write: Callable[[Any], None]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def atomic_write_json(path: Path, obj: Any) -> None:
    data = json.dumps(obj, indent=1, sort_keys=False).encode()
    _atomic_write_bytes(Path(path), lambda f: f.write(data))


def write_shard(path: Path, samples: Sequence[Mapping[str, np.ndarray]]) -> None:
    """Write samples (dicts of arrays with :data:`ARRAY_KEYS`) into one npz, atomically."""
    arrays = {}
    for j, s in enumerate(samples):
        for key in ARRAY_KEYS:
            if key in s:
                arrays[f"{j}/{key}"] = np.ascontiguousarray(s[key])
    _atomic_write_bytes(Path(path), lambda f: np.savez(f, **arrays))


def split_of(block_hash: str, val_fraction: float) -> str:
    """``"val"`` for a deterministic ``val_fraction`` share of blocks (by hash), else
    ``"train"``."""
    if not (isinstance(block_hash, str) and re.fullmatch("[0-9a-fA-F]{8,}", block_hash)):
        raise InputError(
            f"block_hash: expected a hex digest (block_hash()), got {block_hash!r:.40}"
        )
    val_fraction = check_nonnegative(val_fraction, "val_fraction")
    u = int(block_hash[:8], 16) / float(1 << 32)
    return "val" if u < val_fraction else "train"


class Manifest(dict):
    """The manifest (a dict) with helpers; :func:`load_manifest` / :func:`write_manifest`."""

    @property
    def samples(self) -> list[dict]:
        return self.get("samples", [])

    @property
    def scenes(self) -> list[dict]:
        return self.get("scenes", [])

    @property
    def failed(self) -> list[dict]:
        return [s for s in self.scenes if s.get("status") == "failed"]

    @property
    def content_hash(self) -> str:
        return self.get("content_hash", "")

    def to_json(self) -> str:
        return json.dumps(self, indent=1)

    @classmethod
    def from_json(cls, text: str) -> Manifest:
        obj = json.loads(text)
        if not isinstance(obj, dict) or obj.get("format") != FORMAT:
            raise InputError(
                f"manifest: expected a JSON object with format {FORMAT!r}, got {str(obj)[:80]!r}"
            )
        return cls(obj)


def load_manifest(directory: str | os.PathLike) -> Manifest:
    """Read DIR/manifest.json (InputError when the directory is not a dataset)."""
    path = Path(as_path(directory, "directory")) / MANIFEST
    if not path.is_file():
        raise InputError(
            f"dataset: no {MANIFEST} in {os.fspath(directory)!r}; "
            "is it a directory written by build_dataset?"
        )
    return Manifest.from_json(path.read_text())


def write_manifest(directory: str | os.PathLike, manifest: Mapping[str, Any]) -> None:
    manifest = check_mapping(manifest, "manifest", (), "a dict")
    atomic_write_json(Path(as_path(directory, "directory")) / MANIFEST, dict(manifest))


def content_hash(sample_hashes: Iterable[str]) -> str:
    h = hashlib.sha256()
    for s in sample_hashes:
        h.update(s.encode())
    return h.hexdigest()


class DistillationDataset:
    """Samples of a distillation dataset, read lazily (a small per-process cache of open shards).

    Parameters
    ----------
    directory : dataset directory written by :func:`overseg.dataset.build_dataset`.
    split : None (every sample), ``"train"`` or ``"val"`` (deterministic, by block hash).
    val_fraction : share of blocks in ``"val"``; default the manifest's setting.
    transform : optional callable applied to each sample dict (e.g. augmentation).
    as_numpy : return numpy arrays instead of torch tensors.
    images : also return ``bev`` (H, W, 3) uint8 and ``mask2d`` (H, W) int32.
    cache_shards : number of open shards kept per process.

    Each item is a dict: ``coord`` float32 (n, 3) local coordinates, ``feat`` float32 (n, C),
    ``region`` int64 (n,), ``label`` int64 (n,) (for validation metrics only), ``origin``
    float64 (3,), ``source`` str, ``scene`` str, ``block`` (ix, iy), ``index`` int.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        split: str | None = None,
        *,
        val_fraction: float | None = None,
        transform: Callable[[dict], dict] | None = None,
        as_numpy: bool = False,
        images: bool = False,
        cache_shards: int = 4,
    ) -> None:
        self.directory = Path(directory)
        self.manifest = load_manifest(self.directory)
        if split not in (None, "train", "val"):
            raise InputError(f"split: expected None, 'train' or 'val', got {split!r}")
        vf = (
            self.manifest.get("settings", {}).get("val_fraction", 0.1)
            if val_fraction is None
            else val_fraction
        )
        if not (0.0 <= float(vf) <= 1.0):
            raise InputError(f"val_fraction: expected a number in [0, 1], got {val_fraction!r}")
        self.val_fraction = float(vf)
        self.split = split
        samples = self.manifest.samples
        if split is not None:
            samples = [s for s in samples if split_of(s["block_hash"], self.val_fraction) == split]
        self.samples = samples
        self.feature_names = tuple(self.manifest.get("feature_names", ()))
        self.transform = transform
        self.as_numpy = bool(as_numpy)
        self.images = bool(images)
        self.cache_shards = max(1, int(cache_shards))
        self._cache: OrderedDict[str, Any] = OrderedDict()
        self._pid = os.getpid()

    def __len__(self) -> int:
        return len(self.samples)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state

    def _shard(self, name: str):
        if self._pid != os.getpid():  # forked DataLoader worker: never share open files
            self._cache = OrderedDict()
            self._pid = os.getpid()
        npz = self._cache.get(name)
        if npz is None:
            npz = np.load(self.directory / "shards" / name, allow_pickle=False)
            self._cache[name] = npz
            while len(self._cache) > self.cache_shards:
                _, old = self._cache.popitem(last=False)
                old.close()
        else:
            self._cache.move_to_end(name)
        return npz

    def read(self, index: int) -> dict:
        """Sample ``index`` as numpy arrays plus metadata (no transform)."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for a dataset of {len(self)} samples")
        meta = self.samples[index]
        npz = self._shard(meta["shard"])
        j = meta["key"]
        out = {k: npz[f"{j}/{k}"] for k in ("coord", "feat", "region", "label", "origin")}
        if self.images:
            out["bev"] = npz[f"{j}/bev"]
            out["mask2d"] = npz[f"{j}/mask2d"]
        out["source"] = meta["source"]
        out["scene"] = meta["scene"]
        out["block"] = tuple(meta["block"])
        out["index"] = int(index) % len(self)
        return out

    def __getitem__(self, index: int) -> dict:
        out = self.read(index)
        if not self.as_numpy:
            import torch

            for k in ("coord", "feat", "region", "label", "origin", "bev", "mask2d"):
                if k in out:
                    out[k] = torch.from_numpy(np.ascontiguousarray(out[k]))
        if self.transform is not None:
            out = self.transform(out)
        return out

    def close(self) -> None:
        for npz in self._cache.values():
            npz.close()
        self._cache.clear()


#: the arrays of a sample that :func:`collate_blocks` reads
SAMPLE_KEYS = ("coord", "feat", "region", "label", "origin")


def collate_blocks(batch: Sequence[Mapping[str, Any]]) -> dict:
    """Concatenate a list of samples into one batch of points (torch tensors).

    Returns ``coord`` (P, 3), ``feat`` (P, C), ``region`` (P,) per-block ids, ``region_global``
    (P,) ids unique over the batch, ``label`` (P,), ``batch`` (P,) block index of each point,
    ``offset`` (B,) cumulative point counts (end of each block, PTv3 convention),
    ``n_regions`` (B,), ``origin`` (B, 3) float64 and the lists ``source``, ``scene``, ``block``.
    """
    batch = check_records(batch, "batch", SAMPLE_KEYS, "a list of dataset samples")
    if len(batch) == 0:
        raise InputError("batch: expected at least one sample, got an empty list")
    import torch

    def t(x):
        return x if isinstance(x, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(x))

    coords = [t(s["coord"]) for s in batch]
    feats = [t(s["feat"]) for s in batch]
    regions = [t(s["region"]).long() for s in batch]
    labels = [t(s["label"]).long() for s in batch]
    counts = torch.tensor([len(c) for c in coords], dtype=torch.long)
    n_regions = torch.tensor([int(r.max()) + 1 if len(r) else 0 for r in regions], dtype=torch.long)
    region_base = torch.cumsum(n_regions, 0) - n_regions
    out = {
        "coord": torch.cat(coords, 0),
        "feat": torch.cat(feats, 0),
        "region": torch.cat(regions, 0),
        "region_global": torch.cat([r + b for r, b in zip(regions, region_base.tolist())], 0),
        "label": torch.cat(labels, 0),
        "batch": torch.repeat_interleave(torch.arange(len(batch)), counts),
        "offset": torch.cumsum(counts, 0),
        "n_regions": n_regions,
        "origin": torch.stack([t(s["origin"]).double() for s in batch], 0),
        "source": [s.get("source", "") for s in batch],
        "scene": [s.get("scene", "") for s in batch],
        "block": [tuple(s.get("block", ())) for s in batch],
    }
    return out
