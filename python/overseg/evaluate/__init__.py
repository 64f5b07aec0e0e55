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

# ruff: noqa: F403 - the package re-exports each module's __all__ (as asyncio does)
from . import consistency, heldout, plots, runs, scenes, tables
from .consistency import *
from .heldout import *
from .plots import *
from .runs import *
from .scenes import *
from .tables import *

__all__ = [
    *runs.__all__,
    *tables.__all__,
    *scenes.__all__,
    *plots.__all__,
    *consistency.__all__,
    *heldout.__all__,
]
