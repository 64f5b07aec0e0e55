"""
Nested levels to a PyTorch Geometric graph
==========================================

Three nested levels from one clustering pass, the superpoint graph of each level, and the
finest graph as a PyTorch Geometric ``Data`` — or, when ``torch_geometric`` is not installed,
as the plain tensors a ``Data`` would hold (``x``, ``edge_index``, ``edge_attr``, ``pos``,
``y``). Then one round of message passing on it in plain torch.
"""

# %%
# Three levels at once
# --------------------
# A strictly decreasing list of counts gives a :class:`overseg.Hierarchy`: level ``l + 1`` is a
# union of level-``l`` superpoints.
import importlib.util
import tempfile
from pathlib import Path

import numpy as np
import overseg
import torch
from overseg import synthetic
from overseg.graph import graphs_from_details
from overseg.render import render_figure

work = Path(tempfile.mkdtemp(prefix="overseg-example-"))
cloud = synthetic.generate_scene("urban", n_points=40_000, seed=0)
h = overseg.segment(cloud.xyz, [600, 150, 40], return_details=True, threads=1)
for i, level in enumerate(h.levels):
    parents = "-" if level.parent is None else f"parents in level {i + 1}"
    print(f"level {i}: {level.n_superpoints} superpoints, {parents}")

# every level-0 superpoint lies inside one level-1 superpoint
fine, coarse = h.levels[0].labels, h.levels[1].labels
assert np.array_equal(h.levels[0].parent[fine], coarse)

# %%
# The levels, finest and coarsest
# -------------------------------
finest = work / "level0.png"
render_figure(cloud.xyz, h.levels[0].labels, cloud.labels, title="level 0", path=finest,
              threads=1)
coarsest = work / "level2.png"
render_figure(cloud.xyz, h.levels[2].labels, cloud.labels, title="level 2", path=coarsest,
              threads=1)

# %%
# The superpoint graph of each level
# ----------------------------------
# Per superpoint: centroid, size, extent, eigen-features, normal, attribute means and the
# majority label; per directed edge: boundary size, offsets, size ratio, normal angle.
graphs = graphs_from_details(h, cloud.xyz, labels=cloud.labels)
g = graphs[0]
x_np, node_names = g.node_features()
e_np, edge_names = g.edge_features()
print(f"{len(graphs)} graphs; level 0: {x_np.shape[0]} nodes x {x_np.shape[1]} features, "
      f"{e_np.shape[0]} directed edges x {e_np.shape[1]} features")
print("node features:", ", ".join(node_names))

# %%
# As PyTorch Geometric ``Data`` (or its tensors)
# ----------------------------------------------
if importlib.util.find_spec("torch_geometric") is not None:
    data = g.to_pyg()
    x, edge_index, edge_attr, y = data.x, data.edge_index, data.edge_attr, data.y
    print(data)
else:  # the same tensors, without torch_geometric
    x = torch.from_numpy(x_np)
    edge_index = torch.from_numpy(np.asarray(g.edge_index, dtype=np.int64))
    edge_attr = torch.from_numpy(e_np)
    y = torch.from_numpy(np.asarray(g.majority_label, dtype=np.int64))
    print("torch_geometric is not installed; Data(x, edge_index, edge_attr, y) would hold:")
    for name, t in [("x", x), ("edge_index", edge_index), ("edge_attr", edge_attr), ("y", y)]:
        print(f"  {name}: {tuple(t.shape)} {t.dtype}")

# %%
# One round of message passing
# ----------------------------
# A mean over incoming edges, conditioned on the edge features, then a per-superpoint
# classifier of the majority label, trained for a few steps.
torch.manual_seed(0)
x = (x - x.mean(0)) / (x.std(0) + 1e-6)
src, dst = edge_index
n_classes = int(y.max()) + 1
embed = torch.nn.Linear(x.shape[1], 32)
message = torch.nn.Linear(64 + edge_attr.shape[1], 32)
classify = torch.nn.Linear(64, n_classes)
params = [*embed.parameters(), *message.parameters(), *classify.parameters()]
opt = torch.optim.Adam(params, lr=1e-2)
degree = torch.bincount(dst, minlength=len(x)).clamp(min=1)[:, None]
for step in range(40):
    hid = torch.relu(embed(x))
    m = torch.relu(message(torch.cat([hid[src], hid[dst], edge_attr], dim=1)))
    mean_in = torch.zeros_like(hid).index_add_(0, dst, m) / degree
    loss = torch.nn.functional.cross_entropy(classify(torch.cat([hid, mean_in], 1)), y,
                                             ignore_index=-1)
    opt.zero_grad()
    loss.backward()
    opt.step()
    if step % 10 == 0 or step == 39:
        print(f"step {step:2d}: loss {loss.item():.3f}")
