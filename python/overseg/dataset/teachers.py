"""2D teachers: turn a BEV image into a label image of region masks.

Every teacher follows one protocol, :class:`MaskGenerator`::

    generate(image: uint8 (H, W, 3)) -> int32 (H, W)    # -1 = no mask

- :class:`SamMaskGenerator` wraps Segment Anything's automatic mask generator
  (``segment_anything.SamAutomaticMaskGenerator``; SAM 2's ``SAM2AutomaticMaskGenerator`` when
  the ``sam2`` package is installed and a ``sam2*`` model type is asked for). The model comes
  from a user checkpoint (``sam_model_registry[model_type]``) or is passed in built.
- :class:`ClassicalMaskGenerator` is the offline default: a graph-based segmentation of the
  pixel grid (:func:`overseg.ops.cluster_grid`) of the lightly smoothed image.

Overlapping masks are resolved deterministically (:func:`masks_to_label_image`): by default
the smallest mask wins a pixel, so small objects are not swallowed by large ones; with
``overlap="score"`` the mask with the highest ``predicted_iou * stability_score`` wins. Ties
are broken by the mask's position in the generator's output.

Teachers are picklable (a SAM model is rebuilt from its checkpoint in each worker), so they
can be shipped to Dask workers.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import ndimage

from .. import ops
from ..errors import InputError
from ..validation import (
    as_array,
    as_index_array,
    as_list,
    check_count,
    check_mapping,
    check_nonnegative,
    check_positive,
    describe,
)

__all__ = [
    "MaskGenerator",
    "SamMaskGenerator",
    "ClassicalMaskGenerator",
    "masks_to_label_image",
    "remove_small_regions",
    "get_teacher",
    "TEACHERS",
]


def check_image(image: Any, name: str = "image") -> np.ndarray:
    """(H, W, 3) uint8 C-contiguous array, or InputError."""
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InputError(
            f"{name}: expected an (H, W, 3) uint8 image, "
            f"got array of shape {arr.shape} and dtype {arr.dtype}"
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"{name}: expected a non-empty image, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


class MaskGenerator(abc.ABC):
    """A 2D teacher. Subclasses implement :meth:`generate` and :meth:`config`."""

    name: str = "teacher"

    @abc.abstractmethod
    def generate(self, image: np.ndarray) -> np.ndarray:
        """Label image (H, W) int32 of an (H, W, 3) uint8 image; -1 where no mask covers a pixel."""

    def config(self) -> dict:
        """JSON-serialisable settings, recorded in the dataset manifest."""
        return {"name": self.name}

    def __call__(self, image: np.ndarray) -> np.ndarray:
        return self.generate(image)


def remove_small_regions(mask: np.ndarray, min_area: int) -> np.ndarray:
    """Drop islands and fill holes smaller than ``min_area`` pixels in a boolean mask.

    The same post-processing as SAM's ``min_mask_region_area`` (8-connected), written on
    scipy.ndimage so that it works without OpenCV.
    """
    m = as_array(mask, "mask").astype(bool, copy=False)
    if m.ndim != 2:
        raise InputError(f"mask: expected an (H, W) boolean mask, got {describe(m)}")
    min_area = check_count(min_area, "min_area", minimum=0)
    if min_area <= 0 or not m.any():
        return m
    eight = np.ones((3, 3), dtype=bool)
    out = m.copy()
    holes, nh = ndimage.label(~out, structure=eight)
    if nh:
        sizes = np.bincount(holes.ravel(), minlength=nh + 1)
        small = np.flatnonzero(sizes < min_area)
        small = small[small > 0]
        if len(small):
            out |= np.isin(holes, small)
    isl, ni = ndimage.label(out, structure=eight)
    if ni:
        sizes = np.bincount(isl.ravel(), minlength=ni + 1)
        small = np.flatnonzero(sizes < min_area)
        small = small[small > 0]
        if len(small) and len(small) < ni:  # never remove every island of a mask
            out &= ~np.isin(isl, small)
    return out


def masks_to_label_image(
    masks: Sequence[Mapping[str, Any]] | Sequence[np.ndarray],
    shape: tuple[int, int],
    *,
    overlap: str = "area",
) -> np.ndarray:
    """Resolve (possibly overlapping) binary masks into one int32 label image.

    Parameters
    ----------
    masks : list of SAM-style dicts (``segmentation`` bool (H, W), optional ``area``,
        ``predicted_iou``, ``stability_score``) or plain boolean arrays.
    shape : (H, W) of the image.
    overlap : ``"area"`` (smallest mask wins a contested pixel) or ``"score"`` (highest
        predicted_iou * stability_score wins).

    Returns
    -------
    (H, W) int32, ids 0..K-1 numbered in raster order of each surviving mask's first pixel,
    -1 where no mask is present.
    """
    if overlap not in ("area", "score"):
        raise InputError(f"overlap: expected 'area' or 'score', got {overlap!r}")
    h, w = (int(v) for v in as_index_array(shape, "shape", length=2, low=0))
    segs = []
    keys = []
    for i, m in enumerate(as_list(masks, "masks", "a list of masks")):
        if isinstance(m, Mapping):
            check_mapping(m, f"masks[{i}]", ("segmentation",), "a SAM-style mask dict")
            seg = np.asarray(m["segmentation"], dtype=bool)
            area = float(m.get("area", seg.sum()))
            score = float(m.get("predicted_iou", 1.0)) * float(m.get("stability_score", 1.0))
        else:
            seg = as_array(m, f"masks[{i}]").astype(bool, copy=False)
            area = float(seg.sum())
            score = 1.0
        if seg.shape != (h, w):
            raise InputError(f"masks[{i}]: expected shape {(h, w)}, got {seg.shape}")
        segs.append(seg)
        # paint losers first: the last painter wins the pixel
        keys.append((-area, i) if overlap == "area" else (score, -i))
    painted = np.full(h * w, -1, dtype=np.int64)
    for j in sorted(range(len(segs)), key=lambda j: keys[j]):
        painted[segs[j].ravel()] = j
    out = np.full(h * w, -1, dtype=np.int32)
    have = painted >= 0
    if have.any():
        vals = painted[have]
        uniq, first = np.unique(vals, return_index=True)
        rank = np.empty(len(uniq), dtype=np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
        out[have] = rank[np.searchsorted(uniq, vals)].astype(np.int32)
    return out.reshape(h, w)


# ---------------------------------------------------------------- SAM

SAM_MODEL_TYPES = ("vit_h", "vit_l", "vit_b")
SAM_OPTIONS = (
    "points_per_side",
    "points_per_batch",
    "pred_iou_thresh",
    "stability_score_thresh",
    "stability_score_offset",
    "box_nms_thresh",
    "crop_n_layers",
    "crop_nms_thresh",
    "crop_overlap_ratio",
    "crop_n_points_downscale_factor",
)


def _sam2_config_for(model_type: str) -> str:
    """Hydra config name of a SAM 2 model type such as ``sam2.1_hiera_l`` or ``sam2_hiera_b+``."""
    base = model_type
    if base.startswith("sam2.1"):
        return f"configs/sam2.1/{base}.yaml"
    return f"configs/sam2/{base}.yaml"


class SamMaskGenerator(MaskGenerator):
    """Segment Anything (SAM or SAM 2) automatic mask generation as a teacher.

    Parameters
    ----------
    checkpoint : path to a SAM checkpoint (``sam_vit_h_4b8939.pth`` etc.) or SAM 2 checkpoint.
        Not needed when ``model`` is given.
    model_type : ``vit_h``, ``vit_l``, ``vit_b`` (SAM) or a SAM 2 name such as
        ``sam2.1_hiera_l`` / ``sam2_hiera_b+`` (needs the ``sam2`` package).
    device : torch device; default ``cuda`` when available, else ``cpu``.
    model : an already built ``segment_anything.modeling.Sam`` (or SAM 2 model); used as is.
    overlap : how overlapping masks are resolved (see :func:`masks_to_label_image`).
    min_mask_region_area : islands and holes smaller than this (pixels) are removed from each
        mask (done here with scipy, so OpenCV is not needed).
    sam2_config : SAM 2 hydra config name, when it cannot be derived from ``model_type``.
    **options : forwarded to the automatic mask generator: ``points_per_side`` (32),
        ``points_per_batch``, ``pred_iou_thresh`` (0.88), ``stability_score_thresh`` (0.95),
        ``stability_score_offset``, ``box_nms_thresh``, ``crop_n_layers`` (0), ``crop_nms_thresh``,
        ``crop_overlap_ratio``, ``crop_n_points_downscale_factor``.
    """

    name = "sam"

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        model_type: str = "vit_h",
        device: str | None = None,
        *,
        model: Any = None,
        overlap: str = "area",
        min_mask_region_area: int = 0,
        sam2_config: str | None = None,
        **options: Any,
    ) -> None:
        unknown = sorted(set(options) - set(SAM_OPTIONS))
        if unknown:
            raise InputError(
                f"SamMaskGenerator: unknown options {unknown}; expected some of {list(SAM_OPTIONS)}"
            )
        if overlap not in ("area", "score"):
            raise InputError(f"overlap: expected 'area' or 'score', got {overlap!r}")
        self.is_sam2 = str(model_type).startswith("sam2")
        if not self.is_sam2 and model_type not in SAM_MODEL_TYPES:
            raise InputError(
                f"model_type: expected one of {list(SAM_MODEL_TYPES)} or a SAM 2 type "
                f"(sam2_hiera_*, sam2.1_hiera_*), got {model_type!r}"
            )
        if checkpoint is not None:
            checkpoint = os.path.expanduser(os.fspath(checkpoint))
        if model is None:
            if checkpoint is None:
                raise InputError(
                    "checkpoint: the SAM teacher needs a checkpoint file "
                    "(e.g. sam_vit_h_4b8939.pth, "
                    "downloaded from the segment-anything repository) or a built model; got None"
                )
            if not os.path.isfile(checkpoint):
                raise InputError(f"checkpoint: file not found: {os.fspath(checkpoint)!r}")
        self.checkpoint = None if checkpoint is None else os.fspath(checkpoint)
        self.model_type = str(model_type)
        self.device = device
        self.overlap = overlap
        self.min_mask_region_area = int(min_mask_region_area)
        self.sam2_config = sam2_config
        self.options = dict(options)
        self._model = model
        self._generator = None
        self._import()  # fail early with a clear message when the package is missing

    # -- construction -------------------------------------------------------
    def _import(self):
        if self.is_sam2:
            try:
                from sam2.automatic_mask_generator import SAM2AutomaticMaskGenerator
                from sam2.build_sam import build_sam2
            except ImportError as exc:
                raise ImportError(
                    f"the SAM 2 teacher (model_type={self.model_type!r}) needs the 'sam2' package "
                    f"(pip install 'git+https://github.com/facebookresearch/sam2'): {exc}"
                ) from exc
            return SAM2AutomaticMaskGenerator, build_sam2
        try:
            from segment_anything import SamAutomaticMaskGenerator, sam_model_registry
        except ImportError as exc:
            raise ImportError(
                "the SAM teacher needs segment-anything and torchvision "
                f"(pip install 'overseg[sam]'): {exc}"
            ) from exc
        return SamAutomaticMaskGenerator, sam_model_registry

    def _resolve_device(self) -> str:
        import torch

        if self.device is not None:
            return str(self.device)
        return "cuda" if torch.cuda.is_available() else "cpu"

    def _build(self):
        import torch

        gen_cls, builder = self._import()
        device = self._resolve_device()
        model = self._model
        if model is None:
            if self.is_sam2:
                cfg = self.sam2_config or _sam2_config_for(self.model_type)
                model = builder(cfg, self.checkpoint, device=device)
            else:
                # Same as sam_model_registry[model_type](checkpoint=path), but mapped onto the CPU
                # first so that checkpoints saved from a GPU load on any machine.
                model = builder[self.model_type](checkpoint=None)
                state = torch.load(self.checkpoint, map_location="cpu", weights_only=True)
                model.load_state_dict(state)
        model = model.to(device)
        model.eval()
        self._model = model
        self._generator = gen_cls(
            model, output_mode="binary_mask", min_mask_region_area=0, **self.options
        )
        return self._generator

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_generator"] = None
        if self.checkpoint is not None:
            state["_model"] = None  # rebuilt from the checkpoint in the receiving process
        return state

    # -- protocol -----------------------------------------------------------
    def masks(self, image: np.ndarray) -> list[dict]:
        """The raw mask records of the automatic generator (after small-region removal)."""
        import torch

        img = check_image(image)
        gen = self._generator or self._build()
        with torch.inference_mode():
            records = gen.generate(img)
        if self.min_mask_region_area > 0:
            kept = []
            for r in records:
                seg = remove_small_regions(r["segmentation"], self.min_mask_region_area)
                if seg.any():
                    r = dict(r)
                    r["segmentation"] = seg
                    r["area"] = int(seg.sum())
                    kept.append(r)
            records = kept
        return records

    def generate(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        return masks_to_label_image(self.masks(img), img.shape[:2], overlap=self.overlap)

    def config(self) -> dict:
        return {
            "name": self.name,
            "backend": "sam2" if self.is_sam2 else "segment_anything",
            "checkpoint": self.checkpoint,
            "model_type": self.model_type,
            "overlap": self.overlap,
            "min_mask_region_area": self.min_mask_region_area,
            "options": dict(sorted(self.options.items())),
        }


# ---------------------------------------------------------------- classical


class ClassicalMaskGenerator(MaskGenerator):
    """Offline teacher: graph-based segmentation of the BEV image's pixel grid.

    The image (scaled to [0, 1], optionally Gaussian-smoothed) is segmented with
    :func:`overseg.ops.cluster_grid` into spatially connected pixel regions of similar
    colour. Black (empty, not hole-filled) pixels get no mask.

    Parameters
    ----------
    segments_per_image : target number of segments of a fully occupied image, scaled by the
        share of non-empty pixels (default 150: a 50 m block gets segments of ~17 m^2,
        whatever its pixel size, like SAM's object-sized masks).
    segment_area : instead, the target mean segment size in pixels.
    n_segments : instead, an explicit number of segments per image.
    regularization : explicit regularisation strength (instead of a target count).
    sigma : Gaussian smoothing (pixels) before segmentation, 0 = none.
    compactness : weight of the pixel position appended to the colour features
        (``compactness * (row, col) / sqrt(mean segment area)``); 0 = colour only.
    size_exponent, boundary_weight : forwarded to :func:`overseg.ops.cluster_grid` (favour
        even segment sizes / short boundaries).
    ignore_empty : leave pure black pixels (no points) without a mask.
    """

    name = "classical"

    def __init__(
        self,
        *,
        segments_per_image: int = 150,
        segment_area: float | None = None,
        n_segments: int | None = None,
        regularization: float | None = None,
        sigma: float = 0.8,
        compactness: float = 0.0,
        size_exponent: float = 0.0,
        boundary_weight: float = 0.0,
        ignore_empty: bool = True,
        threads: int = 0,
    ) -> None:
        if segment_area is not None:
            segment_area = check_positive(segment_area, "segment_area")
        segments_per_image = check_count(segments_per_image, "segments_per_image")
        n_segments = check_count(n_segments, "n_segments", allow_none=True)
        sigma = check_nonnegative(sigma, "sigma")
        self.segments_per_image = int(segments_per_image)
        self.segment_area = None if segment_area is None else float(segment_area)
        self.n_segments = None if n_segments is None else int(n_segments)
        self.regularization = None if regularization is None else float(regularization)
        self.sigma = float(sigma)
        if compactness < 0 or size_exponent < 0 or boundary_weight < 0:
            raise InputError(
                "compactness, size_exponent, boundary_weight: expected >= 0, "
                f"got {compactness!r}, {size_exponent!r}, {boundary_weight!r}"
            )
        self.compactness = float(compactness)
        self.size_exponent = float(size_exponent)
        self.boundary_weight = float(boundary_weight)
        self.ignore_empty = bool(ignore_empty)
        self.threads = int(threads)

    def generate(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        feat = img.astype(np.float32) / 255.0
        mask = img.any(axis=2) if self.ignore_empty else np.ones(img.shape[:2], dtype=bool)
        if not mask.any():
            return np.full(img.shape[:2], -1, dtype=np.int32)
        if self.sigma > 0:
            # normalised convolution: empty pixels do not darken their neighbours
            w = ndimage.gaussian_filter(mask.astype(np.float32), self.sigma)
            sm = np.stack(
                [ndimage.gaussian_filter(feat[..., c] * mask, self.sigma) for c in range(3)], axis=2
            )
            feat = np.where(mask[..., None], sm / np.maximum(w, 1e-6)[..., None], 0.0).astype(
                np.float32
            )
        area = self.segment_area or (mask.size / self.segments_per_image)
        if self.compactness > 0:
            scale = self.compactness / np.sqrt(area)
            rr, cc = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(np.float32)
            feat = np.concatenate([feat, (rr * scale)[..., None], (cc * scale)[..., None]], axis=2)
        n_seg = self.n_segments
        if n_seg is None and self.regularization is None:
            n_seg = max(1, int(round(mask.sum() / area)))
        labels = ops.cluster_grid(
            np.ascontiguousarray(feat, dtype=np.float32),
            n_segments=n_seg,
            regularization=self.regularization,
            mask=None if mask.all() else mask,
            size_exponent=self.size_exponent,
            boundary_weight=self.boundary_weight,
            threads=self.threads,
        )
        return np.asarray(labels, dtype=np.int32)

    def config(self) -> dict:
        return {
            "name": self.name,
            "segments_per_image": self.segments_per_image,
            "segment_area": self.segment_area,
            "n_segments": self.n_segments,
            "regularization": self.regularization,
            "sigma": self.sigma,
            "compactness": self.compactness,
            "size_exponent": self.size_exponent,
            "boundary_weight": self.boundary_weight,
            "ignore_empty": self.ignore_empty,
        }


TEACHERS = {"classical": ClassicalMaskGenerator, "sam": SamMaskGenerator}


def get_teacher(teacher: str | MaskGenerator = "classical", **options: Any) -> MaskGenerator:
    """A teacher by name (``"classical"``, ``"sam"``) with its options, or a MaskGenerator as is.

    ``get_teacher("sam", checkpoint="sam_vit_h_4b8939.pth", model_type="vit_h")``.
    """
    if isinstance(teacher, MaskGenerator):
        if options:
            raise InputError(
                "teacher options can only be given with a teacher name, "
                "not with a MaskGenerator instance"
            )
        return teacher
    if not isinstance(teacher, str) or teacher not in TEACHERS:
        raise InputError(
            f"teacher: expected one of {sorted(TEACHERS)} or a MaskGenerator, got {teacher!r}"
        )
    return TEACHERS[teacher](**options)
