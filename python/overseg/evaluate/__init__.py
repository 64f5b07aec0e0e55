"""Fair comparison of oversegmentation methods: ``overseg evaluate`` and :func:`evaluate`.

Protocol (:mod:`overseg.protocol`, shared with the demo and the training validation):

1. Each scene is sampled to one point per ``grid`` voxel (0.05 m default, as SPCNet's
   evaluation): the sample is the **voxel mean** of its points' coordinates with the
   **majority label** of its points (:func:`overseg.protocol.sample`; the ``prune`` step of
   the SSP/SPCNet code does the same). Intensity and colour are voxel means.
2. Labels: a raw field (``classification`` by default) mapped by a label map
   (:mod:`overseg.labelmaps`, ``asprs-default`` by default); -1 = ignored.
3. Graph: ``ops.knn`` with k=20 over the samples, DIRECTED edges i->j for each neighbour j
   of i.
4. Every method runs on the sampled cloud. For fairness each method's own knob is bisected
   per scene until its superpoint count is within ``tolerance`` (5 %) of the target (the
   closest count seen is kept when that is impossible); the achieved count is reported.
   ``overseg``/``overseg-geometric`` (``overseg.segment`` with ``model="default"`` /
   ``model=None``) have the requested ``n_superpoints`` as their knob.
5. Metrics (:func:`overseg.protocol.score`: tolerance 1, ignored points excluded): OOA, BR,
   BP per scene, and micro-averaged over scenes by summing the raw counts (correct/total,
   recalled/GT transitions, correct/predicted transitions).

Scenes: file paths (any format :func:`overseg.io.read` reads), :class:`overseg.io.PointCloud`
objects, or ``synthetic:KIND[:N_POINTS[:SEED]]`` (``overseg.synthetic.generate_scene``; its
``labels`` are used with the ``synthetic`` label map).

Modules: :mod:`~overseg.evaluate.scenes` (scene preparation), :mod:`~overseg.evaluate.runs`
(method runs, per-scene scores, the :func:`evaluate` driver), :mod:`~overseg.evaluate.tables`
(micro-averages, markdown, JSON), :mod:`~overseg.evaluate.plots` (curves, Figure 3),
:mod:`~overseg.evaluate.consistency` (Figure 4) and :mod:`~overseg.evaluate.heldout` (the
held-back validation at fixed counts and at a fixed superpoint size).
"""

from __future__ import annotations

from .consistency import block_ids, feature_consistency, plot_consistency
from .heldout import (
    GROUND_CELL,
    HELDOUT_AREAS,
    HELDOUT_COUNTS,
    evaluate_heldout,
    heldout_markdown,
    heldout_settings,
    occupied_ground_area,
    superpoints_for_area,
)
from .plots import plot_curves, render_figures
from .runs import (
    COUNT_TOLERANCE,
    DEFAULT_METHODS,
    METHODS,
    count_superpoints,
    evaluate,
    evaluate_nested,
    evaluate_scene,
    run_method,
    scene_metrics,
)
from .scenes import EvalScene, prepare_scene
from .tables import NESTED_SUFFIX, RAW_COUNTS, nesting_cost, summarize, to_markdown, write_json

__all__ = [
    "METHODS",
    "DEFAULT_METHODS",
    "COUNT_TOLERANCE",
    "NESTED_SUFFIX",
    "RAW_COUNTS",
    "EvalScene",
    "prepare_scene",
    "run_method",
    "scene_metrics",
    "count_superpoints",
    "evaluate_scene",
    "evaluate_nested",
    "nesting_cost",
    "evaluate",
    "summarize",
    "to_markdown",
    "write_json",
    "plot_curves",
    "render_figures",
    "feature_consistency",
    "block_ids",
    "plot_consistency",
    "HELDOUT_COUNTS",
    "HELDOUT_AREAS",
    "GROUND_CELL",
    "occupied_ground_area",
    "superpoints_for_area",
    "heldout_settings",
    "evaluate_heldout",
    "heldout_markdown",
]
