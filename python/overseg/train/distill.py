"""Training of the distillation encoder (paper §3.2, §4.3): ``overseg train DATASET -o RUN_DIR``.

Adam (lr 1e-3), cosine annealing over the epochs (default 200, Table 1), batches of
blocks, augmentation (z-rotation, x/y flips, scaling, jitter, point dropout, a random crop
to at most ``max_points`` points per block), optional mixed precision (CUDA autocast, bf16
where supported; bf16 on CPU on request), a seed, a checkpoint every epoch
(``RUN_DIR/last.pt``, resumable with ``--resume``), the best weights by validation score
(``RUN_DIR/best.pt``), a JSON-lines and a CSV log, and every ``val_every`` epochs a
validation that segments held-out blocks with :func:`overseg.segment` and scores them with
the evaluation protocol of :mod:`overseg.protocol` (0.05 m sampling, k=20 directed graph,
tolerance 1).

Distributed data parallel: start with ``torchrun --nproc-per-node N -m overseg train
DATASET -o RUN_DIR`` (or ``overseg train --nproc N``, which launches torchrun itself; the
command line is :mod:`overseg.cli.train`). Each
process reads its shard of the blocks through a ``DistributedSampler``; the backend is gloo
on CPU and nccl on CUDA. Only rank 0 writes logs and checkpoints.

Augmentations are drawn from a generator seeded by (seed, epoch, block index), so a resumed
run sees the same blocks as an uninterrupted one.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections.abc import Sequence
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from .. import protocol
from ..io.atomic import atomic_path, atomic_write
from ..pipeline import segment

__all__ = ["TrainConfig", "train", "validate", "block_metrics", "Augment"]


@dataclass
class TrainConfig:
    """Settings of a training run (stored in ``RUN_DIR/config.json`` and the checkpoints)."""

    backbone: str = "ptv3"
    preset: str = "tiny"
    out_dim: Optional[int] = None
    voxel_size: float = 0.1
    recipe: List[str] = field(default_factory=lambda: ["offset"])
    epochs: int = 200
    batch_size: int = 4
    lr: float = 1e-3
    weight_decay: float = 0.0
    margin: float = 0.5
    lam: float = 0.3
    use_inter: bool = True
    intra_reduction: str = "sum"
    max_points: int = 20000
    steps_per_epoch: Optional[int] = None
    val_every: int = 5
    val_blocks: int = 16
    val_fraction: Optional[float] = None
    amp: str = "auto"
    seed: int = 0
    device: str = "auto"
    workers: int = 0
    threads: int = 0
    time_budget: Optional[float] = None
    stop_epoch: Optional[int] = None
    augment: bool = True
    progress: bool = True


class Augment:
    """Random z-rotation, x/y flips, uniform scaling, Gaussian jitter, point dropout and a
    crop to the ``max_points`` points nearest (in xy) to a random point of the block."""

    def __init__(
        self,
        rotate: bool = True,
        flip: bool = True,
        scale: Sequence[float] = (0.9, 1.1),
        jitter: float = 0.01,
        jitter_clip: float = 0.05,
        dropout: float = 0.1,
        max_points: Optional[int] = None,
    ):
        self.rotate = rotate
        self.flip = flip
        self.scale = tuple(scale)
        self.jitter = float(jitter)
        self.jitter_clip = float(jitter_clip)
        self.dropout = float(dropout)
        self.max_points = max_points

    def __call__(self, sample: Dict[str, Any], rng: np.random.Generator) -> Dict[str, Any]:
        xyz = np.asarray(sample["coord"], dtype=np.float64)
        n = len(xyz)
        keep = np.arange(n)
        if self.dropout > 0 and n > 16:
            keep = keep[rng.random(n) >= rng.uniform(0, self.dropout)]
        if self.max_points is not None and len(keep) > self.max_points:
            c = xyz[keep[rng.integers(len(keep))], :2]
            d = ((xyz[keep, :2] - c) ** 2).sum(1)
            keep = np.sort(keep[np.argpartition(d, self.max_points - 1)[: self.max_points]])
        xyz = xyz[keep]
        centre = (xyz.min(0) + xyz.max(0)) / 2 if len(xyz) else np.zeros(3)
        xyz = xyz - centre
        if self.rotate:
            a = rng.uniform(0, 2 * np.pi)
            ca, sa = np.cos(a), np.sin(a)
            xyz = xyz @ np.array([[ca, sa, 0.0], [-sa, ca, 0.0], [0.0, 0.0, 1.0]])
        if self.flip:
            if rng.random() < 0.5:
                xyz[:, 0] = -xyz[:, 0]
            if rng.random() < 0.5:
                xyz[:, 1] = -xyz[:, 1]
        if self.scale:
            xyz = xyz * rng.uniform(self.scale[0], self.scale[1])
        if self.jitter > 0:
            xyz = xyz + np.clip(
                rng.normal(0, self.jitter, xyz.shape), -self.jitter_clip, self.jitter_clip
            )
        out = dict(sample)
        out["coord"] = (xyz + centre).astype(np.float32)
        for k in ("feat", "region", "label"):
            if k in sample and sample[k] is not None:
                out[k] = np.asarray(sample[k])[keep]
        return out


class _Blocks:
    """Dataset view that augments each block with a generator seeded by (seed, epoch, index)."""

    def __init__(self, ds, augment: Optional[Augment], seed: int, max_points: Optional[int]):
        self.ds = ds
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.crop = Augment(
            rotate=False, flip=False, scale=(), jitter=0, dropout=0, max_points=max_points
        )

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> Dict[str, Any]:
        s = self.ds.read(int(i))
        rng = np.random.default_rng([self.seed, self.epoch, int(i)])
        return self.augment(s, rng) if self.augment is not None else self.crop(s, rng)


def _collate(samples: List[Dict[str, Any]]) -> List[Dict[str, Any]]:
    return samples


def _require_torch() -> None:
    """Import torch through :mod:`overseg.model`, whose error names the extra to install."""
    from .. import model  # noqa: F401


def _dist_env() -> tuple:
    ws = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    return ws, rank, local


def _resolve_device(name: str, local_rank: int):
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("device: 'cuda' requested but CUDA is not available")
        return torch.device("cuda", local_rank % max(1, torch.cuda.device_count()))
    if name.startswith("cuda:"):
        return torch.device(name)
    if name != "cpu":
        raise ValueError(f"device: expected 'auto', 'cpu' or 'cuda', got {name!r}")
    return torch.device("cpu")


def _amp_context(amp: str, device):
    import torch

    if amp == "off" or (amp == "auto" and device.type != "cuda"):
        return nullcontext, None
    if amp == "auto":
        amp = "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    if amp not in ("bf16", "fp16"):
        raise ValueError(f"amp: expected 'auto', 'off', 'bf16' or 'fp16', got {amp!r}")
    dtype = torch.bfloat16 if amp == "bf16" else torch.float16
    scaler = torch.amp.GradScaler("cuda") if (amp == "fp16" and device.type == "cuda") else None
    return (lambda: torch.autocast(device.type, dtype=dtype)), scaler


def block_metrics(xyz: np.ndarray, labels: np.ndarray, sp: np.ndarray, threads: int) -> dict:
    """Scores of one block under the evaluation protocol
    (:func:`overseg.protocol.evaluate_partition`)."""

    return protocol.evaluate_partition(xyz, labels, sp, threads=threads)


def validate(
    model, blocks: Sequence[Dict[str, Any]], *, threads: int = 0, loss_fn=None
) -> Dict[str, float]:
    """Segment held-out blocks with the model (``overseg.segment``, its default superpoint
    count) and micro-average OOA/BR/BP over them; also the mean distillation loss."""
    import torch

    rows = []
    n_sp = 0
    losses = []
    was = model.training
    model.eval()
    try:
        for s in blocks:
            xyz = np.asarray(s["coord"], dtype=np.float64)
            lab = np.asarray(s["label"], dtype=np.int64)
            if len(xyz) < 3:
                continue
            if loss_fn is not None:
                with torch.no_grad():
                    batch = model.prepare([xyz])
                    z = model.point_embeddings(batch)
                    reg = torch.as_tensor(np.asarray(s["region"], dtype=np.int64), device=z.device)
                    losses.append(float(loss_fn(z, reg, batch.point_block)))
            if not (lab >= 0).any():
                continue
            sp = segment(xyz, model=model, voxel_size=model.voxel_size, threads=threads)
            n_sp += int(sp.max()) + 1
            rows.append(block_metrics(xyz, lab, sp, threads))
    finally:
        model.train(was)
    out: Dict[str, float] = {}
    if losses:
        out["val_loss"] = float(np.mean(losses))
    if rows:
        c = protocol.combine(rows)
        out.update(
            val_ooa=float(c["ooa"]),
            val_br=float(c["br"]),
            val_bp=float(c["bp"]),
            val_superpoints=float(n_sp) / max(1, len(blocks)),
        )
    return out


def _score(row: Dict[str, float]) -> Optional[float]:
    """Higher is better: OOA + BR when validation metrics exist, else minus the val loss."""
    if "val_ooa" in row:
        return row["val_ooa"] + row["val_br"]
    if "val_loss" in row:
        return -row["val_loss"]
    return None


def train(
    dataset: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: Optional[TrainConfig] = None,
    *,
    resume: bool = False,
    **overrides: Any,
) -> Dict[str, Any]:
    """Train an encoder on a distillation dataset.

    Parameters
    ----------
    dataset : directory written by :func:`overseg.dataset.build_dataset`.
    out_dir : run directory (checkpoints ``last.pt``/``best.pt``, ``log.jsonl``, ``log.csv``,
        ``config.json``).
    config : TrainConfig, optional; keyword ``overrides`` replace its fields.
    resume : continue from ``out_dir/last.pt`` (its stored settings win).

    Returns
    -------
    dict with ``epochs_done``, ``best_score``, ``history`` (list of per-epoch rows),
    ``last``/``best`` checkpoint paths and ``stopped_early`` (time budget).
    """
    _require_torch()
    import torch
    import torch.distributed as dist
    from torch.utils.data import DataLoader
    from torch.utils.data.distributed import DistributedSampler

    from ..dataset import DistillationDataset
    from ..model import DistillationLoss, build_model, load_checkpoint, save_checkpoint
    from ..model.core import OversegModel

    cfg = TrainConfig() if config is None else TrainConfig(**asdict(config))
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ValueError(f"train: unknown setting {k!r}")
        setattr(cfg, k, v)
    out = Path(out_dir)
    last_path, best_path = out / "last.pt", out / "best.pt"
    ck = None
    if resume and last_path.is_file():
        ck = load_checkpoint(last_path)
        stored = ck.get("train_config", {})
        keep = {
            k: getattr(cfg, k)
            for k in (
                "epochs",
                "time_budget",
                "stop_epoch",
                "progress",
                "workers",
                "threads",
                "device",
            )
        }
        cfg = TrainConfig(**{**asdict(cfg), **stored, **keep})
    if cfg.epochs < 1 or cfg.batch_size < 1:
        raise ValueError("epochs and batch_size must be >= 1")

    world, rank, local_rank = _dist_env()
    distributed = world > 1
    device = _resolve_device(cfg.device, local_rank)
    if distributed and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    is_main = rank == 0
    torch.manual_seed(cfg.seed + rank)
    np.random.seed(cfg.seed + rank)

    train_ds = DistillationDataset(
        dataset, split="train", val_fraction=cfg.val_fraction, as_numpy=True
    )
    val_ds = DistillationDataset(dataset, split="val", val_fraction=cfg.val_fraction, as_numpy=True)
    if len(train_ds) == 0:
        train_ds = DistillationDataset(dataset, split=None, as_numpy=True)
    n_feat = len(train_ds.read(0)["feat"][0]) if len(train_ds) and "feat" in cfg.recipe else 0

    if ck is not None:
        model = OversegModel(ck["config"])
        model.load_state_dict(ck["state_dict"])
    else:
        model = build_model(
            cfg.backbone,
            cfg.preset,
            out_dim=cfg.out_dim,
            voxel_size=cfg.voxel_size,
            recipe=tuple(cfg.recipe),
            n_feat=n_feat,
        )
        manifest_settings = train_ds.manifest.get("settings", {})
        if "block_size" in manifest_settings:
            model.config["block_size"] = float(manifest_settings["block_size"])
    model.to(device)
    net = torch.nn.parallel.DistributedDataParallel(model) if distributed else model
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    start_epoch, history, best = 0, [], None
    if ck is not None:
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start_epoch = int(ck["epoch"]) + 1
        history = list(ck.get("history", []))
        best = ck.get("best_score")
        torch.set_rng_state(ck["torch_rng"])
    loss_fn = DistillationLoss(
        margin=cfg.margin, lam=cfg.lam, use_inter=cfg.use_inter, intra_reduction=cfg.intra_reduction
    )
    autocast, scaler = _amp_context(cfg.amp, device)

    blocks = _Blocks(
        train_ds,
        Augment(max_points=cfg.max_points) if cfg.augment else None,
        cfg.seed,
        cfg.max_points,
    )
    sampler = (
        DistributedSampler(blocks, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed)
        if distributed
        else None
    )
    gen = torch.Generator().manual_seed(cfg.seed)
    loader = DataLoader(
        blocks,
        batch_size=cfg.batch_size,
        shuffle=sampler is None,
        sampler=sampler,
        num_workers=cfg.workers,
        collate_fn=_collate,
        generator=gen if sampler is None else None,
        persistent_workers=False,
    )
    val_blocks = (
        [val_ds.read(i) for i in range(min(cfg.val_blocks, len(val_ds)))] if is_main else []
    )

    if is_main:
        out.mkdir(parents=True, exist_ok=True)
        run = {
            "train": asdict(cfg),
            "model": model.config,
            "dataset": str(dataset),
            "world_size": world,
        }
        atomic_write(out / "config.json", lambda p: p.write_text(json.dumps(run, indent=2)))
    t0 = time.time()
    stopped = False
    epoch = start_epoch - 1
    for epoch in range(start_epoch, cfg.epochs):
        blocks.epoch = epoch
        gen.manual_seed(cfg.seed * 100003 + epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        net.train()
        sums = torch.zeros(4, dtype=torch.float64)
        steps = (
            len(loader) if cfg.steps_per_epoch is None else min(len(loader), cfg.steps_per_epoch)
        )
        bar = None
        if is_main and cfg.progress:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=steps, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch", leave=False
            )
        te = time.time()
        for step, samples in enumerate(loader):
            if step >= steps:
                break
            batch = model.prepare(
                [s["coord"] for s in samples],
                [s["feat"] for s in samples] if "feat" in cfg.recipe else None,
                device=device,
                threads=cfg.threads,
            )
            region = torch.from_numpy(
                np.concatenate([np.asarray(s["region"], dtype=np.int64) for s in samples])
            ).to(device)
            with autocast():
                z = net(batch)[batch.point_voxel]
            loss = loss_fn(z.float(), region, batch.point_block)
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
            else:
                loss.backward()
                opt.step()
            p = loss_fn.last_parts
            sums += torch.tensor(
                [float(loss.detach()), float(p["intra"]), float(p["inter"]), 1.0],
                dtype=torch.float64,
            )
            if bar is not None:
                bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
                bar.update(1)
            if cfg.time_budget is not None and time.time() - t0 > cfg.time_budget:
                stopped = True
                break
        if bar is not None:
            bar.close()
        if distributed:
            dist.all_reduce(sums)
            flag = torch.tensor([1.0 if stopped else 0.0])
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            stopped = bool(flag.item() > 0)
        sched.step()
        n = max(1.0, float(sums[3]))
        row: Dict[str, Any] = {
            "epoch": epoch + 1,
            "loss": float(sums[0]) / n,
            "intra": float(sums[1]) / n,
            "inter": float(sums[2]) / n,
            "lr": opt.param_groups[0]["lr"],
            "steps": int(sums[3]),
            "epoch_s": round(time.time() - te, 2),
        }
        do_val = (
            is_main
            and val_blocks
            and ((epoch + 1) % max(1, cfg.val_every) == 0 or epoch + 1 == cfg.epochs or stopped)
        )
        if do_val:
            row.update(validate(model, val_blocks, threads=cfg.threads, loss_fn=loss_fn))
        if is_main:
            history.append(row)
            score = _score(row)
            if score is None and not val_blocks:
                score = -row["loss"]
            improved = score is not None and (best is None or score > best)
            if improved:
                best = score
            extra = dict(
                optimizer=opt.state_dict(),
                scheduler=sched.state_dict(),
                epoch=epoch,
                history=history,
                best_score=best,
                train_config=asdict(cfg),
                torch_rng=torch.get_rng_state(),
            )
            save_checkpoint(last_path, model, **extra)
            if improved or not best_path.exists():
                save_checkpoint(
                    best_path,
                    model,
                    epoch=epoch,
                    score=score,
                    history=history,
                    train_config=asdict(cfg),
                )
            with open(out / "log.jsonl", "a") as fh:
                fh.write(json.dumps(row) + "\n")
            _write_csv(out / "log.csv", history)
            if cfg.progress:
                msg = " ".join(
                    f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()
                )
                print(f"[overseg train] {msg}", file=sys.stderr, flush=True)
        if distributed:
            dist.barrier()
        if stopped or (cfg.stop_epoch is not None and epoch + 1 >= cfg.stop_epoch):
            break
    result = {
        "epochs_done": epoch + 1,
        "best_score": best,
        "history": history,
        "last": str(last_path),
        "best": str(best_path),
        "stopped_early": stopped,
        "world_size": world,
    }
    if distributed:
        dist.barrier()
        dist.destroy_process_group()
    return result


def _write_csv(path: Path, rows: List[Dict[str, Any]]) -> None:
    keys: List[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)
