"""Training of the hybrid encoder (:mod:`overseg.model.hybrid`) on a distillation dataset.

Each block of the dataset is voxelized the way ``segment(model=None)`` would voxelize a
scan of that size (automatic voxel edge, the same k-NN neighbourhood and ground estimate);
its hybrid inputs and the majority teacher region of every voxel (-1: no region, ignored
by the loss) are computed once and cached in ``RUN_DIR/inputs.npz``. An epoch is one pass
over the cached blocks in a seeded random order, in batches of ``batch_blocks`` blocks, with
the distillation loss of the paper (Eq. 4-7, ``margin``, ``lam``; L_intra averaged over a
block's regions). Each block contributes a seeded random subset of at most
``max_voxels`` voxels per epoch (the loss needs region means, not every voxel; on two shared
cores this is what keeps an epoch short). Every epoch writes ``RUN_DIR/last.pt`` (model,
optimizer, scheduler, history: resumable with ``resume=True``, also after a kill at any
point: checkpoints are
written atomically); every ``val_every`` epochs the model segments the validation scenes at
``val_target`` superpoints per scene (the protocol of :mod:`overseg.evaluate`), the
micro-averaged OOA/BR/BP are logged to ``RUN_DIR/log.csv`` / ``log.jsonl``, and the
checkpoint of the best OOA + BR is kept as ``RUN_DIR/best.pt``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from .. import ops
from ..config import DEFAULT_CONFIG
from ..errors import InputError
from ..evaluate import prepare_scene, run_method, scene_metrics
from ..io.atomic import atomic_path
from ..pipeline import choose_voxel_size
from ..protocol import combine
from ..spatial import height_above_ground

__all__ = ["block_inputs", "train_hybrid", "validate_hybrid"]


def block_inputs(coord: np.ndarray, region: np.ndarray, *, threads: int = 0):
    """(inputs (M, F) float32, voxel region (M,) int64, voxel size) of one block."""
    from ..model.hybrid import hybrid_inputs

    cfg = DEFAULT_CONFIG

    xyz = np.asarray(coord, dtype=np.float64)
    size = choose_voxel_size(xyz, model=None)
    grid = ops.voxelize(xyz, size, threads=threads)
    m = grid.n_voxels
    origin = np.asarray(grid.origin, dtype=np.float64)
    local = np.ascontiguousarray(grid.means - origin, dtype=np.float32)
    reg = ops.voxel_majority(np.asarray(region, dtype=np.int64), grid, threads=threads)
    if m < 3:
        return np.zeros((0, 18), np.float32), np.zeros(0, np.int64), size
    # the neighbourhood and ground estimate of segment(): feature_k neighbours (>= the graph's k)
    nb, _ = ops.knn_graph(local, min(max(cfg.k, cfg.feature_k), m - 1), 1, threads=threads)
    h = height_above_ground(
        local, cell=cfg.ground_cell, window=cfg.ground_window, origin=origin, threads=threads
    )
    x = hybrid_inputs(local, nb, grid.counts, h, voxel_size=size, threads=threads)
    return x, np.asarray(reg, dtype=np.int64), size


def _dataset_list(dataset: Any) -> List[str]:
    items = [dataset] if isinstance(dataset, (str, os.PathLike)) else list(dataset)
    if not items:
        raise InputError("dataset: expected a dataset directory or a non-empty list of them")
    return [os.fspath(d) for d in items]


def _cache_inputs(
    datasets: Sequence[str], path: Path, threads: int, log: Callable[[str], None]
) -> Dict[str, np.ndarray]:
    from ..dataset import DistillationDataset
    from ..dataset.store import content_hash

    opened = [DistillationDataset(d, as_numpy=True) for d in datasets]
    # the cache belongs to exactly these datasets' contents: a rebuilt or added one invalidates it
    key = "|".join(
        ds.manifest.content_hash
        or content_hash(str(m.get("block_hash", "")) for m in ds.manifest.get("samples", []))
        for ds in opened
    )
    if path.is_file():
        with np.load(path) as z:
            if "datasets_key" in z.files and str(z["datasets_key"]) == key:
                return {k: z[k] for k in z.files}
        log(f"{path} was computed from other datasets: recomputing")
    xs: List[np.ndarray] = []
    rs: List[np.ndarray] = []
    offsets = [0]
    scenes = []
    t0 = time.perf_counter()
    for ds in opened:
        for i in range(len(ds)):
            s = ds.read(i)
            x, r, _ = block_inputs(s["coord"], s["region"], threads=threads)
            xs.append(x)
            rs.append(r)
            offsets.append(offsets[-1] + len(x))
            scenes.append(s["scene"])
    log(
        f"inputs of {len(offsets) - 1} blocks ({offsets[-1]} voxels) from {len(opened)} dataset(s) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    out = {
        "x": np.concatenate(xs).astype(np.float32) if xs else np.zeros((0, 18), np.float32),
        "region": np.concatenate(rs).astype(np.int64) if rs else np.zeros(0, np.int64),
        "offsets": np.asarray(offsets, dtype=np.int64),
        "scene": np.asarray(scenes),
        "datasets_key": np.asarray(key),
    }
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **out)
    return out


def validate_hybrid(
    net,
    scenes: Sequence[Any],
    *,
    target: int = 1050,
    threads: int = 0,
    segment_params: Optional[dict] = None,
) -> Dict[str, float]:
    """Micro-averaged OOA/BR/BP (percent) of ``net`` on prepared evaluation scenes at ``target``
    superpoints per scene (``overseg.evaluate.run_method``'s count bisection)."""
    was = net.training
    net.eval()
    rows = []
    try:
        for sc in scenes:
            params = dict(segment_params or {})
            params["model"] = net
            res = run_method(sc, "overseg", target, threads=threads, params=params)
            rows.append(
                dict(scene_metrics(sc, res.labels, threads=threads), n_superpoints=int(res.count))
            )
    finally:
        net.train(was)
    tot = combine(rows)
    return {
        "val_ooa": tot["ooa"],
        "val_br": tot["br"],
        "val_bp": tot["bp"],
        "val_superpoints": tot["mean_superpoints"],
    }


def _save(path: Path, payload: Dict[str, Any]) -> None:
    import torch

    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def train_hybrid(
    dataset: str | os.PathLike | Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    val_scenes: Sequence[Any] = (),
    epochs: int = 30,
    batch_blocks: int = 8,
    lr: float = 3e-3,
    hidden: int = 32,
    out_dim: int = 8,
    embed_weight: float = 1.0,
    margin: float = 0.5,
    lam: float = 0.3,
    seed: int = 0,
    threads: int = 0,
    val_every: int = 1,
    val_target: int = 1050,
    max_voxels: Optional[int] = 1024,
    resume: bool = False,
    stop_epoch: Optional[int] = None,
    log: Optional[Callable[[str], None]] = None,
) -> Dict[str, Any]:
    """Train a :class:`~overseg.model.hybrid.HybridEncoder`.

    Returns {"history", "best", "epochs_done"}.

    ``dataset``: one dataset directory or several (e.g. outdoor scenes in 50 m blocks and
    indoor rooms built with smaller blocks); their blocks are pooled.
    ``val_scenes``: :class:`overseg.evaluate.EvalScene` objects (whole held-back files) or
    anything :func:`overseg.evaluate.prepare_scene` accepts.
    """
    import torch

    from ..model.hybrid import build_hybrid
    from ..model.inference import load_checkpoint
    from ..model.loss import DistillationLoss

    if epochs < 1 or batch_blocks < 1:
        raise InputError(
            f"epochs, batch_blocks: expected positive integers, got {epochs}, {batch_blocks}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda msg: print(msg, flush=True))
    if threads > 0:
        torch.set_num_threads(threads)
    datasets = _dataset_list(dataset)
    data = _cache_inputs(datasets, out / "inputs.npz", threads, say)
    x_all = torch.from_numpy(data["x"])
    r_all = torch.from_numpy(data["region"])
    off = data["offsets"]
    n_blocks = len(off) - 1
    if n_blocks == 0:
        raise InputError(f"dataset: {', '.join(datasets)} has no blocks")
    scenes = [prepare_scene(sc, threads=threads) for sc in val_scenes]

    torch.manual_seed(int(seed))
    net = build_hybrid(hidden=hidden, out_dim=out_dim, embed_weight=embed_weight)
    labelled = data["region"] >= 0
    net.set_standardisation(data["x"][labelled].mean(0), data["x"][labelled].std(0))
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
    loss_fn = DistillationLoss(margin=margin, lam=lam, use_inter=True, intra_reduction="mean")
    history: List[Dict[str, Any]] = []
    best = None
    start = 0
    last = out / "last.pt"
    if resume and last.is_file():
        ck = load_checkpoint(last)
        net.load_state_dict(ck["state_dict"])
        net.config.update(ck["config"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        history = list(ck.get("history", []))
        best = ck.get("best")
        start = int(ck["epoch"])
        say(f"resumed after epoch {start}")
    for epoch in range(start, epochs):
        if stop_epoch is not None and epoch >= stop_epoch:
            break
        t0 = time.perf_counter()
        net.train()
        rng = np.random.default_rng([seed, epoch])
        order = rng.permutation(n_blocks)
        losses = []
        for a in range(0, n_blocks, batch_blocks):
            ids = order[a : a + batch_blocks]
            parts = []
            for i in ids:
                span = np.arange(off[i], off[i + 1])
                if max_voxels is not None and len(span) > max_voxels:
                    span = np.sort(rng.choice(span, int(max_voxels), replace=False))
                parts.append(span)
            idx = np.concatenate(parts)
            blk = np.repeat(np.arange(len(ids)), [len(p) for p in parts])
            it = torch.from_numpy(idx)
            z = net(x_all[it])
            loss = loss_fn(z, r_all[it], torch.from_numpy(blk))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        sched.step()
        row: Dict[str, Any] = {
            "epoch": epoch + 1,
            "loss": float(np.mean(losses)),
            "lr": float(opt.param_groups[0]["lr"]),
            "train_seconds": round(time.perf_counter() - t0, 2),
        }
        if scenes and ((epoch + 1) % val_every == 0 or epoch + 1 == epochs):
            t1 = time.perf_counter()
            row.update(validate_hybrid(net, scenes, target=val_target, threads=threads))
            row["val_seconds"] = round(time.perf_counter() - t1, 2)
            score = row["val_ooa"] + row["val_br"]
            if best is None or score > best["score"]:
                best = {"score": score, "epoch": epoch + 1}
                _save(
                    out / "best.pt",
                    {
                        "format": "overseg-model",
                        "version": 1,
                        "config": net.config,
                        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
                        "epoch": epoch + 1,
                        "metrics": row,
                    },
                )
        history.append(row)
        say(json.dumps(row))
        with open(out / "log.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
        _save(
            last,
            {
                "format": "overseg-model",
                "version": 1,
                "config": net.config,
                "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "history": history,
                "best": best,
                "epoch": epoch + 1,
            },
        )
    return {"history": history, "best": best, "epochs_done": len(history)}
