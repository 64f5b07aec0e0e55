"""
A folder of tiles on a Dask cluster
===================================

Four adjacent LAZ tiles are one scan: :func:`overseg.tiles.segment_files` streams them tile by
tile on a Dask ``LocalCluster``, with halos and border windows that take points from the
neighbouring files, so superpoints cross the file borders and their ids are unique over all
outputs. (The same runs on a remote cluster: pass its ``distributed.Client`` or
``"tcp://HOST:8786"``.)
"""

# %%
# Four tiles of one scene
# -----------------------
# One synthetic scene cut into four 30 m files along x = 30 m and y = 30 m.
import tempfile
from pathlib import Path

import numpy as np
import overseg
from overseg import synthetic
from overseg.render import render_figure
from overseg.tiles import segment_files

work = Path(tempfile.mkdtemp(prefix="overseg-example-"))
tiles = work / "tiles"
tiles.mkdir()
scene = synthetic.generate_scene("urban", n_points=60_000, seed=5, extent=(60.0, 60.0))
local = scene.xyz - scene.xyz.min(axis=0)
quadrant = (local[:, 0] >= 30).astype(int) + 2 * (local[:, 1] >= 30).astype(int)
for q in range(4):
    overseg.save(tiles / f"tile_{q}.laz", scene.subset(quadrant == q))
print(sorted(p.name for p in tiles.iterdir()))

# %%
# Segment the folder on a LocalCluster
# ------------------------------------
# Two workers with one thread each; 30 m tiles of work (one per file here) with a 3 m halo.
# ``n_superpoints`` is the total over all files. The cluster runs its workers as threads of
# this process (``processes=False``), which keeps the example self-contained; with worker
# processes (the default), run the script under ``if __name__ == "__main__":``.
from distributed import Client, LocalCluster  # noqa: E402

with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                  dashboard_address=":0") as cluster, Client(cluster) as client:
    report = segment_files(sorted(tiles.glob("*.laz")), work / "out", 500,
                           tile_size=30.0, halo=3.0, scheduler=client)
print(f"{report.n_points:,} points in {len(report.outputs)} files -> "
      f"{report.n_superpoints} superpoints; errors: {report.errors or 'none'}")

# %%
# One scan, four files
# --------------------
# Read the outputs back: the ids are global, and superpoints cross the file borders.
parts = [overseg.load(work / "out" / f"tile_{q}.laz") for q in range(4)]
xyz = np.concatenate([p.xyz for p in parts])
ids = np.concatenate([p.attributes["superpoint"] for p in parts]).astype(np.int64)
files = np.concatenate([np.full(len(p.xyz), q) for q, p in enumerate(parts)])
shared = [s for s in np.unique(ids) if len(np.unique(files[ids == s])) > 1]
print(f"{len(np.unique(ids))} superpoints, {len(shared)} of them in more than one file")
picture = work / "folder.png"
render_figure(xyz, ids, title="four LAZ tiles segmented as one scan", path=picture, threads=1)
