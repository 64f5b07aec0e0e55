"""Point cloud files: read, write and the :class:`PointCloud` container.

Formats (chosen by extension, or sniffed from the first bytes when the extension is
unknown; ``format=`` overrides):

=============  ==========================================================================
``.las/.laz``  laspy (+ lazrs for LAZ). Every dimension (standard, sub-byte fields, extra
               bytes, RGB/NIR, waveform packets) is kept with its dtype; the header's scale,
               offset, version, point format, VLRs/EVLRs (CRS) are kept in ``meta`` and
               reused on write, so X/Y/Z integers round-trip exactly. Scaled extra bytes are
               kept as their stored integers (``meta["las_scaled_extra"]`` has scale/offset).
``.ply``       plyfile, ASCII or binary. Vertex x/y/z plus every vertex property; other
               elements (faces, ...) and comments are written back unchanged. Properties
               are also written as CloudCompare's ``scalar_NAME`` (``ply_names``) and read
               back under their plain names; the CRS is a ``comment crs WKT`` line.
``.npy``       (N, 3+C) numeric array (columns after x, y, z are ``col3``, ``col4``...), or a
               structured array with fields x, y, z.
``.npz``       named arrays: ``xyz``/``points``/``coord``/``pos`` (N, 3) or ``x``, ``y``,
               ``z``; every other array of length N is an attribute, other arrays are kept.
``.xyz/.txt``  delimited text (space, tab, comma or semicolon; detected), an optional header
``.csv/.pts``  line of names (x/y/z found by name, else the first three columns), comment
               lines starting with ``#``, ``//`` or ``%``. Parsed in blocks with
               ``np.fromstring`` (no Python loop per line).
``.bin``       KITTI Velodyne float32 x, y, z, intensity (read; write without superpoints).
=============  ==========================================================================

:func:`write` adds the superpoint ids as a LAS extra dimension ``superpoint`` (uint32;
files older than LAS 1.4 are upgraded to 1.4 with the same point format), a PLY vertex
property ``superpoint`` (uint32), an NPZ array, a text/NPY column. A cloud's ``labels``
that did not come from one of its attributes are written as a field ``label``.
The CRS (``meta["crs_wkt"]``, ``meta["epsg"]``) goes to LAS VLRs, PLY comments, NPZ arrays
``crs_wkt``/``crs_epsg`` and a ``.prj`` sidecar for text/NPY/KITTI files, and is read back.
Bad, truncated, empty or unknown files raise :class:`overseg.errors.InputError` naming the
file. :func:`check_writable` refuses, before any work, what a writer would refuse later.
:func:`add_fields` writes a LAS/LAZ file again with new per-point fields; a LAZ 1.4 file of
point format 6-8 keeps its compressed layers (only the new bytes are encoded).

Modules: :mod:`.cloud` (PointCloud and the shared checks), :mod:`.formats` (extension
table, sniffing), :mod:`.dispatch` (read / write / iter_chunks), :mod:`.las` (LAS/LAZ/COPC
reading), :mod:`.las_write` (LAS/LAZ writing, :class:`LasWriter`), :mod:`.laz_append` (new fields
added to a LAZ 1.4 file's compressed layers, :func:`add_fields`), :mod:`.ply`, :mod:`.npy`
(NPY/NPZ), :mod:`.text`, :mod:`.kitti`, :mod:`.crs` (CRS, ``.prj`` sidecars) and
:mod:`.atomic` (the one temporary-name-and-rename of every write).
"""

from __future__ import annotations

from . import atomic, cloud, crs, dispatch, formats, kitti, las, las_write, npy, ply, text
from .atomic import commit, discard, partial_path
from .cloud import PathLike, PointCloud
from .dispatch import check_writable, iter_chunks, read, write
from .formats import FORMATS, detect_format
from .las_write import LasWriter
from .laz_append import add_fields
from .ply import PLY_NAMES, PLY_SCALAR_PREFIX

__all__ = [
    "PointCloud",
    "read",
    "write",
    "check_writable",
    "add_fields",
    "iter_chunks",
    "LasWriter",
    "FORMATS",
    "detect_format",
    "PLY_NAMES",
]
# submodules and the other names importable from overseg.io since before the split
_REEXPORTED = (
    atomic,
    cloud,
    crs,
    dispatch,
    formats,
    kitti,
    las,
    las_write,
    npy,
    ply,
    text,
    commit,
    discard,
    partial_path,
    PathLike,
    PLY_SCALAR_PREFIX,
)
