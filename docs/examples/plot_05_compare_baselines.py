"""
Compare with the baselines
==========================

overseg against a regular grid, VCCS and SPG on one labeled scene, the way Table 2 of the
paper compares them: every method's own knob is bisected until its count is within 5 % of
the target, and all are scored with the same protocol (one sample per 0.05 m voxel, directed
k = 20 edges, tolerance 1). :func:`overseg.evaluate.evaluate` is what ``overseg evaluate``
runs; :func:`overseg.baselines.run` runs one baseline.
"""

# %%
# Score every method at two counts
# --------------------------------
import tempfile
from pathlib import Path

import numpy as np
from overseg import baselines, synthetic
from overseg.evaluate import evaluate, plot_curves, to_markdown
from overseg.render import render_figure

work = Path(tempfile.mkdtemp(prefix="overseg-example-"))
methods = ["overseg-geometric", "grid", "vccs", "spg"]
result = evaluate(["synthetic:urban:25000:21"], methods, [150, 400], label_field="labels",
                  label_map="synthetic", threads=1)
for row in result["summary"]:
    print(f"{row['method']:18s} target {row['target']:4d}: {row['mean_superpoints']:6.0f} "
          f"superpoints  OOA {row['ooa']:6.2f}  BR {row['br']:6.2f}  BP {row['bp']:6.2f}")

# %%
# The same as the Markdown table ``overseg evaluate --markdown`` writes:
print(to_markdown(result, per_scene=False))

# %%
# Curves over the count
# ---------------------
# ``overseg evaluate --curves`` draws this: one panel per metric, one line per method.
curves = work / "curves.png"
plot_curves(result, str(curves))

# %%
# What the partitions look like
# -----------------------------
# The error maps show where each method's superpoints straddle two classes.
scene = synthetic.generate_scene("urban", n_points=25_000, seed=21)
grid = baselines.run("grid", scene.xyz, 150, threads=1)
print(f"grid: {grid.count} cells ({grid.knob_name} = {grid.knob:.2f} m)")
grid_picture = work / "grid.png"
render_figure(scene.xyz, grid.labels, scene.labels, title="regular grid, 150 cells",
              path=grid_picture, threads=1)
spg = baselines.run("spg", scene.xyz, 150, threads=1)
spg_picture = work / "spg.png"
render_figure(scene.xyz, spg.labels, scene.labels, title="SPG partition, 150 superpoints",
              path=spg_picture, threads=1)
assert np.all(spg.labels >= 0)
