"""Region post-processing on a graph: constant-label components and merging of small
regions (``cpp/bindings/regions.cpp``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _core
from ..validation import (
    as_edges,
    as_index_array,
    check_count,
    check_threads,
)
from .common import call

__all__ = [
    "split_components",
    "merge_small",
]


def _region_inputs(edges: Any, region: Any, label: Any):
    reg = as_index_array(region, "region", low=-1)
    n = len(reg)
    lab = as_index_array(label, "label", length=n)
    e = as_edges(edges, "edges", n_nodes=n)
    return e, reg, lab


def split_components(edges: Any, region: Any, label: Any, *, threads: int = 0) -> np.ndarray:
    """Split regions into connected pieces of constant label.

    Two nodes end up in the same output region when a path of edges joins them whose
    every node has their region and their label. Union-find, O(E + N).

    Parameters
    ----------
    edges : (E, 2) integer array
        Undirected graph edges (node ids in [0, N)); direction, duplicates and self-loops
        do not matter.
    region : (N,) integer array
        Input region id per node (any non-negative values), -1 = no region.
    label : (N,) integer array
        Semantic label per node; -1 is treated as a label value of its own.
    threads : int
        Worker threads, 0 = all cores (same result for any value).

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 numbered in order of each region's smallest node id; -1 where
        ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    threads = check_threads(threads)
    return call(_core.split_components, e, reg, lab, threads)


def merge_small(
    edges: Any, region: Any, label: Any, min_size: int, *, threads: int = 0
) -> np.ndarray:
    """Merge regions of fewer than ``min_size`` nodes into an adjacent region of the same label.

    Rule (deterministic): regions are first numbered by smallest member node; a region's
    label is the most frequent label of its nodes (ties -> smallest; -1 counts as a value).
    Two regions are adjacent when edges join them, and their connection is the number of
    such edges (duplicates count). Small regions are taken in ascending (size, id) order;
    each merges into the same-label adjacent region with the most connecting edges (ties:
    the larger region, then the smaller id), which keeps its id and grows, and is taken
    again later while still small. A small region with no same-label neighbour is kept.
    Runs until no small region can merge. O(E log E).

    Parameters
    ----------
    edges : (E, 2) integer array
        Graph edges, node ids in [0, N).
    region : (N,) integer array
        Region id per node (any non-negative values), -1 = none (never merged, stays -1).
    label : (N,) integer array
        Label per node.
    min_size : int
        Regions with fewer nodes than this are merged (>= 1; 1 changes nothing but the
        numbering).
    threads : int

    Returns
    -------
    (N,) int64
        Region ids 0..K-1 in order of smallest member node id; -1 where ``region`` is -1.
    """
    e, reg, lab = _region_inputs(edges, region, label)
    min_size = check_count(min_size, "min_size")
    threads = check_threads(threads)
    return call(_core.merge_small, e, reg, lab, int(min_size), threads)
