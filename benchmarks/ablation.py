"""Table 3 ablations: distillation loss (with / without L_inter) and backbones (PTv3,
SparseConv U-Net, KPConv-like point conv), trained on the same dataset for the same
epochs, then evaluated with ``overseg evaluate``'s protocol (method "overseg" with each
checkpoint) on held-out labeled scenes.

    python benchmarks/ablation.py --dataset /tmp/overseg_ds --out /tmp/p4_ablation \\
        --epochs 2 --steps-per-epoch 6 --scenes FILE... --append

Variants: full (ptv3, L_intra + 0.3 L_inter), no-inter (ptv3, L_intra only), sparseconv,
kpconv (both with the full loss). Every variant uses the same seed, epochs, steps, batch
size and point budget.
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

from _p4_common import append_results, command_line  # noqa: E402

VARIANTS = {
    "full": {"backbone": "ptv3", "use_inter": True},
    "no-inter": {"backbone": "ptv3", "use_inter": False},
    "sparseconv": {"backbone": "sparseconv", "use_inter": True},
    "kpconv": {"backbone": "kpconv", "use_inter": True},
}
# the options every variant trains with (TrainConfig fields of the same names)
SAME_FOR_ALL = (
    "epochs", "steps_per_epoch", "batch_size", "max_points", "preset", "seed", "threads",
    "time_budget", "val_blocks",
)  # fmt: skip
LABELS = {
    "full": "(a) full loss (PTv3)",
    "no-inter": "(a) w/o L_inter (PTv3)",
    "sparseconv": "(b) SparseConv",
    "kpconv": "(b) KPConv",
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--dataset", required=True)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--scenes",
        nargs="+",
        required=True,
        help="labeled evaluation scenes (files or synthetic:...)",
    )
    p.add_argument("--variants", default="full,no-inter,sparseconv,kpconv")
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--steps-per-epoch", type=int, default=6)
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--max-points", type=int, default=8000)
    p.add_argument("--preset", default="tiny")
    p.add_argument(
        "--val-blocks", type=int, default=2, help="validation blocks per epoch (kept small on CPU)"
    )
    p.add_argument(
        "--time-budget", type=float, default=None, help="seconds per variant (training stops early)"
    )
    p.add_argument("--n-superpoints", type=int, default=1050)
    p.add_argument("--label-field", default="classification")
    p.add_argument("--label-map", default="asprs-default")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--append", action="store_true")
    a = p.parse_args(argv)

    from overseg import evaluate as ev
    from overseg import train as tr

    variants = [v for v in a.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r} (choose from {', '.join(VARIANTS)})")
    os.makedirs(a.out, exist_ok=True)
    scenes = [
        ev.prepare_scene(s, label_field=a.label_field, label_map=a.label_map, threads=a.threads)
        for s in a.scenes
    ]
    rows = []
    for v in variants:
        run_dir = os.path.join(a.out, v)
        t0 = time.perf_counter()
        cfg = tr.TrainConfig(
            **{name: getattr(a, name) for name in SAME_FOR_ALL},
            val_every=max(1, a.epochs),
            progress=False,
            device="cpu",
            **VARIANTS[v],
        )
        info = tr.train(a.dataset, run_dir, cfg)
        t_train = time.perf_counter() - t0
        ckpt = info.get("last") or os.path.join(run_dir, "last.pt")
        res = ev.evaluate(scenes, ["overseg"], a.n_superpoints, threads=a.threads,
                          params={"overseg": {"model": str(ckpt)}})
        s = res["summary"][0]
        row = {
            "variant": v,
            "setting": LABELS[v],
            **VARIANTS[v],
            "epochs_done": info.get("epochs_done"),
            "train_seconds": round(t_train, 1),
            "ooa": s["ooa"],
            "br": s["br"],
            "bp": s["bp"],
            "mean_superpoints": s["mean_superpoints"],
            "checkpoint": str(ckpt),
            "final_loss": (info.get("history") or [{}])[-1].get("loss"),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
        with open(os.path.join(a.out, "ablation.json"), "w") as fh:
            json.dump({"args": vars(a), "rows": rows}, fh, indent=1, default=str)
    lines = [
        "| setting | OOA | BR | BP | mean superpoints | epochs | train s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['setting']} | {r['ooa']:.2f} | {r['br']:.2f} | {r['bp']:.2f} | "
            f"{r['mean_superpoints']:.0f} | {r['epochs_done']} | {r['train_seconds']:.0f} |"
        )
    md = "\n".join(lines) + "\n"
    print(md)
    with open(os.path.join(a.out, "ablation.md"), "w") as fh:
        fh.write(md)
    if a.append:
        append_results(
            "Table 3 ablation (loss terms and backbones)",
            command_line(),
            md,
            f"dataset {a.dataset}; scenes: {', '.join(os.path.basename(s) for s in a.scenes)}; "
            f"{a.epochs} epochs x {a.steps_per_epoch} steps, batch {a.batch_size}, "
            f"max_points {a.max_points}, preset {a.preset}, CPU",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
