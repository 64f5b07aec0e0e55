"""Writing a streamed run: the per-point id file of the driver (memory-mapped, 4 or 8 bytes
a point), the outputs (every input streamed again and written chunk by chunk in its point
order with every attribute plus the superpoint fields, to a temporary name renamed at the
end) and the superpoint graph file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .. import io
from ..errors import InputError
from ..graph import save_graphs
from .lasfiles import Input
from .outdir import no_space

__all__ = ["compact_ids", "write_output", "write_graphs", "remove_scratch"]

_BLOCK = 1 << 22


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
) -> None:
    """Stream the input again and write it with its ids, chunk by chunk, in its point order
    (``remap``: compaction of the ids, None when already compact; ``maps``: per level, the
    id of every finest superpoint, written as ``superpoint_0``, ``superpoint_1``, ...)."""
    with no_space(target):
        writer = None
        start = inp.base
        try:
            for chunk in io.iter_chunks(inp.path, chunk_size):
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
        except BaseException:
            if writer is not None:
                writer.abort()
            raise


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
