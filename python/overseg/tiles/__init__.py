"""Tile-wise segmentation of scans larger than memory: :func:`segment_tiles` (arrays) and
:func:`segment_files` (LAS/LAZ/COPC files, folders of adjacent tiles).

The plane is cut into square tiles of ``tile_size`` metres aligned on multiples of
``tile_size`` (so the tilings of neighbouring files line up). Every point belongs to exactly
one tile's *core* (its ``floor(x / tile_size), floor(y / tile_size)`` cell).

Pass 1 (:mod:`.pass1`) segments every tile on its core plus a ``halo`` band of the
neighbouring tiles' points and keeps the ids of the core points. Pass 2 (:mod:`.seams`)
re-clusters the border bands so that superpoints cross the tile borders, and makes the ids
global. Pass 3 (:mod:`.levels`) builds the global region graph of the finest superpoints for
nested levels and the superpoint graph.

Files are streamed: one pass per input writes its points (coordinates, point index,
features) into per-tile scratch files under ``OUTDIR/.overseg-state``
(:mod:`.lasfiles`); workers read their tile and halo from those files by path (COPC inputs:
by a spatial query of the file itself, :mod:`.copc`); each task writes its result file there
atomically (:mod:`.results`), so a re-run skips the finished tiles (:mod:`.manifest`); the
outputs are written chunk by chunk in the input's point order with every attribute, to a
temporary name renamed at the end (:mod:`.writing`). The driver never holds a whole cloud:
memory is bounded by the tile (plus a 4-byte id per point in a memory-mapped file).

Modules: :mod:`.planning` (the grid), :mod:`.sources` (in-memory points), :mod:`.lasfiles`,
:mod:`.copc`, :mod:`.records` (the typed task records), :mod:`.stages` (the calls into the
segmentation pipeline), :mod:`.pass1`, :mod:`.seams`, :mod:`.levels`, :mod:`.results`,
:mod:`.manifest`, :mod:`.writing`, :mod:`.drivers`. Executors: :mod:`overseg.executors`.
"""

from __future__ import annotations

from .drivers import FilesReport, segment_files, segment_tiles
from .lasfiles import expand_inputs
from .manifest import STATE_DIR
from .planning import DEFAULT_HALO, DEFAULT_TILE_SIZE, Tile, plan_tiles

__all__ = [
    "Tile",
    "plan_tiles",
    "segment_tiles",
    "segment_files",
    "expand_inputs",
    "FilesReport",
    "DEFAULT_TILE_SIZE",
    "DEFAULT_HALO",
    "STATE_DIR",
]
