"""KITTI Velodyne ``.bin``: float32 x, y, z, intensity."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .cloud import PointCloud


def read_kitti(p: Path) -> PointCloud:
    size = p.stat().st_size
    if size % 16:
        raise InputError(
            f"{p}: not a KITTI .bin file (size {size} is not a multiple of 16 bytes = 4 float32)"
        )
    a = np.fromfile(str(p), dtype="<f4").reshape(-1, 4)
    if not np.all(np.isfinite(a)):
        raise InputError(
            f"{p}: KITTI .bin holds non-finite values (not a float32 x, y, z, intensity file?)"
        )
    return PointCloud(
        xyz=a[:, :3].astype(np.float64),
        attributes={"intensity": a[:, 3].copy()},
        meta={"format": "kitti"},
    )


def check_kitti(cloud: PointCloud, attrs: dict[str, np.ndarray]) -> None:
    """Raise the InputError that :func:`write_kitti` would raise, without writing."""
    extra = [k for k in attrs if k != "intensity"]
    if extra:
        raise InputError(
            f"KITTI .bin holds only x, y, z, intensity; cannot store {', '.join(extra)} "
            "(write .laz, .ply, .npz or .csv instead)"
        )


def write_kitti(
    tmp: Path, target: Path, cloud: PointCloud, attrs: dict[str, np.ndarray], spfield, fmt, _ascii
) -> None:
    check_kitti(cloud, attrs)
    inten = np.asarray(attrs.get("intensity", np.zeros(len(cloud))), np.float32)
    out = np.empty((len(cloud), 4), "<f4")
    out[:, :3] = cloud.xyz
    out[:, 3] = inten
    out.tofile(str(tmp))
