"""Writing a streamed run: the per-point id file of the driver (memory-mapped, 4 or 8 bytes
a point), the outputs (every input streamed again and written chunk by chunk in its point
order with every attribute plus the superpoint fields, to a temporary name renamed at the
end) and the superpoint graph file."""

from __future__ import annotations

import copy
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .. import io
from ..errors import InputError
from ..graph import save_graphs
from ..io.cloud import SUPERPOINT_FIELDS
from .lasfiles import Input
from .outdir import no_space

__all__ = ["compact_ids", "write_output", "write_graphs", "remove_scratch",
           "SUPERPOINT_FIELD", "drop_old_superpoints"]

_BLOCK = 1 << 22

#: the fields a run writes: ``superpoint`` and the nested levels ``superpoint_N``
SUPERPOINT_FIELD = SUPERPOINT_FIELDS


def drop_old_superpoints(chunk: io.PointCloud, header_of: dict) -> list[str]:
    """Remove from ``chunk`` the ``superpoint`` / ``superpoint_N`` fields of an earlier run
    (the input is an overseg output): from its attributes and from its LAS header's extra
    dimensions (a copy, made once per file and kept in ``header_of``). Returns their names,
    finest first."""
    old = sorted((n for n in chunk.attributes if SUPERPOINT_FIELD.match(n)),
                 key=lambda n: (n != "superpoint", len(n), n))
    for n in old:
        del chunk.attributes[n]
    header = chunk.meta.get("las_header")
    if old and header is not None:
        if id(header) not in header_of:
            mine = copy.deepcopy(header)
            extra = set(mine.point_format.extra_dimension_names)
            for n in old:
                if n in extra:
                    mine.point_format.remove_extra_dimension(n)
            header_of[id(header)] = (header, mine)  # the source kept alive: ids stay unique
        chunk.meta["las_header"] = header_of[id(header)][1]
    return old


def compact_ids(ids: np.ndarray, remap: np.ndarray) -> None:
    """Replace every id by ``remap[id]`` in place, block by block (-1 stays -1)."""
    for a in range(0, len(ids), _BLOCK):
        blk = np.asarray(ids[a : a + _BLOCK])
        ids[a : a + _BLOCK] = np.where(blk >= 0, remap[np.maximum(blk, 0)], -1)
    ids.flush()


def write_output(
    inp: Input,
    target: str,
    ids: np.ndarray,
    remap: np.ndarray | None,
    chunk_size: int,
    maps: list | None = None,
    *,
    threads: int = 1,
) -> None:
    """Stream the input again and write it with its ids, chunk by chunk, in its point order
    (``remap``: compaction of the ids, None when already compact; ``maps``: per level, the
    id of every finest superpoint, written as ``superpoint_0``, ``superpoint_1``, ...).
    A LAZ 1.4 input of point format 6-8 written as LAZ keeps its compressed layers: only
    the new fields are encoded (:func:`overseg.io.add_fields`)."""
    layered = _layered_source(inp, target)
    if layered is not None:
        _append_output(layered, inp, target, ids, remap, maps, threads)
        return
    with no_space(target):
        writer = None
        start = inp.base
        headers: dict = {}
        replaced: dict = {}
        try:
            for chunk in io.iter_chunks(inp.path, chunk_size):
                replaced.update(dict.fromkeys(drop_old_superpoints(chunk, headers)))
                sp = ids[start : start + len(chunk)]
                if (sp < 0).any():  # pragma: no cover - guarded by construction
                    raise RuntimeError(f"overseg.tiles: {inp.path}: points without a superpoint")
                sp = np.asarray(sp, np.int64) if remap is None else remap[sp]
                for lvl, mp in enumerate(maps or ()):
                    chunk.attributes[f"superpoint_{lvl}"] = mp[sp].astype(np.uint32)
                if writer is None:
                    writer = io.LasWriter(target, chunk)
                writer.write(chunk, sp.astype(np.uint32))
                start += len(chunk)
            if writer is None:
                raise InputError(f"{inp.path}: no points")
            writer.close()
            if replaced:
                warnings.warn(f"{inp.path} already has the superpoint fields of an earlier "
                              f"run ({', '.join(replaced)}); they are replaced by this run's",
                              stacklevel=2)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise


def _layered_source(inp: Input, target: str):
    """The input as a layered LAZ file when its output can be written by adding the fields
    to its compressed layers (:func:`overseg.io.laz_append.layered_source`), not COPC,
    every point in scanner channel 0."""
    if inp.copc:
        return None
    src = io.laz_append.layered_source(inp.path, target)
    try:
        if src is None or src.n_points != inp.count or not io.laz_append.in_channel_zero(src):
            return None
    except InputError:
        return None  # the chunk-by-chunk writer names the problem
    return src


def _append_output(src, inp: Input, target: str, ids, remap, maps, threads: int) -> None:
    """:func:`write_output` by :func:`overseg.io.laz_append.append_fields`: the ids (and
    levels) of the input's points, block by block into memory-mapped uint32 files next to
    the target (removed after), then added to the input's layers."""
    n = src.n_points
    with no_space(target), tempfile.TemporaryDirectory(
        dir=Path(target).parent, prefix=".overseg-ids-"
    ) as tmpdir:
        names = [f"superpoint_{lvl}" for lvl in range(len(maps or ()))] + ["superpoint"]
        fields = {k: np.lib.format.open_memmap(Path(tmpdir) / f"{k}.npy", "w+", np.uint32, (n,))
                  for k in names}
        for a in range(0, n, _BLOCK):
            b = min(n, a + _BLOCK)
            sp = np.asarray(ids[inp.base + a : inp.base + b])
            if (sp < 0).any():  # pragma: no cover - guarded by construction
                raise RuntimeError(f"overseg.tiles: {inp.path}: points without a superpoint")
            sp = np.asarray(sp, np.int64) if remap is None else remap[sp]
            fields["superpoint"][a:b] = sp
            for lvl, mp in enumerate(maps or ()):
                fields[f"superpoint_{lvl}"][a:b] = mp[sp]
        with io.atomic.atomic_path(target) as tmp:
            io.laz_append.append_fields(src, tmp, fields, threads=threads)
        del fields


def write_graphs(path: Path, graphs: list) -> None:
    """Write the superpoint graphs of a run to ``path``
    (atomically: :func:`~overseg.graph.save_graphs`)."""
    with no_space(path):
        save_graphs(path, graphs)  # atomic itself


def remove_scratch(state: Path) -> None:
    """Remove the scratch copy, the task results and the id file of a finished run."""
    for sub in ("points", "results", "ids.npy"):
        p = state / sub
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
