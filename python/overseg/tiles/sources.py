"""Point sources: what hands a task the points of a rectangle as a :class:`Batch`.

A batch holds xyz (n, 3) float64, ref (n,) int64 (the point's global index: position in the
input array, or file offset + index in the file) and features (n, C) float64 or None.
Batches come in increasing ref order. Sources: :class:`MemorySource` (an array held in
memory, cut per task and sent as data), :class:`overseg.tiles.lasfiles.SpillSource`
(per-tile scratch files of LAS/LAZ inputs, read by path) and
:class:`overseg.tiles.copc.CopcFiles` (spatial queries of COPC files);
:class:`AttributeSource` turns the raw fields of a file source into the attribute columns of
a rule fitted on the scan (:class:`overseg.attributes.AttributeNormaliser`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..attributes import AttributeNormaliser
from ..errors import InputError
from ..executors import Scatter
from .planning import Rect, cells_of, in_rect, tile_index

__all__ = [
    "Batch",
    "MemorySource",
    "AttributeSource",
    "feature_columns",
    "check_finite_features",
    "task_arg",
]


@dataclass
class Batch:
    """The points of one rectangle."""

    xyz: np.ndarray
    ref: np.ndarray
    feats: np.ndarray | None
    labels: np.ndarray | None = None  # semantic labels for the superpoint graph, when asked

    def select(self, mask: np.ndarray) -> Batch:
        return Batch(
            self.xyz[mask],
            self.ref[mask],
            None if self.feats is None else self.feats[mask],
            None if self.labels is None else self.labels[mask],
        )

    @staticmethod
    def empty(n_feats: int) -> Batch:
        return Batch(
            np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, n_feats)) if n_feats else None
        )

    @staticmethod
    def concat(parts: list[Batch], n_feats: int) -> Batch:
        if not parts:
            return Batch.empty(n_feats)
        has_labels = all(p.labels is not None for p in parts)
        b = Batch(
            np.concatenate([p.xyz for p in parts]),
            np.concatenate([p.ref for p in parts]),
            None if n_feats == 0 else np.concatenate([p.feats for p in parts]),
            np.concatenate([p.labels for p in parts]) if has_labels else None,
        )
        order = np.argsort(b.ref, kind="stable")
        return b.select(order) if len(order) and (np.diff(b.ref) < 0).any() else b


class MemorySource:
    """Points held in memory, sorted by tile; ``subset()`` cuts what one task needs."""

    #: a task gets its subset as data (Dask: scattered), not a path to read
    in_memory = True

    def __init__(
        self,
        xyz: np.ndarray,
        feats: np.ndarray | None,
        tile_size: float,
        ref: np.ndarray | None = None,
        labels: np.ndarray | None = None,
    ):
        self.xyz, self.feats, self.tile_size, self.labels = xyz, feats, tile_size, labels
        self.ref = np.arange(len(xyz), dtype=np.int64) if ref is None else ref
        idx = tile_index(xyz[:, :2], tile_size)
        key = (idx[:, 1] << 32) + (idx[:, 0] & 0xFFFFFFFF) if len(xyz) else np.zeros(0, np.int64)
        self._order = np.argsort(key, kind="stable")
        sk = key[self._order]
        if len(sk):
            cuts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1], True])
        else:
            cuts = np.zeros(1, np.int64)
        self._spans = {}
        for a, b in zip(cuts[:-1], cuts[1:]):
            p = self._order[a]
            self._spans[(int(idx[p, 1]), int(idx[p, 0]))] = (int(a), int(b))

    def counts(self) -> dict[tuple[int, int], int]:
        return {k: b - a for k, (a, b) in self._spans.items()}

    def load(self, rect: Rect) -> Batch:
        spans = [s for c in cells_of(rect, self.tile_size) if (s := self._spans.get(c))]
        ids = [self._order[a:b] for a, b in spans]
        ids = np.sort(np.concatenate(ids)) if ids else np.zeros(0, np.int64)
        sel = ids[in_rect(self.xyz[ids], rect)]
        return Batch(
            self.xyz[sel],
            self.ref[sel],
            None if self.feats is None else self.feats[sel],
            None if self.labels is None else self.labels[sel],
        )

    def subset(self, rect: Rect) -> MemorySource:
        b = self.load(rect)
        return MemorySource(b.xyz, b.feats, self.tile_size, b.ref, b.labels)

    @property
    def n_feats(self) -> int:
        return 0 if self.feats is None else self.feats.shape[1]


@dataclass
class AttributeSource:
    """A file source whose feature columns are raw fields (``fields``, one column each, as
    read), handed out as the columns of ``rule`` (fitted once on the scan, applied per batch:
    each point gets the columns it would get in the whole scan). The rule is a few hundred
    bytes: every task gets it with the source."""

    inner: Any
    fields: tuple[str, ...]
    rule: AttributeNormaliser

    @property
    def in_memory(self) -> bool:
        return self.inner.in_memory

    @property
    def n_feats(self) -> int:
        return len(self.rule.names)

    def load(self, rect: Rect) -> Batch:
        b = self.inner.load(rect)
        raw = b.feats if b.feats is not None else np.zeros((len(b.ref), len(self.fields)))
        cols = self.rule.apply(fields_table(raw, self.fields))
        b.feats = cols.astype(np.float64) if cols.shape[1] else None
        return b

    def subset(self, rect: Rect) -> AttributeSource:
        return AttributeSource(self.inner.subset(rect), self.fields, self.rule)


def fields_table(raw: np.ndarray, fields: Sequence[str]) -> dict[str, np.ndarray]:
    """The (n, F) raw columns as a dict of fields (point_source_id as integers: flight-line ids)."""
    table = {f: raw[:, i] for i, f in enumerate(fields)}
    for f in fields:
        if f.lower() == "point_source_id":
            table[f] = table[f].astype(np.int64)
    return table


def feature_columns(points, names: Sequence[str]) -> np.ndarray | None:
    """The named per-point dimensions of a laspy point record as float64 feature columns."""
    if not names:
        return None
    cols = [np.asarray(points[n], np.float64).reshape(len(points), -1) for n in names]
    return np.concatenate(cols, axis=1)


def check_finite_features(
    feats: np.ndarray | None, names: Sequence[str], path: str, index: np.ndarray
) -> None:
    """InputError naming the file, the feature and the point (its index in the file) when a
    feature value is NaN or infinite (``index``: the file index of every row)."""
    if feats is None:
        return
    bad = ~np.isfinite(feats)
    if not bad.any():
        return
    row, col = (int(v[0]) for v in np.nonzero(bad))
    # a multi-value dimension gives several columns: then name the column
    name = repr(names[col]) if len(names) == feats.shape[1] else f"column {col}"
    raise InputError(
        f"{path}: feature {name} of point {int(index[row])} is {feats[row, col]} "
        "(features must be finite)"
    )


def task_arg(src):
    """A task's source argument: an in-memory subset travels as data (Dask: scattered once),
    a file source as itself (the task reads by path)."""
    return Scatter(src) if src.in_memory else src
