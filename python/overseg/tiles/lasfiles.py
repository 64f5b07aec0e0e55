"""LAS/LAZ inputs: finding them (:func:`expand_inputs`), opening their headers, and the
planning pass that streams every input once into per-(file, tile) scratch files of records
(:class:`SpillSource`), which the tasks then read by path."""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import las
from ..validation import as_list
from .outdir import no_space
from .planning import Rect, cells_of, in_rect, tile_index
from .sources import Batch, check_finite_features, feature_columns

__all__ = [
    "LAS_SUFFIXES",
    "Input",
    "expand_inputs",
    "output_name",
    "open_input",
    "las_reader",
    "chunk_xyz_feats",
    "chunk_labels",
    "record_dtype",
    "SpillSource",
    "spill",
    "first_points",
    "ATTRIBUTE_SAMPLE",
    "AttributeSample",
    "sample_file",
]

LAS_SUFFIXES = (".las", ".laz")
#: points of a streamed scan the attribute rule is fitted on (every k-th point by global index;
#: a scan of at most this many points is fitted on all of them: the in-memory fit exactly)
ATTRIBUTE_SAMPLE = 2_000_000


def expand_inputs(inputs: Any) -> list[Path]:
    """A file, a folder (its .las/.laz files), a glob pattern or a list of those -> sorted
    paths (each once). A name that exists is that file or folder, also when it holds glob
    characters (``a[1].laz``); only a name that does not exist is a pattern."""
    what = "file paths, a folder or a glob pattern"
    items = [inputs] if isinstance(inputs, (str, os.PathLike)) else as_list(inputs, "inputs", what)
    out: list[Path] = []
    for item in items:
        if not isinstance(item, (str, os.PathLike)):
            raise InputError(
                "inputs: expected file paths, a folder or a glob pattern, "
                f"got {type(item).__name__}"
            )
        p = Path(item)
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.is_file() and q.suffix.lower() in LAS_SUFFIXES
            )
            if not found:
                raise InputError(f"{p}: folder holds no .las or .laz file")
            out.extend(found)
        elif not p.exists() and any(ch in str(item) for ch in "*?["):  # a path is a path
            found = sorted(
                Path(q) for q in glob.glob(str(item)) if Path(q).suffix.lower() in LAS_SUFFIXES
            )
            if not found:
                raise InputError(f"{item}: no .las or .laz file matches")
            out.extend(found)
        else:
            out.append(p)  # missing files are reported per file later
    seen, unique = set(), []
    for p in out:
        key = os.path.abspath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    if not unique:
        raise InputError("inputs: no input file given")
    return unique


def output_name(p: Path) -> str:
    """The file name of an input's output."""
    name = p.name
    if name.lower().endswith(".copc.laz"):
        return name[: -len(".copc.laz")] + ".laz"  # the output is plain LAZ
    return name


@dataclass
class Input:
    """One readable input of a streamed run."""

    path: str
    base: int  # ref of its first point
    count: int
    copc: bool
    mins: tuple
    maxs: tuple


def las_reader(path: str | os.PathLike):
    """A laspy reader of ``path`` with overseg's LAZ backend."""
    import laspy

    return laspy.open(str(path), laz_backend=las.laz_backend())


def open_input(p: Path) -> tuple[Any, bool]:
    """The laspy header of an input and whether it is COPC; InputError naming the file if not."""
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a LAS/LAZ file")
    if p.suffix.lower() not in LAS_SUFFIXES:
        raise InputError(
            f"{p}: segment_files reads .las/.laz files, got {p.suffix or 'no extension'!r}"
        )
    las.check_las_file(p)
    try:
        with las_reader(p) as r:
            header = r.header
    except Exception as exc:  # noqa: BLE001 - every backend error names the file
        raise InputError(f"{p}: cannot read as LAS ({type(exc).__name__}: {exc})") from None
    copc = any(getattr(v, "user_id", "") == "copc" for v in header.vlrs)
    return header, copc


def chunk_xyz_feats(
    las_points, header, names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray | None]:
    """Coordinates (float64, scaled) and feature columns of a chunk of LAS points."""
    xyz = np.empty((len(las_points), 3), np.float64)
    for i, c in enumerate("XYZ"):
        xyz[:, i] = np.asarray(las_points[c], np.float64) * float(header.scales[i]) + float(
            header.offsets[i]
        )
    return xyz, feature_columns(las_points, names)


def chunk_labels(las_points, header) -> np.ndarray:
    """Semantic labels of a chunk for the superpoint graph: the LAS classification mapped
    with the ``asprs-default`` map (what ``overseg segment --graph`` uses untiled)."""
    from .. import labelmaps

    if "classification" not in header.point_format.dimension_names:
        return np.full(len(las_points), -1, np.int64)
    raw = np.asarray(las_points["classification"])
    return np.asarray(labelmaps.get("asprs-default").apply(raw), np.int64)


def record_dtype(n_feats: int, labels: bool = False) -> np.dtype:
    """One scratch record: coordinates, point index, features, label."""
    fields = [("xyz", "<f8", (3,)), ("ref", "<i8")]
    if n_feats:
        fields.append(("feats", "<f8", (n_feats,)))
    if labels:
        fields.append(("label", "<i8"))
    return np.dtype(fields)


@dataclass
class SpillSource:
    """Per-(file, tile) scratch files of records written by the planning pass; read by path."""

    folder: str
    tile_size: float
    n_feats: int
    files: dict = field(default_factory=dict)  # (iy, ix) -> [input numbers with points there]
    labels: bool = False  # records carry a semantic label (for the superpoint graph)
    in_memory = False

    def path(self, file_no: int, cell: tuple[int, int]) -> str:
        return os.path.join(self.folder, f"f{file_no}_y{cell[0]}_x{cell[1]}.bin")

    def load(self, rect: Rect) -> Batch:
        dt = record_dtype(self.n_feats, self.labels)
        parts = []
        for cell in cells_of(rect, self.tile_size):
            for f in self.files.get(cell, ()):
                rec = np.fromfile(self.path(f, cell), dtype=dt)
                b = Batch(
                    rec["xyz"],
                    rec["ref"],
                    rec["feats"] if self.n_feats else None,
                    rec["label"] if self.labels else None,
                )
                parts.append(b.select(in_rect(b.xyz, rect)))
        return Batch.concat(parts, self.n_feats)

    def subset(self, rect: Rect) -> SpillSource:
        return self


def _reading(path: str, fn, *args):
    """``fn(*args)``; an error of the LAS reader becomes an InputError naming the input."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - every backend error names the file
        raise InputError(f"{path}: cannot read as LAS ({type(exc).__name__}: {exc})") from None


class AttributeSample:
    """A deterministic subsample of a streamed scan's points and raw fields for the fit of the
    attribute rule (:func:`overseg.attributes.fit_attributes`): every ``stride``-th point by
    global index, ``stride = ceil(n_total / cap)`` (1 for a scan of at most ``cap`` points),
    gathered during the planning pass. xyz and ``len(fields)`` float64 columns per point:
    ``cap`` = 2 million points with 7 fields is 160 MB at most."""

    def __init__(self, n_total: int, fields: Sequence[str], cap: int | None = None):
        cap = ATTRIBUTE_SAMPLE if cap is None else cap
        self.stride = max(1, -(-int(n_total) // int(cap)))
        self.fields = tuple(fields)
        self.parts: dict[int, list] = {}

    def add(self, file_no: int, first: int, xyz: np.ndarray, feats: np.ndarray | None) -> None:
        """The chunk of ``file_no`` whose first point has global index ``first``."""
        keep = (first + np.arange(len(xyz))) % self.stride == 0
        raw = feats[keep] if feats is not None else np.zeros((int(keep.sum()), 0))
        self.parts.setdefault(file_no, []).append((xyz[keep], raw))

    def drop(self, file_no: int) -> None:
        """Forget an input that failed (it is not part of the scan)."""
        self.parts.pop(file_no, None)

    def cloud(self):
        """The sample as a PointCloud whose attributes are the raw fields."""
        from ..io import PointCloud
        from .sources import fields_table

        parts = [p for no in sorted(self.parts) for p in self.parts[no]]
        xyz = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, 3))
        raw = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, len(self.fields)))
        return PointCloud(np.ascontiguousarray(xyz), fields_table(raw, self.fields))


def sample_file(inp: Input, file_no: int, names, chunk_size: int, sample: AttributeSample) -> None:
    """The attribute sample of an input that is not spilled (COPC): one sequential read in
    file order (the order of the refs of :class:`overseg.tiles.copc.CopcSource`)."""
    try:
        with _reading(inp.path, las_reader, inp.path) as reader:
            for start, _, xyz, feats in _read_chunks(inp, reader, names, chunk_size):
                sample.add(file_no, inp.base + start, xyz, feats)
    except BaseException:
        sample.drop(file_no)
        raise


def _read_chunks(inp: Input, reader, names, chunk_size: int):
    """(first index in the file, LAS points, xyz, checked feature columns) per chunk."""
    start = 0
    chunks = reader.chunk_iterator(int(chunk_size))
    while (pts := _reading(inp.path, next, chunks, None)) is not None:
        xyz, feats = chunk_xyz_feats(pts, reader.header, names)
        check_finite_features(feats, names, inp.path, np.arange(start, start + len(pts)))
        yield start, pts, xyz, feats
        start += len(pts)


def spill(
    inp: Input,
    file_no: int,
    source: SpillSource,
    ts: float,
    names,
    chunk_size: int,
    counts: dict,
    sample: AttributeSample | None = None,
) -> None:
    """Stream one input into its per-tile scratch files (its own: a failure removes only
    them), adding its points to ``sample`` (the attribute fit's) on the way. A failure to
    read the input is an InputError naming it; a failure to write the scratch files (a full
    disk) is raised as the OSError it is."""
    dt = record_dtype(source.n_feats, source.labels)
    mine: dict = {}
    written: set = set()
    try:
        with _reading(inp.path, las_reader, inp.path) as reader:
            seen = 0
            for start, pts, xyz, feats in _read_chunks(inp, reader, names, chunk_size):
                seen = start + len(pts)
                if sample is not None:
                    sample.add(file_no, inp.base + start, xyz, feats)
                labels = chunk_labels(pts, reader.header) if source.labels else None
                idx = tile_index(xyz[:, :2], ts)
                key = (idx[:, 1] << 32) + (idx[:, 0] & 0xFFFFFFFF)
                order = np.argsort(key, kind="stable")
                sk = key[order]
                cuts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1], True])
                for a, b in zip(cuts[:-1], cuts[1:]):
                    sel = order[a:b]
                    cell = (int(idx[sel[0], 1]), int(idx[sel[0], 0]))
                    rec = np.empty(len(sel), dt)
                    rec["xyz"] = xyz[sel]
                    rec["ref"] = inp.base + start + sel
                    if source.n_feats:
                        rec["feats"] = feats[sel]
                    if source.labels:
                        rec["label"] = labels[sel]
                    path = source.path(file_no, cell)
                    written.add(path)
                    with no_space(path), open(path, "ab") as f:
                        rec.tofile(f)
                    mine[cell] = mine.get(cell, 0) + len(sel)
        if seen != inp.count:
            raise InputError(
                f"{inp.path}: truncated file: {seen} of {inp.count} points could be read"
            )
    except BaseException:
        if sample is not None:
            sample.drop(file_no)
        for path in written:
            try:
                os.unlink(path)
            except OSError:
                pass
        raise
    for cell, c in mine.items():
        counts[cell] = counts.get(cell, 0) + c
        source.files.setdefault(cell, []).append(file_no)


def first_points(inp: Input, limit: int) -> np.ndarray:
    """Full-density points of one input to choose the voxel size from: its first ``limit``
    points (COPC: its densest node)."""
    import laspy

    if inp.copc:
        from laspy import copc

        with laspy.CopcReader.open(inp.path) as reader:
            nodes = copc.load_octree_for_query(reader.source, reader.copc_info, reader.root_page)
            deepest = max(n.key.level for n in nodes)
            node = max((n for n in nodes if n.key.level == deepest), key=lambda n: n.point_count)
            pts = reader.query(copc.Bounds(mins=node.bounds.mins[:2], maxs=node.bounds.maxs[:2]))
            xyz = np.stack([np.asarray(pts.x), np.asarray(pts.y), np.asarray(pts.z)], axis=1)
            return xyz.astype(np.float64)
    with _reading(inp.path, las_reader, inp.path) as reader:
        for pts in reader.chunk_iterator(int(limit)):
            return chunk_xyz_feats(pts, reader.header, ())[0]
    return np.zeros((0, 3))
