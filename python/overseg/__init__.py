"""overseg: LiDAR point cloud oversegmentation into superpoints.

The public API is small: :func:`segment` turns points into per-point superpoint ids,
:mod:`overseg.io` reads and writes point cloud files, :mod:`overseg.ops` exposes the
validated native kernels.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import InputError, OversegError

__all__ = ["InputError", "OversegError", "__version__"]
