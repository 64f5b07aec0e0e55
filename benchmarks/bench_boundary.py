"""Validation / test of the learned boundaries against geometric mode (issue 21 items 2, 4, 5).

    PYTHONPATH=python python benchmarks/bench_boundary.py MODEL.npz [MODEL.npz ...]
        [--data ../shared/data] [--xyz-only] [-o OUT.json]

MODEL files: :func:`overseg.model.boundary.save_models` files (``train_boundary`` /
``train_embedding`` exports: ``prior.npz``, ``prior_region.npz``, ``embedding.npz``,
``embedding_region.npz``), each named by its file stem in the tables. Every held-back file
of ``overseg.train.boundary`` (VAL_FILES, TEST_FILES) is sampled with the evaluation
protocol (0.05 m, k = 20, tolerance 1) and segmented on the voxel graph ``segment()`` builds
(automatic voxel size, geometric descriptors with the same intensity / RGB columns for
every variant); the models read ``point_attributes(cloud, "auto")`` (intensity, RGB, NIR,
returns) through ``train.boundary.load_scene``. Settings: 250 / 1050 / 4000 superpoints and
one superpoint per 25 m^2 and per 100 m^2 of occupied ground area. Variants: geometric
mode; each prior's edge weights (1 - p)^gamma with boundary_exponent b (``--prior-grid``);
each embedding at the weights ``--embed-weights``; each prior with each embedding of the
same target (``--both-grid``). The variant is chosen on the validation files (micro OOA + BR
summed over 1050 and the fixed sizes, among the variants with BP not below geometric's - 1
there), then the test files are scored once and
:data:`overseg.train.boundary.DEFAULT_RULE` is checked on them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

use_overseg()

from overseg.model.boundary import load_models  # noqa: E402
from overseg.train import boundary as tb  # noqa: E402

GRID = ((1.0, 0.25), (1.0, 0.5))
EMBED_WEIGHTS = (1.0, 2.0)
BOTH = ((1.0, 1.0, 0.25),)  # (embed weight, gamma, b)
#: file type of each held-back file (the model card's per-type table)
TYPES = {
    "ign_lidarhd/pdaltools__test_data_77055_627760_LA93_IGN69.laz": "village (IGN LiDAR HD)",
    "ahn/ahn_2397_9705.laz": "city (AHN3)",
    "lastools/house.laz": "village, one house (LAStools)",
    "more/ams_ahn4_2463_9714.laz": "city with colour (AHN4 Amsterdam)",
    "more/pyfor_forest.laz": "forest (pyfor)",
    "more/lidarhd_semis_0299_6802.laz": "rural thinned 1 km (IGN, bridge)",
    "more/lidR_topography.laz": "forest, hilly, lake (lidR)",
    "more/lidarprod_870000_6618000.laz": "village full density (IGN lidar-prod)",
}


def _graphs(files, root, xyz_only, log):
    out = []
    for f in files:
        sc, attrs, names = tb.load_scene(f, root, threads=2)
        out.append(tb.scene_graph(sc, threads=2, features=not xyz_only, attributes=attrs,
                                  attribute_names=names))  # fmt: skip
        log(f"prepared {f}")
    return out


def _variants(models, grid, weights, both):
    """geometric, then each prior / embedding / same-target pair of ``models``."""
    variants = {"geometric": None}
    loaded = {os.path.splitext(os.path.basename(m))[0]: load_models(m) for m in models}
    for name, (prior, _) in loaded.items():
        for gamma, be in grid if prior is not None else ():
            variants[f"{name} g{gamma:g} b{be:g}"] = (prior, (), gamma, be)
    for name, (_, emb) in loaded.items():
        for w in weights if emb is not None else ():
            variants[f"{name} w{w:g}"] = (None, (), 1.0, 0.0, emb, w)
    for pn, (prior, _) in loaded.items():
        for en, (_, emb) in loaded.items():
            if prior is None or emb is None or prior.meta.get("target") != emb.meta.get("target"):
                continue
            for w, gamma, be in both:
                variants[f"{pn}+{en} w{w:g} g{gamma:g} b{be:g}"] = (prior, (), gamma, be, emb, w)
    return variants


def _table(summary, variants, settings, score=None):
    extra = " score |" if score else ""
    lines = ["| variant | " + " | ".join(settings) + " |" + extra,
             "|---" * (len(settings) + 1 + bool(score)) + "|"]  # fmt: skip
    for v in variants:
        cells = []
        for s in settings:
            r = summary[(v, s)]
            cells.append(f"{r['ooa']:.2f} / {r['br']:.2f} / {r['bp']:.2f}")
        tail = f" {score(v):.2f} |" if score else ""
        lines.append(f"| {v} | " + " | ".join(cells) + " |" + tail)
    return "\n".join(lines)


def _floats(text):
    return [tuple(float(t) for t in g.split(":")) for g in text.split(",") if g]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("models", nargs="+", help="save_models .npz files (priors / embeddings)")
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--xyz-only", action="store_true", help="no attribute columns, no attributes")
    ap.add_argument("-o", "--output", default=None)
    ap.add_argument("--prior-grid", default=None, help="gamma:b,... (default: GRID)")
    ap.add_argument("--embed-weights", default=None, help="w,... (default: EMBED_WEIGHTS)")
    ap.add_argument("--both-grid", default=None, help="w:gamma:b,... (default: BOTH)")
    a = ap.parse_args(argv)
    t0 = time.time()

    def log(m):
        print(f"[{time.time() - t0:.0f}s] {m}", flush=True)

    grid = GRID if a.prior_grid is None else _floats(a.prior_grid)
    both = BOTH if a.both_grid is None else _floats(a.both_grid)
    weights = EMBED_WEIGHTS if a.embed_weights is None else [w[0] for w in _floats(a.embed_weights)]
    variants = _variants(a.models, grid, weights, both)
    settings = ["250", "1050", "4000", "25m2", "100m2"]
    val = _graphs(tb.VAL_FILES, a.data, a.xyz_only, log)
    rows_val = tb.evaluate_boundary(val, variants, log=log)
    sv = tb.summarise(rows_val)
    rule = tb.DEFAULT_RULE["settings"]

    def ok(v):
        return all(sv[(v, s)]["bp"] >= sv[("geometric", s)]["bp"] - 1.0 for s in rule)

    def val_score(v):
        return sum(sv[(v, s)]["ooa"] + sv[(v, s)]["br"] for s in rule)

    cands = [v for v in variants if v != "geometric" and ok(v)] or [
        v for v in variants if v != "geometric"
    ]
    chosen = max(cands, key=val_score)
    log(f"chosen on validation: {chosen}")
    test = _graphs(tb.TEST_FILES, a.data, a.xyz_only, log)
    rows_test = tb.evaluate_boundary(test, variants, log=log)
    st = tb.summarise(rows_test)
    wins = tb.meets_default_rule(st, chosen)
    print("\n## validation (micro OOA / BR / BP; OOA + BR over 1050, 25m2, 100m2)\n")
    print(_table(sv, list(variants), settings, val_score))
    print("\n## test (micro OOA / BR / BP; chosen on validation: %s, meets rule: %s)\n"
          % (chosen, wins))  # fmt: skip
    print(_table(st, list(variants), settings))
    for v in variants:
        if v != "geometric":
            print(f"rule on test, {v}: {tb.meets_default_rule(st, v)}")
    print("\n## per file (OOA / BR / BP at 1050, 25 m2, 100 m2)\n")
    rows = rows_val + rows_test
    for f in list(tb.VAL_FILES) + list(tb.TEST_FILES):
        s = tb.summarise(rows, [f])
        for v in ["geometric", chosen]:
            cells = [f"{s[(v, k)]['ooa']:.2f} / {s[(v, k)]['br']:.2f} / {s[(v, k)]['bp']:.2f}"
                     for k in ("1050", "25m2", "100m2")]  # fmt: skip
            print(f"| {f} ({TYPES.get(f, '')}) | {v} | " + " | ".join(cells) + " |")
    if a.output:
        with open(a.output, "w") as fh:
            json.dump({"chosen": chosen, "meets_rule": wins, "val": rows_val, "test": rows_test,
                       "xyz_only": a.xyz_only, "models": a.models}, fh, default=float)  # fmt: skip


if __name__ == "__main__":
    main()
