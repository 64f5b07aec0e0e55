"""``overseg train DATASET -o RUN_DIR``: train the distillation encoder
(:func:`overseg.train.train`, or the hybrid encoder's driver for ``--backbone hybrid``).

``--nproc N`` launches N distributed data parallel processes with torchrun, each running
``python -m overseg train ...`` (the same as starting ``torchrun --nproc-per-node N -m
overseg train DATASET -o RUN_DIR`` yourself).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from typing import Optional

from ..train import TrainConfig, train, train_hybrid
from .argtypes import nonneg_int, positive_float, positive_int
from .command import Command, Input, Output
from .common import CliError
from .preload import learned_imports

__all__ = ["COMMAND", "config_from_args", "torchrun_command"]


def _add_arguments(p: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    p.add_argument("dataset", nargs="+",
                   help="dataset directory (overseg build-dataset); --backbone hybrid pools "
                   "several")
    p.add_argument("-o", "--output", required=True, help="run directory (checkpoints, logs)")
    p.add_argument("--backbone", default=d.backbone,
                   choices=["ptv3", "sparseconv", "kpconv", "hybrid", "boundary"],
                   help="hybrid: geometric voxel inputs + per-voxel MLP (overseg.model.hybrid), "
                   "validated on --val-files; boundary: the learned contour prior "
                   "(overseg.train.boundary; DATASET = the labeled-scan folder ../shared/data, "
                   "its training files; writes RUN_DIR/prior.npz, embedding.npz (--out-dim, "
                   "--embed-weight) and boundary.npz (both), each a --model file)")
    p.add_argument("--preset", default=d.preset, choices=["tiny", "base"])
    p.add_argument("--out-dim", type=positive_int, default=None,
                   help="embedding dimension (preset default)")
    p.add_argument("--voxel-size", type=positive_float, default=d.voxel_size)
    p.add_argument("--recipe", default=",".join(d.recipe),
                   help="input features: offset,height,feat")
    p.add_argument("--epochs", type=positive_int, default=d.epochs)
    p.add_argument("--batch-size", type=positive_int, default=d.batch_size)
    p.add_argument("--lr", type=positive_float, default=d.lr)
    p.add_argument("--weight-decay", type=float, default=d.weight_decay)
    p.add_argument("--margin", type=float, default=d.margin)
    p.add_argument("--lam", type=float, default=d.lam)
    p.add_argument("--no-inter", action="store_true", help="drop L_inter (ablation)")
    p.add_argument("--intra", default=d.intra_reduction, choices=["sum", "mean"],
                   help="L_intra over a block's regions: sum (Eq. 5) or mean")
    p.add_argument("--max-points", type=positive_int, default=d.max_points,
                   help="crop blocks to this many points")
    p.add_argument("--steps-per-epoch", type=positive_int, default=None)
    p.add_argument("--val-every", type=positive_int, default=d.val_every)
    p.add_argument("--val-blocks", type=nonneg_int, default=d.val_blocks)
    p.add_argument("--val-fraction", type=float, default=None)
    p.add_argument("--amp", default=d.amp, choices=["auto", "off", "bf16", "fp16"])
    p.add_argument("--seed", type=nonneg_int, default=d.seed)
    p.add_argument("--device", default=d.device)
    p.add_argument("--workers", type=nonneg_int, default=d.workers)
    p.add_argument("--threads", type=nonneg_int, default=d.threads)
    p.add_argument("--time-budget", type=positive_float, default=None,
                   help="seconds; stop after the epoch it runs out")
    p.add_argument("--stop-epoch", type=positive_int, default=None,
                   help="stop after this epoch (split a run into sessions; continue with "
                   "--resume)")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/last.pt")
    p.add_argument("--nproc", type=positive_int, default=1,
                   help="launch N DDP processes with torchrun")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--val-files", nargs="*", default=[], metavar="FILE",
                   help="hybrid: whole held-back files segmented at 1050 superpoints for the "
                   "per-epoch validation")
    p.add_argument("--max-voxels", type=positive_int, default=1024,
                   help="hybrid: voxels sampled per block and epoch")
    p.add_argument("--embed-weight", type=float, default=1.0,
                   help="hybrid: embedding weight next to the geometric columns")
    p.add_argument("--target", default="class", choices=["class", "region"],
                   help="boundary: what an edge learns as a boundary: a ground-truth class "
                   "change, or a change of the refined teacher regions (files *_region.npz)")


def config_from_args(a: argparse.Namespace) -> TrainConfig:
    """The :class:`~overseg.train.TrainConfig` of parsed ``overseg train`` arguments."""
    return TrainConfig(
        backbone=a.backbone, preset=a.preset, out_dim=a.out_dim, voxel_size=a.voxel_size,
        recipe=[r for r in a.recipe.split(",") if r], epochs=a.epochs, batch_size=a.batch_size,
        lr=a.lr, weight_decay=a.weight_decay, margin=a.margin, lam=a.lam,
        use_inter=not a.no_inter, intra_reduction=a.intra, max_points=a.max_points,
        steps_per_epoch=a.steps_per_epoch, val_every=a.val_every, val_blocks=a.val_blocks,
        val_fraction=a.val_fraction, amp=a.amp, seed=a.seed, device=a.device,
        workers=a.workers, threads=a.threads, time_budget=a.time_budget,
        stop_epoch=a.stop_epoch, augment=not a.no_augment, progress=not a.quiet,
    )


def torchrun_command(nproc: int, argv: Sequence[str]) -> list[str]:
    """The torchrun command line that runs ``overseg train`` with the arguments ``argv``
    (``train`` itself and ``--nproc`` dropped) in ``nproc`` processes."""
    args = list(argv)
    if args and args[0] == "train":
        args = args[1:]
    cleaned, skip = [], False
    for x in args:
        if skip:
            skip = False
            continue
        if x == "--nproc":
            skip = True
            continue
        if x.startswith("--nproc="):
            continue
        cleaned.append(x)
    return [sys.executable, "-m", "torch.distributed.run", "--standalone",
            f"--nproc-per-node={nproc}", "-m", "overseg", "train", *cleaned]


def _check(a: argparse.Namespace) -> None:
    # first: without torch nothing else matters (the error names the extra to install);
    # torch is imported only by the commands that need it
    from .. import model  # noqa: F401

    # refused before any worker starts
    if a.backbone not in ("hybrid", "boundary") and len(a.dataset) > 1:
        raise CliError("several datasets need --backbone hybrid or boundary")


def _inputs(a: argparse.Namespace) -> list[Input]:
    return ([Input("DATASET", d, kind="dir") for d in a.dataset]
            + [Input("--val-files", f) for f in a.val_files])


def _outputs(a: argparse.Namespace) -> list[Output]:
    # the run folder may sit next to the datasets: no input collision check
    return [Output("-o", a.output, kind="dir", make_parents=True, overwrite_inputs=True)]


def run(a: argparse.Namespace, argv: Optional[Sequence[str]] = None) -> int:
    """Run parsed ``overseg train`` arguments (after :func:`overseg.cli.preflight`); ``argv``
    (default: the command line :func:`overseg.cli.main` parsed, else ``sys.argv[1:]``) is
    passed on to the torchrun launch of ``--nproc``."""
    if a.nproc > 1 and int(os.environ.get("WORLD_SIZE", "1")) == 1:
        argv = argv if argv is not None else getattr(a, "argv", None)
        return subprocess.call(torchrun_command(a.nproc, argv if argv is not None
                                                else sys.argv[1:]))
    if a.backbone == "boundary":
        return _run_boundary(a)
    if a.backbone == "hybrid":
        res = train_hybrid(a.dataset, a.output, val_scenes=a.val_files, epochs=a.epochs,
                           batch_blocks=a.batch_size, lr=a.lr, out_dim=a.out_dim or 8,
                           embed_weight=a.embed_weight, margin=a.margin, lam=a.lam,
                           seed=a.seed, threads=a.threads, val_every=a.val_every,
                           max_voxels=a.max_voxels, resume=a.resume, stop_epoch=a.stop_epoch)
        print(json.dumps({"epochs_done": res["epochs_done"], "best": res["best"]}))
        return 0
    res = train(a.dataset[0], a.output, config_from_args(a), resume=a.resume)
    if int(os.environ.get("RANK", "0")) == 0:
        last = res["history"][-1] if res["history"] else {}
        print(json.dumps({"epochs_done": res["epochs_done"], "best_score": res["best_score"],
                          "last": last, "stopped_early": res["stopped_early"]}))
    return 0


def _run_boundary(a: argparse.Namespace) -> int:
    from ..model.boundary import save_models
    from ..train import boundary as tb

    cfg = tb.BoundaryTrainConfig(epochs=a.epochs, batch_size=a.batch_size, lr=a.lr,
                                 seed=a.seed, threads=a.threads or 2,
                                 target=a.target)  # fmt: skip
    log = (lambda m: None) if a.quiet else print
    prior = tb.train_boundary(a.output, cfg, root=a.dataset[0], resume=a.resume,
                              stop_epoch=a.stop_epoch, log=log)  # fmt: skip
    emb = tb.train_embedding(a.output, cfg, dim=a.out_dim or 4, weight=a.embed_weight,
                             root=a.dataset[0], resume=a.resume, stop_epoch=a.stop_epoch,
                             log=log)  # fmt: skip
    both = tb.target_file(a.output, "boundary", a.target)
    os.makedirs(a.output, exist_ok=True)
    save_models(both, prior=prior, embedding=emb)
    print(json.dumps({"prior": tb.target_file(a.output, "prior", a.target),
                      "embedding": tb.target_file(a.output, "embedding", a.target),
                      "both": both,
                      "epochs_done": [prior.meta.get("epochs_done"),
                                      emb.meta.get("epochs_done")]}))  # fmt: skip
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``overseg train ARGV`` (the deprecated ``overseg.train.main``): ``argv`` are the
    arguments after ``train`` (default ``sys.argv[1:]``)."""
    from .app import main as overseg_main  # app imports this module through the registry

    return overseg_main(["train", *(sys.argv[1:] if argv is None else argv)])


COMMAND = Command(
    name="train",
    help="train the distillation encoder on a dataset",
    description="Training of the distillation encoder (paper §3.2, §4.3): "
    "``overseg train DATASET -o RUN_DIR``.",
    add_arguments=_add_arguments,
    run=run,
    check=_check,
    inputs=_inputs,
    outputs=_outputs,
    imports=learned_imports,
)
