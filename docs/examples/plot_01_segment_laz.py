"""
Segment a LAZ file and write it back
====================================

Read a LAZ tile, cut it into superpoints, write it back with a ``superpoint`` extra dimension
next to every original attribute, and draw the result. The tile is made on the fly from a
labeled synthetic urban scene (:func:`overseg.synthetic.generate_scene`), so the example runs
anywhere.
"""

# %%
# A LAZ tile to work on
# ---------------------
# 60,000 points of a synthetic airborne scan at UTM-like coordinates, with an ASPRS
# ``classification`` field, written with :func:`overseg.save`.
import tempfile
from pathlib import Path

import numpy as np
import overseg
from overseg import synthetic

work = Path(tempfile.mkdtemp(prefix="overseg-example-"))
scene = synthetic.generate_scene("urban", n_points=60_000, seed=3, utm_offset=True)
overseg.save(work / "tile.laz", scene)
print(sorted(scene.attributes))

# %%
# Segment it
# ----------
# :func:`overseg.load` reads every dimension; :func:`overseg.segment` returns one id per
# point. ``return_details=True`` gives the :class:`overseg.Segmentation` with the sizes,
# centroids and timings.
cloud = overseg.load(work / "tile.laz", labels="classification")
seg = overseg.segment(cloud, n_superpoints=400, return_details=True, threads=1)
print(f"{len(cloud.xyz):,} points -> {seg.n_superpoints} superpoints "
      f"({seg.voxel_size:g} m voxels) in {seg.timings['total']:.2f} s")
print("largest superpoints (points):", np.sort(seg.sizes)[-5:])

# %%
# Write it back
# -------------
# The output keeps the input's header (scale, offset, point format, CRS) and every attribute,
# and adds ``superpoint`` as a uint32 extra dimension.
overseg.save(work / "tile_sp.laz", cloud, seg.labels)
back = overseg.load(work / "tile_sp.laz")
assert np.array_equal(back.attributes["superpoint"], seg.labels)
assert np.array_equal(back.attributes["intensity"], cloud.attributes["intensity"])
print("fields written:", sorted(back.attributes))

# %%
# Look at it
# ----------
# :func:`overseg.render.render_figure` is the picture ``overseg segment --picture`` and
# ``overseg render`` write: superpoints on the left, and, because the cloud has labels, the
# error map on the right (red: a point whose class differs from its superpoint's majority).
from overseg.labelmaps import get as label_map  # noqa: E402
from overseg.render import render_figure  # noqa: E402

classes = label_map("asprs-default").apply(cloud.labels)
picture = work / "tile.png"
render_figure(cloud.xyz, seg.labels, classes, title="tile_sp.laz", path=picture, threads=1)
