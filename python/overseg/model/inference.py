"""Checkpoints and memory-bounded inference.

- :func:`save_checkpoint` / :func:`load_model`: a checkpoint is a ``torch.save`` dict with
  ``format="overseg-model"``, the model ``config`` (backbone, preset, architecture, input
  channels, feature recipe, voxel size) and its ``state_dict``; training checkpoints add
  optimizer/scheduler state under other keys and load the same way. Checkpoints hold plain
  data only (tensors, str, int, float, bool, None, lists, tuples, dicts) and are read with
  ``torch.load(weights_only=True)``: a file that pickles anything else is refused.
  ``load_model("default")`` loads the weights bundled in ``overseg/weights/``.
- :func:`embed`: embeddings of an arbitrarily large cloud. The cloud is recentred on a
  float64 origin aligned to the coarsest grid of the encoder, cut into the square xy tiles
  of :func:`overseg.spatial.plan_tiles` (``tile`` metres on multiples of ``tile``, split
  further into quadrants until a tile holds at most ``max_points`` points), each tile is
  run with a ``halo`` of context around it, and every point takes the embedding computed in
  the tile whose *core* contains it. All tiles share one voxel grid,
  so pooling parents and kernel maps agree across tiles; the halo absorbs the receptive
  field near a tile border. Patch attention cuts the tile's voxels, sorted along a curve,
  into runs of ``patch_size``, so any change of a tile's voxel set moves patch borders
  throughout the tile: tiled embeddings differ slightly from an untiled pass wherever
  patches move.
"""

from __future__ import annotations

import collections
import contextlib
import os
import pickle
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np
import torch

from .. import spatial
from ..errors import InputError
from ..io.atomic import atomic_path
from ..validation import (
    as_float_matrix,
    as_points,
    check_nonnegative,
    check_positive,
    check_threads,
    describe,
)
from .core import OversegModel
from .hybrid import HybridEncoder
from .structure import GROUND_WINDOW

__all__ = [
    "DEFAULT_WEIGHTS",
    "weights_path",
    "save_checkpoint",
    "load_checkpoint",
    "load_model",
    "embed",
]

#: File name of the bundled default model inside ``overseg/weights/``.
DEFAULT_WEIGHTS = "overseg_hybrid.pt"
#: Default tile edge of :func:`embed`, metres. The encoder sees no further than its
#: receptive field and 128-voxel attention patches whatever the tile, so the tile only
#: trades memory for halo overhead ((tile + 2 halo)^2 / tile^2: 2.3x at 50 m, 1.4x at 150 m).
DEFAULT_TILE = 150.0
_FORMAT = "overseg-model"


def weights_path(name: str = DEFAULT_WEIGHTS) -> Path:
    """Path of a bundled weights file (it may not exist)."""
    return Path(__file__).resolve().parents[1] / "weights" / name


def save_checkpoint(path: Union[str, os.PathLike], model: OversegModel, **extra: Any) -> Path:
    """Write ``model`` (config + weights) and any ``extra`` entries to ``path`` atomically."""
    if isinstance(model, torch.nn.parallel.DistributedDataParallel):
        model = model.module  # type: ignore[assignment]
    if not isinstance(model, (OversegModel, HybridEncoder)):
        raise InputError(
            f"model: expected an OversegModel or HybridEncoder, got {type(model).__name__}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {"format": _FORMAT, "version": 1, "config": model.config, "state_dict": state}
    payload.update(extra)
    _check_plain(payload, "checkpoint")
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


_SCALARS = (str, int, float, bool, type(None))
_TORCH_PLAIN = (torch.Tensor, torch.Size, torch.dtype, torch.device)


def _check_plain(value: Any, where: str) -> None:
    """Raise InputError unless ``value`` is data that ``torch.load(weights_only=True)`` reads
    (exact types: a numpy scalar is a float subclass but is refused on loading)."""
    if type(value) in _SCALARS or isinstance(value, _TORCH_PLAIN):
        return
    if type(value) in (dict, collections.OrderedDict):
        for k, v in value.items():
            if type(k) not in (str, int):
                raise InputError(f"{where}: keys must be str or int, got {type(k).__name__}")
            _check_plain(v, f"{where}[{k!r}]")
    elif type(value) in (list, tuple):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
    else:
        raise InputError(
            f"{where}: {type(value).__name__} cannot be stored in a checkpoint "
            "(plain data only: tensors, str, int, float, bool, None, lists, tuples, dicts)"
        )


def load_checkpoint(path: Union[str, os.PathLike], map_location: str = "cpu") -> Dict[str, Any]:
    """Read a checkpoint dict (raises FileNotFoundError / InputError)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model checkpoint not found: {path}")
    try:
        # weights_only: unpickling is restricted to tensors and plain containers, so a file
        # cannot run code while it loads
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001
        refused = re.search(r"Unsupported (?:global|class):?\s*(?:GLOBAL\s+)?([\w.]+)", str(exc))
        if isinstance(exc, pickle.UnpicklingError) and refused:
            raise InputError(
                f"model: {path} was refused: it pickles {refused.group(1)!r}, "
                "not plain data (tensors, str, "
                "int, float, bool, None, lists, tuples, dicts), which could run code when loaded; "
                "save checkpoints with overseg.model.save_checkpoint"
            ) from None
        raise InputError(f"model: {path} is not a readable torch checkpoint ({exc})") from None
    if (
        not isinstance(ck, dict)
        or ck.get("format") != _FORMAT
        or "config" not in ck
        or "state_dict" not in ck
    ):
        raise InputError(
            f"model: {path} is not an overseg model checkpoint (missing format/config/state_dict)"
        )
    return ck


def load_model(
    spec: Union[str, os.PathLike, torch.nn.Module] = "default", *, device: str = "cpu"
) -> OversegModel:
    """Model for :func:`embed` from ``"default"`` (bundled weights), a checkpoint path or a
    model object. The model is returned in eval mode.

    Raises FileNotFoundError when the bundled weights or the given file do not exist.
    """
    if isinstance(spec, torch.nn.parallel.DistributedDataParallel):
        spec = spec.module
    if isinstance(spec, (OversegModel, HybridEncoder)):
        return spec.eval()
    if isinstance(spec, torch.nn.Module):
        raise InputError(
            "model: expected 'default', a checkpoint path or an overseg OversegModel, "
            f"got {type(spec).__name__}"
        )
    if isinstance(spec, str) and spec == "default":
        path = weights_path()
        if not path.is_file():
            raise FileNotFoundError(f"bundled model weights not found: {path}")
    elif isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
    else:
        raise InputError(
            f"model: expected 'default', a checkpoint path or a model, got {type(spec).__name__}"
        )
    ck = load_checkpoint(path)
    model = (
        HybridEncoder(ck["config"])
        if ck["config"].get("backbone") == "hybrid"
        else OversegModel(ck["config"])
    )
    model.load_state_dict(ck["state_dict"])
    return model.to(device).eval()


@contextlib.contextmanager
def _torch_threads(threads: int) -> Iterator[None]:
    if threads <= 0:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _levels(model: OversegModel) -> int:
    arch = model.config["arch"]
    return len(arch["enc_channels"])


def _tiles(
    xy: np.ndarray, tile: float, halo: float, max_points: int
) -> List[Tuple[np.ndarray, np.ndarray]]:
    """(core ids, member ids = core then halo) of the tiles covering ``xy``.

    The tiles are :func:`overseg.spatial.plan_tiles`'s (aligned on multiples of ``tile``),
    each split into quadrants (the same alignment at half the size) until its core holds at
    most ``max_points`` points. Every point is in exactly one core.
    """
    if len(xy) == 0:
        return []
    grid, order, spans = spatial.plan_tiles(xy, tile, halo)
    out: List[Tuple[np.ndarray, np.ndarray]] = []
    for t in grid:
        core, hal = spatial.tile_members(t, order, spans, xy)
        stack = [(t.xmin, t.ymin, t.size, core, np.concatenate([core, hal]))]
        while stack:
            x0, y0, s, c, mem = stack.pop()
            if len(c) <= max_points or s <= 1.0:
                out.append((c, np.concatenate([c, np.setdiff1d(mem, c, assume_unique=True)])))
                continue
            h = s / 2
            cx = xy[c, 0] >= x0 + h
            cy = xy[c, 1] >= y0 + h
            for dx in (0, 1):
                for dy in (0, 1):
                    sub = c[(cx == bool(dx)) & (cy == bool(dy))]
                    if not len(sub):
                        continue
                    a, b = x0 + dx * h, y0 + dy * h
                    p = xy[mem]
                    near = (
                        (p[:, 0] >= a - halo)
                        & (p[:, 0] < a + h + halo)
                        & (p[:, 1] >= b - halo)
                        & (p[:, 1] < b + h + halo)
                    )
                    stack.append((a, b, h, sub, mem[near]))
    return out


def embed(
    model: Union[OversegModel, str, os.PathLike],
    xyz: Any,
    features: Any = None,
    *,
    threads: int = 0,
    progress: bool = False,
    tile: Optional[float] = None,
    halo: Optional[float] = None,
    max_points: int = 600_000,
    out: Optional[np.ndarray] = None,
) -> np.ndarray:
    """Per-point embeddings of a point cloud, computed tile by tile.

    Parameters
    ----------
    model : OversegModel, or a spec for :func:`load_model`
    xyz : (M, 3) float array
        Points (e.g. voxel centres) in any frame; recentred internally in float64.
    features : (M, C) float array or None
        Extra point features, required when the model's recipe uses "feat" (C must
        match its ``n_feat``); ignored otherwise.
    threads : int
        Torch intra-op threads and native-op threads (0 = leave torch's setting, all cores).
    progress : bool
        tqdm bar over tiles.
    tile, halo : float, optional
        Tile edge and context margin in metres (default :data:`DEFAULT_TILE` = 150 m; halo
        10% of the tile, at least 8 coarsest voxels and, with the "height" input, half the
        ground-estimate window).
    max_points : int
        Tiles are split until a tile's core holds at most this many points; bounds memory.
    out : (M, d) float32 array, optional
        Written in place and returned instead of a new array; may be a view such as the
        first d columns of a wider descriptor matrix (saves a copy of M x d floats).

    Returns
    -------
    (M, d) float32 numpy array
    """
    if not isinstance(model, OversegModel):
        model = load_model(model)
    if not isinstance(model, OversegModel):  # the hybrid encoder reads a voxel graph
        raise InputError(
            f"model: embed() runs a point encoder (OversegModel); {type(model).__name__} "
            "describes the voxel graph of segment(): use overseg.segment(points, model=...) "
            "or overseg.pipeline.describe"
        )
    pts = as_points(xyz, "xyz").astype(np.float64, copy=False)
    threads = check_threads(threads)
    feat = None
    if "feat" in model.recipe:
        if features is None:
            raise InputError(
                f"features: this model needs {model.n_feat} extra point feature(s), got None"
            )
        feat = as_float_matrix(features, "features").astype(np.float32, copy=False)
        if feat.shape != (len(pts), model.n_feat):
            raise InputError(
                f"features: expected shape ({len(pts)}, {model.n_feat}), got {feat.shape}"
            )
    d = model.out_dim
    if out is None:
        out = np.zeros((len(pts), d), dtype=np.float32)
    elif (
        not isinstance(out, np.ndarray)
        or out.dtype != np.float32
        or out.shape != (len(pts), d)
        or not out.flags.writeable
    ):
        raise InputError(
            f"out: expected a writable float32 array of shape ({len(pts)}, {d}), "
            f"got {describe(out)}"
        )
    if len(pts) == 0:
        return out
    coarse = model.voxel_size * (2 ** (_levels(model) - 1))
    if tile is None:
        tile = DEFAULT_TILE
    if halo is None:
        halo = max(0.1 * tile, 8 * coarse)
        if "height" in model.recipe:  # the local ground estimate looks GROUND_WINDOW / 2 around
            halo = max(halo, GROUND_WINDOW / 2)
    tile, halo = check_positive(tile, "tile"), check_nonnegative(halo, "halo")
    # Recentre on an origin aligned to the coarsest grid so every tile shares all levels.
    origin = np.floor((pts.min(axis=0) - halo) / coarse) * coarse
    local = pts - origin
    tiles = _tiles(pts[:, :2], float(tile), float(halo), int(max_points))
    device = next(model.parameters()).device
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tiles), desc="embed", unit="tile")
    was_training = model.training
    model.eval()
    try:
        with _torch_threads(threads), torch.inference_mode():
            for core_ids, idx in tiles:
                p = local[idx]
                core = np.zeros(len(idx), dtype=bool)
                core[: len(core_ids)] = True
                f = [feat[idx]] if feat is not None else None
                batch = model.prepare([p], f, origins=[np.zeros(3)], device=device, threads=threads)
                z = model(batch)[
                    batch.point_voxel[torch.from_numpy(np.flatnonzero(core)).to(device)]
                ]
                out[idx[core]] = z.float().cpu().numpy()
                # drop this tile's activations and cached maps before the next tile is built
                del batch, z, p, idx, core
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        model.train(was_training)
    return out
