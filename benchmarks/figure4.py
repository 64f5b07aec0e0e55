"""Figure 4: semantic consistency of embeddings (top-1/5/10 nearest neighbours in embedding
space sharing the query's label; neighbours from the same block, other blocks, or random).

    python benchmarks/figure4.py SCENE... --model CHECKPOINT|default|geometric --out /tmp/p4_fig4

"geometric" uses segment's geometric descriptors instead of a learned model (a reference
point). Writes figure4.json and figure4.png (one panel per k).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

use_overseg()

from _p4_common import append_results, command_line  # noqa: E402


def embeddings(sc, model: str, threads: int) -> np.ndarray:
    from overseg import ops
    from overseg._pipeline import geometric_descriptors
    if model == "geometric":
        local = np.ascontiguousarray(sc.xyz, dtype=np.float32)
        nb, _ = ops.knn(local, min(16, len(local) - 1), threads=threads)
        feats = None  # attribute columns differ between files; geometry only
        # position suppressed (huge spatial_scale): only the geometric descriptors are compared
        desc = geometric_descriptors(
            local, nb, feats, spatial_scale=1e9, origin=sc.origin, threads=threads
        )
        return np.asarray(desc, dtype=np.float32)
    from overseg import model as mm

    net = mm.load_model(model)
    return mm.embed(net, sc.xyz, sc.features(), threads=threads)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("scenes", nargs="+")
    p.add_argument("--model", default="default")
    p.add_argument("--out", default="/tmp/overseg_fig4")
    p.add_argument("--block-size", type=float, default=10.0)
    p.add_argument("--grid", type=float, default=0.1, help="sampling voxel (m) before embedding")
    p.add_argument("--queries", type=int, default=200)
    p.add_argument("--pool", type=int, default=2000)
    p.add_argument("--label-field", default="classification")
    p.add_argument("--label-map", default="asprs-default")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--append", action="store_true")
    a = p.parse_args(argv)

    from overseg import evaluate as ev

    os.makedirs(a.out, exist_ok=True)
    embs, labs, blks, names = [], [], [], ()
    off = 0
    for s in a.scenes:
        sc = ev.prepare_scene(s, label_field=a.label_field, label_map=a.label_map, grid=a.grid, k=1,
                              threads=a.threads)
        names = sc.class_names
        e = embeddings(sc, a.model, a.threads)
        b = ev.block_ids(sc.xyz, a.block_size)
        embs.append(e)
        labs.append(sc.labels)
        blks.append(b + off)
        off += int(b.max()) + 1
    fc = ev.feature_consistency(np.concatenate(embs), np.concatenate(labs), np.concatenate(blks),
                                queries_per_class=a.queries, pool_size=a.pool)
    fc["class_names"] = [names[c] if c < len(names) else str(c) for c in fc["classes"]]
    fc["model"] = a.model
    with open(os.path.join(a.out, "figure4.json"), "w") as fh:
        json.dump(fc, fh, indent=1)
    ev.plot_consistency(fc, os.path.join(a.out, "figure4.png"), names)
    lines = ["| class | " + " | ".join(f"top-{k} same / cross / random" for k in fc["ks"]) + " |",
             "|---|" + "---|" * len(fc["ks"])]
    for i, c in enumerate(fc["classes"] + ["mean"]):
        cells = []
        for k in fc["ks"]:
            vals = [fc["mean"][s][k] if c == "mean" else fc["per_class"][s][k][i]
                    for s in ("same_block", "cross_block", "random")]
            cells.append(" / ".join(f"{v:.1f}" for v in vals))
        nm = "mean" if c == "mean" else fc["class_names"][i]
        lines.append(f"| {nm} | " + " | ".join(cells) + " |")
    md = "\n".join(lines) + "\n"
    print(md)
    if a.append:
        append_results(
            f"Figure 4 feature consistency (model: {a.model})",
            command_line(),
            md,
            f"block {a.block_size} m, {a.queries} queries/class, pools of {a.pool}, sampling "
            f"{a.grid} m",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
