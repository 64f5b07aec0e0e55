"""
Train the hybrid encoder on a tiny dataset
==========================================

The whole distillation recipe at toy size: build a dataset from labeled scenes (blocks, BEV
images, a 2D teacher's masks lifted to the points and refined by label and connectivity),
train the hybrid descriptor on it, and segment a scene it has not seen with the checkpoint.
Both steps are the ``overseg build-dataset`` and ``overseg train`` commands, called here
through :func:`overseg.cli.main` (the same as typing them in a shell). A real run uses real
scans, 30 epochs and ``--val-files`` (see :doc:`/guide/training`).
"""

# %%
# A dataset from two synthetic scenes
# -----------------------------------
# ``synthetic:KIND:N_POINTS:SEED`` scenes stand in for labeled scans; 25 m blocks, the offline
# classical teacher, serial execution.
import json
import tempfile
from pathlib import Path

import numpy as np
import overseg
from overseg import synthetic
from overseg.cli import main as overseg_cli
from overseg.protocol import evaluate_partition
from overseg.render import render_figure

work = Path(tempfile.mkdtemp(prefix="overseg-example-"))
ds = work / "ds"
overseg_cli(["build-dataset", "synthetic:urban:60000:1", "synthetic:urban:60000:2",
             "-o", str(ds), "--block-size", "25", "--scheduler", "serial", "--threads", "1",
             "-q"])
manifest = json.loads((ds / "manifest.json").read_text())
print("manifest:", ", ".join(sorted(manifest)))

# %%
# Train
# -----
# Three epochs of the hybrid MLP (18 -> 32 -> 32 -> 8) with the paper's loss; ``last.pt`` is
# written every epoch and can be resumed with ``--resume``.
run = work / "run"
overseg_cli(["train", str(ds), "-o", str(run), "--backbone", "hybrid", "--epochs", "3",
             "--batch-size", "4", "--max-voxels", "512", "--threads", "1", "--quiet"])
print(sorted(p.name for p in run.iterdir()))

# %%
# Segment an unseen scene with the checkpoint
# -------------------------------------------
# ``model=`` takes the checkpoint path; the geometric default is the baseline. On a toy
# dataset the two are close: the point is the recipe, not the score.
test = synthetic.generate_scene("urban", n_points=40_000, seed=9)
for name, model in [("geometric", None), ("trained", str(run / "last.pt"))]:
    ids = overseg.segment(test.xyz, 300, model=model, threads=1)
    m = evaluate_partition(test.xyz, test.labels, ids, threads=1)  # the paper's protocol
    print(f"{name:9s}: {m['n_superpoints']} superpoints, OOA {m['ooa']:.2f}, "
          f"BR {m['br']:.2f}, BP {m['bp']:.2f}")
picture = work / "trained.png"
render_figure(test.xyz, ids, test.labels, title="hybrid encoder trained for 3 epochs",
              path=picture, threads=1)
assert np.all(ids >= 0)
