"""COPC inputs: read by spatial queries of their octree, no scratch copy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import lasfiles
from .lasfiles import Input
from .planning import Rect, cells_of, in_rect
from .sources import Batch, check_finite_features, feature_columns

__all__ = ["CopcSource", "CopcFiles", "copc_cells", "node_starts"]


@dataclass
class CopcSource:
    """A COPC file read by spatial queries of its octree; refs are indices in file order."""

    path: str
    base: int
    feature_names: tuple = ()
    labels: bool = False  # carry the mapped classification (for the superpoint graph)

    @property
    def n_feats(self) -> int:
        return len(self.feature_names)

    def load(self, rect: Rect) -> Batch:
        import laspy
        from laspy import copc

        with laspy.CopcReader.open(self.path) as reader:
            starts = node_starts(reader)
            lo, hi = np.array([rect[0], rect[1]]), np.array([rect[2], rect[3]])
            bounds = copc.Bounds(mins=lo, maxs=hi).ensure_3d(reader.header.mins, reader.header.maxs)
            nodes = copc.load_octree_for_query(
                reader.source, reader.copc_info, reader.root_page, query_bounds=bounds
            )
            nodes = sorted((n for n in nodes if n.point_count > 0), key=lambda n: n.offset)
            if not nodes:
                empty = Batch.empty(self.n_feats)
                empty.labels = np.zeros(0, np.int64) if self.labels else None
                return empty
            # the points come back node after node in offset order (the file's point order);
            # laspy has no public call that reads a list of nodes
            pts = reader._fetch_and_decompress_points_of_nodes(nodes)  # noqa: SLF001
            ref = (
                np.concatenate(
                    [np.arange(starts[n.offset], starts[n.offset] + n.point_count) for n in nodes]
                )
                + self.base
            )
            labels = lasfiles.chunk_labels(pts, reader.header) if self.labels else None
        xyz = np.stack(
            [
                np.asarray(pts.x, np.float64),
                np.asarray(pts.y, np.float64),
                np.asarray(pts.z, np.float64),
            ],
            axis=1,
        )
        feats = feature_columns(pts, self.feature_names)
        check_finite_features(feats, self.feature_names, self.path, ref - self.base)
        b = Batch(xyz, ref.astype(np.int64), feats, labels)
        return b.select(in_rect(xyz, rect))

    def subset(self, rect: Rect) -> CopcSource:
        return self


def node_starts(reader) -> dict[int, int]:
    """Offset of every octree node's chunk -> index of its first point in file order."""
    from laspy import copc

    nodes = copc.load_octree_for_query(reader.source, reader.copc_info, reader.root_page)
    nodes = sorted((n for n in nodes if n.point_count > 0), key=lambda n: n.offset)
    counts = np.array([n.point_count for n in nodes], np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(nodes) else np.zeros(0, np.int64)
    return {n.offset: int(s) for n, s in zip(nodes, first)}


def copc_cells(inp: Input, ts: float, counts: dict, files: dict, file_no: int) -> None:
    """The tiles of a COPC file's header bounds (a task finds its own points by query; tiles
    that turn out empty cost one octree lookup and yield nothing)."""
    for cell in cells_of((inp.mins[0], inp.mins[1], inp.maxs[0], inp.maxs[1]), ts):
        counts[cell] = counts.get(cell, 0) + 1
        files.setdefault(cell, []).append(file_no)


@dataclass
class CopcFiles:
    """Several COPC inputs as one source: a rectangle queries every file it overlaps."""

    sources: list  # (CopcSource, header mins, header maxs)
    n_feats: int
    in_memory = False

    def load(self, rect: Rect) -> Batch:
        parts = [
            s.load(rect)
            for s, lo, hi in self.sources
            if lo[0] < rect[2] and hi[0] >= rect[0] and lo[1] < rect[3] and hi[1] >= rect[1]
        ]
        return Batch.concat(parts, self.n_feats)

    def subset(self, rect: Rect) -> CopcFiles:
        return self
