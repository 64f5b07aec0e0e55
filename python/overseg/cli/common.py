"""What several commands share: the one-line error, warning lines, reading a cloud and its
label / feature fields, the ``--model`` argument and the demo's protocol metrics."""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .. import io, labelmaps, protocol
from ..errors import InputError
from ..pipeline import DEFAULT_ATTRIBUTES, DEFAULT_MODEL, attribute_columns

__all__ = [
    "CliError",
    "warn_line",
    "WarningLines",
    "read_cloud",
    "read_with_field",
    "labels_from",
    "features_from",
    "default_features",
    "attributes_note",
    "superpoint_metrics",
    "default_model",
    "model_arg",
    "color_bits",
]


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def warn_line(message: str) -> None:
    print(f"overseg: warning: {message}", file=sys.stderr)


class WarningLines:
    """Show warnings raised during a command as single 'overseg: warning:' lines."""

    def __enter__(self):
        self._cm = warnings.catch_warnings(record=True)
        self._log = self._cm.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        log = list(self._log)
        self._cm.__exit__(*exc)
        seen = set()
        for w in log:
            msg = str(w.message)
            if msg not in seen:
                seen.add(msg)
                warn_line(msg)
        return False


def default_model() -> Any:
    """The default of ``--model``: :data:`overseg.pipeline.DEFAULT_MODEL`."""
    return DEFAULT_MODEL


def model_arg(text: str) -> Any:
    """``--model``: a checkpoint path or 'default'; 'none' / 'geometric' is geometric mode."""
    return None if text.lower() in ("none", "geometric") else text


def color_bits(path: str) -> int:
    """Colour depth for an output file: 16-bit for LAS/LAZ, 8-bit for the others."""
    return 16 if Path(path).suffix.lower() in (".las", ".laz") else 8


def _fields(cloud) -> str:
    return ", ".join(sorted(cloud.attributes))


def read_cloud(path: str):
    if not os.path.exists(path):
        raise CliError(f"{path}: no such file")
    return io.read(path)


def read_with_field(path: str, field: str, option: str):
    """The cloud of ``path``, which must have the attribute ``field`` (named by ``option``)."""
    cloud = read_cloud(path)
    if field not in cloud.attributes:
        raise CliError(f"{option}: {path} has no field {field!r} (fields: {_fields(cloud)})")
    return cloud


def labels_from(cloud, field: str | None):
    """Semantic labels: cloud.labels, or an attribute (LAS classification mapped with
    asprs-default)."""
    if field is None or field.lower() == "none":
        return None
    if field == "auto":
        if getattr(cloud, "labels", None) is not None:
            return cloud.labels
        field = "classification" if "classification" in cloud.attributes else None
        if field is None:
            return None
    if field not in cloud.attributes:
        raise CliError(f"--labels: the file has no field {field!r} (fields: {_fields(cloud)})")
    raw = np.asarray(cloud.attributes[field])
    if field == "classification":
        return labelmaps.get("asprs-default").apply(raw)
    return raw.astype(np.int64)


def default_features() -> str:
    """The default of ``--features``: :data:`overseg.pipeline.DEFAULT_ATTRIBUTES` (the
    default of ``segment(PointCloud)``, decided by the held-back measurement)."""
    return DEFAULT_ATTRIBUTES


def features_argument(p, help: str) -> None:
    """``--features LIST|auto|none`` (default :func:`default_features`), ``help`` + the default."""
    p.add_argument("--features", default=default_features(), metavar="LIST|auto|none",
                   help=f"{help}; default: {default_features()}")


def features_from(cloud, spec: str):
    """(N, C) float32 columns and their names for ``--features`` (None, [] without any):
    :func:`overseg.pipeline.inputs.attribute_columns`, the rule of
    ``segment(cloud, attributes=spec)``, so a file segments the same through the CLI and the
    API. 'auto': intensity, colour, NIR and the return columns the file has and that vary;
    a list: those fields (a field the file lacks, NaN values: CliError)."""
    try:
        cols = attribute_columns(cloud, spec)
    except InputError as exc:
        raise CliError(f"--features: {str(exc).removeprefix('attributes: ')}") from None
    if cols is None or cols.features is None:
        return None, []
    return cols.values, list(cols.names)


def attributes_note(names) -> str:
    """The summary line's account of the attribute columns: ``attributes: a, b`` or
    ``geometry only``."""
    return f"attributes: {', '.join(names)}" if len(names) else "geometry only"


def superpoint_metrics(xyz, labels, superpoints, *, grid: float | None = None,
                       k: int | None = None, threads: int = 0) -> dict:
    """OOA / BR / BP (percent, rounded) of ``superpoints`` against ``labels`` (-1 ignored).

    :func:`overseg.protocol.evaluate_partition`: one sample per ``grid`` voxel (majority
    label and majority superpoint of its points), directed k-nearest-neighbour edges,
    tolerance 1; ``grid`` and ``k`` default to the protocol's
    (:data:`overseg.protocol.DEFAULT_GRID`, :data:`overseg.protocol.DEFAULT_K`).
    """
    grid = protocol.DEFAULT_GRID if grid is None else grid
    k = protocol.DEFAULT_K if k is None else k
    r = protocol.evaluate_partition(xyz, labels, superpoints, grid=grid, k=k, threads=threads)
    return {
        "ooa": round(r["ooa"], 2),
        "br": round(r["br"], 2),
        "bp": round(r["bp"], 2),
        "n_superpoints": r["n_superpoints"],
        "n_points": r["n_points"],
        "n_samples": r["n_samples"],
    }
