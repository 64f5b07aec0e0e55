"""Validation / test of the learned contour prior against geometric mode (issue 21 items 4-5).

    PYTHONPATH=python python benchmarks/bench_boundary.py PRIOR.npz [--data ../shared/data]
        [--xyz-only] [-o OUT.json]

Every held-back file of ``overseg.train.boundary`` (VAL_FILES, TEST_FILES) is sampled with
the evaluation protocol (0.05 m, k = 20, tolerance 1) and segmented on the voxel graph
``segment()`` builds (automatic voxel size, geometric descriptors with the same attribute
columns for both modes) at 250 / 1050 / 4000 superpoints and at one superpoint per 25 m^2
and per 100 m^2 of occupied ground area. Variants: geometric mode, and the prior's edge
weights (1 - p)^gamma with boundary_exponent b for a small grid of (gamma, b). The variant
is chosen on the validation files (micro OOA + BR summed over 1050 and the fixed sizes,
among the variants with BP not below geometric's - 1 there), then the test files are
scored and :data:`overseg.train.boundary.DEFAULT_RULE` is checked on them.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from overseg import evaluate
from overseg.model.boundary import BoundaryPrior
from overseg.train import boundary as tb

GRID = ((1.0, 0.25), (1.0, 0.5), (2.0, 0.5), (1.0, 1.0))


def _graphs(files, root, xyz_only, log):
    out = []
    for f in files:
        sc = evaluate.prepare_scene(os.path.join(root, f), name=f, threads=2)
        out.append(tb.scene_graph(sc, threads=2, features=not xyz_only))
        log(f"prepared {f}")
    return out


def _table(summary, variants, settings):
    lines = ["| variant | " + " | ".join(settings) + " |", "|---" * (len(settings) + 1) + "|"]
    for v in variants:
        cells = []
        for s in settings:
            r = summary[(v, s)]
            cells.append(f"{r['ooa']:.2f} / {r['br']:.2f} / {r['bp']:.2f}")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("prior")
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--xyz-only", action="store_true", help="no attribute columns, no attributes")
    ap.add_argument("-o", "--output", default=None)
    a = ap.parse_args(argv)
    t0 = time.time()

    def log(m):
        print(f"[{time.time() - t0:.0f}s] {m}", flush=True)

    prior = BoundaryPrior.load(a.prior)
    variants = {"geometric": None}
    for gamma, be in GRID:
        variants[f"prior g{gamma:g} b{be:g}"] = (prior, (), gamma, be)
    settings = ["250", "1050", "4000", "25m2", "100m2"]
    val = _graphs(tb.VAL_FILES, a.data, a.xyz_only, log)
    rows_val = tb.evaluate_boundary(val, variants, log=log)
    sv = tb.summarise(rows_val)
    rule = tb.DEFAULT_RULE["settings"]

    def ok(v):
        return all(sv[(v, s)]["bp"] >= sv[("geometric", s)]["bp"] - 1.0 for s in rule)

    cands = [v for v in variants if v != "geometric" and ok(v)] or [
        v for v in variants if v != "geometric"
    ]
    chosen = max(cands, key=lambda v: sum(sv[(v, s)]["ooa"] + sv[(v, s)]["br"] for s in rule))
    log(f"chosen on validation: {chosen}")
    test = _graphs(tb.TEST_FILES, a.data, a.xyz_only, log)
    rows_test = tb.evaluate_boundary(test, variants, log=log)
    st = tb.summarise(rows_test)
    wins = tb.meets_default_rule(st, chosen)
    print("\n## validation (micro OOA / BR / BP)\n")
    print(_table(sv, list(variants), settings))
    print("\n## test (micro OOA / BR / BP; chosen on validation: %s, meets rule: %s)\n"
          % (chosen, wins))  # fmt: skip
    print(_table(st, list(variants), settings))
    print("\n## per test / validation file (1050, 25m2)\n")
    for f in list(tb.VAL_FILES) + list(tb.TEST_FILES):
        rows = rows_val + rows_test
        s = tb.summarise(rows, [f])
        for v in ("geometric", chosen):
            cells = [f"{s[(v, k)]['ooa']:.2f} / {s[(v, k)]['br']:.2f} / {s[(v, k)]['bp']:.2f}"
                     for k in ("1050", "25m2")]  # fmt: skip
            print(f"| {f} | {v} | " + " | ".join(cells) + " |")
    if a.output:
        with open(a.output, "w") as fh:
            json.dump({"chosen": chosen, "meets_rule": wins, "val": rows_val, "test": rows_test,
                       "xyz_only": a.xyz_only}, fh, default=float)  # fmt: skip


if __name__ == "__main__":
    main()
