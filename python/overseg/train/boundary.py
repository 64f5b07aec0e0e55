"""Training and measurement of the learned contour prior (:mod:`overseg.model.boundary`).

Targets: ground-truth class changes. For every k-NN edge of the voxel graph of a labeled
scan (the graph ``segment()`` builds: automatic voxel size, geometric descriptors), the
target is 1 when the two voxels' majority labels (``overseg.evaluate`` label map,
0.05 m protocol sample) differ; edges touching an unlabeled voxel are left out. Every
boundary edge and a ``negative_fraction`` sample of the others are kept (seeded).

Attribute dropout: each training edge independently loses each attribute group with
probability ``drop_rate`` (columns zeroed, presence flag 0: exactly what
:func:`overseg.model.boundary.edge_inputs` gives with ``drop=``), so one prior serves scans
with and without intensity / colour.

Resumable: the prepared edges are cached in ``RUN_DIR/edges.npz`` and the net, the
optimiser and the epoch in ``RUN_DIR/checkpoint.pt`` after every epoch; the shuffling and
the dropout of epoch ``e`` are seeded by ``(seed, e)``, so a run split anywhere between
epochs equals one uninterrupted run (tested). The exported prior is ``RUN_DIR/prior.npz``.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Optional, Sequence

import numpy as np

from .. import evaluate, ops, protocol
from ..config import DEFAULT_CONFIG
from ..model.boundary import (
    ATTRIBUTE_GROUPS,
    ATTRIBUTE_SLOTS,
    BoundaryEmbedding,
    BoundaryPrior,
    drop_groups,
    drop_voxel_groups,
    edge_inputs,
    save_models,
    voxel_inputs,
)
from ..pipeline import choose_voxel_size, describe, neighbours, target_and_scale, voxelize

__all__ = [
    "BoundaryTrainConfig",
    "SceneGraph",
    "scene_graph",
    "prepare_edges",
    "train_boundary",
    "train_embedding",
    "evaluate_boundary",
    "fixed_size_count",
    "DEFAULT_RULE",
    "meets_default_rule",
    "summarise",
    "TRAIN_FILES",
    "VAL_FILES",
    "TEST_FILES",
]

#: held-back whole files (paths under ../shared/data). The test files are the model card's
#: earlier test files (four sources, all in more/); validation: four sources, one in more/.
TEST_FILES: tuple[str, ...] = (
    "more/pyfor_forest.laz",
    "more/lidarhd_semis_0299_6802.laz",
    "more/lidR_topography.laz",
    "more/lidarprod_870000_6618000.laz",
)
VAL_FILES: tuple[str, ...] = (
    "ign_lidarhd/pdaltools__test_data_77055_627760_LA93_IGN69.laz",
    "ahn/ahn_2397_9705.laz",
    "lastools/house.laz",
    "more/ams_ahn4_2463_9714.laz",
)
TRAIN_FILES: tuple[str, ...] = (
    "ign_lidarhd/pdaltools__test_data_77050_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77050_627760_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77055_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77060_627755_LA93_IGN69.laz",
    "ign_lidarhd/pdaltools__test_data_77060_627760_LA93_IGN69.laz",
    "ign_lidarhd/st_barth_subset_100m.laz",
    "ahn/ahn_2386_9702.laz",
    "lastools/fusa.laz",
    "more/ahn3_delft_1.laz",
    "more/ams_ahn4_2496_9727.laz",
    "more/ign_brittany_0292_6833_dec.laz",
    "more/ign_doubs_0906_6665_dec.laz",
    "more/quebec_wires.laz",
)
#: synthetic training scenes (kind, n_points, seed): material-dependent intensity and colour
SYNTHETIC: tuple[tuple[str, int, int], ...] = (
    ("urban", 150_000, 101),
    ("street", 150_000, 102),
    ("indoor", 100_000, 103),
)


@dataclass
class BoundaryTrainConfig:
    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 6
    batch_size: int = 4096
    lr: float = 3e-3
    negative_fraction: float = 0.15
    max_edges_per_scene: int = 60_000
    drop_rate: float = 0.3
    seed: int = 0
    gamma: float = 1.0
    boundary_exponent: float = 0.5
    threads: int = 2


@dataclass
class SceneGraph:
    """One labeled scene's voxel graph as ``segment()`` builds it, with voxel labels."""

    name: str
    scene: Any  # evaluate.EvalScene
    graph: Any  # VoxelGraph (descriptors at spatial_scale 1)
    voxel_labels: np.ndarray
    x: np.ndarray  # (E, F) prior inputs, every attribute present
    v: np.ndarray  # (M, Fv) embedding inputs, every attribute present
    present: tuple[str, ...]
    y: np.ndarray  # (E,) float32 class change
    valid: np.ndarray  # (E,) bool both voxels labeled
    meta: dict = field(default_factory=dict)


def scene_graph(
    scene: Any, *, threads: int = 2, config=DEFAULT_CONFIG, features: bool = True
) -> SceneGraph:
    """Voxel graph, prior inputs and class-change targets of an ``evaluate.EvalScene``
    (``features=False``: xyz only, the attributes neither in the descriptors nor the prior)."""
    feats = scene.features() if features else None
    vs = choose_voxel_size(scene.xyz, config=config)
    g = voxelize(scene.xyz, feats, voxel_size=vs, threads=threads)
    g = neighbours(g, provider=None, config=config, threads=threads)
    g = describe(g, spatial_scale=1.0, config=config, threads=threads)
    lab = np.asarray(scene.labels)
    ok = lab >= 0
    n_lab = int(lab.max()) + 2 if ok.any() else 1
    hist = np.zeros((g.n_voxels, n_lab), np.int64)
    np.add.at(hist, (g.inverse[ok], lab[ok]), 1)
    vlab = np.where(hist.sum(1) > 0, hist.argmax(1), -1)
    names = (("intensity",) if scene.intensity is not None else ()) + (
        ("red", "green", "blue") if scene.colors is not None else ()
    ) if features else ()
    inp = edge_inputs(g.descriptors, g.layout, g.local, g.neighbors, g.edges, vs, g.features,
                      names or None)  # fmt: skip
    vin = voxel_inputs(g.descriptors, g.layout, g.neighbors, g.features, names or None)
    e = np.asarray(g.edges, np.int64)
    y = (vlab[e[:, 0]] != vlab[e[:, 1]]).astype(np.float32)
    valid = (vlab[e[:, 0]] >= 0) & (vlab[e[:, 1]] >= 0)
    return SceneGraph(scene.name, scene, g, vlab, inp.x, vin.x, inp.present, y, valid)


def _scenes(files: Sequence[str], root: str, synthetic: Sequence, threads: int, log):
    for f in files:
        t = time.time()
        sc = evaluate.prepare_scene(os.path.join(root, f), name=f, threads=threads)
        yield scene_graph(sc, threads=threads)
        log(f"prepared {f} ({time.time() - t:.1f} s)")
    from ..synthetic import generate_scene

    for kind, n, seed in synthetic:
        cloud = generate_scene(kind, n_points=n, seed=seed, attributes=True, rgb=True)
        sc = evaluate.prepare_scene(cloud, name=f"synthetic:{kind}:{n}:{seed}", threads=threads)
        yield scene_graph(sc, threads=threads)
        log(f"prepared synthetic {kind}")


def prepare_edges(
    files: Sequence[str],
    root: str,
    cfg: BoundaryTrainConfig,
    synthetic: Sequence = SYNTHETIC,
    log: Callable[[str], None] = print,
) -> tuple[np.ndarray, np.ndarray]:
    """Training edges ``(x, y)`` of the files and the synthetic scenes (see the module doc)."""
    rng = np.random.default_rng(cfg.seed)
    xs, ys = [], []
    for sg in _scenes(files, root, synthetic, cfg.threads, log):
        keep = sg.valid & ((sg.y > 0) | (rng.random(len(sg.y)) < cfg.negative_fraction))
        idx = np.flatnonzero(keep)
        if len(idx) > cfg.max_edges_per_scene:
            idx = np.sort(rng.choice(idx, cfg.max_edges_per_scene, replace=False))
        xs.append(sg.x[idx])
        ys.append(sg.y[idx])
    return np.concatenate(xs), np.concatenate(ys)


def _dropout(x: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    out = x.copy()
    for group in ATTRIBUTE_GROUPS:
        mask = rng.random(len(x)) < rate
        out[mask] = drop_groups(out[mask], (group,))
    return out


def _net(n_in: int, hidden: Sequence[int]):
    import torch

    layers, d = [], n_in
    for h in hidden:
        layers += [torch.nn.Linear(d, h), torch.nn.ReLU()]
        d = h
    layers.append(torch.nn.Linear(d, 1))
    return torch.nn.Sequential(*layers)


def prior_from_net(net, mean, std, cfg: BoundaryTrainConfig, meta=None) -> BoundaryPrior:
    """The numpy :class:`BoundaryPrior` of a trained torch MLP."""
    import torch

    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    return BoundaryPrior(
        mean=np.asarray(mean, np.float32),
        std=np.asarray(std, np.float32),
        weights=[m.weight.detach().numpy().T.astype(np.float32).copy() for m in lin],
        biases=[m.bias.detach().numpy().astype(np.float32).copy() for m in lin],
        gamma=cfg.gamma,
        boundary_exponent=cfg.boundary_exponent,
        meta=dict(meta or {}),
    )


def run_files(run_dir: str, data_name: str, ckpt_name: str, resume: bool) -> tuple[str, str]:
    """The input cache and checkpoint paths of a training run in ``run_dir`` (created);
    without ``resume`` both are removed, so the run starts afresh."""
    os.makedirs(run_dir, exist_ok=True)
    data = os.path.join(run_dir, data_name)
    ckpt = os.path.join(run_dir, ckpt_name)
    if not resume:
        for f in (data, ckpt):
            if os.path.exists(f):
                os.remove(f)
    return data, ckpt


def train_boundary(
    run_dir: str,
    cfg: Optional[BoundaryTrainConfig] = None,
    *,
    files: Sequence[str] = TRAIN_FILES,
    root: str = "../shared/data",
    synthetic: Sequence = SYNTHETIC,
    resume: bool = True,
    stop_epoch: Optional[int] = None,
    log: Callable[[str], None] = print,
) -> BoundaryPrior:
    """Train the prior in ``run_dir``; returns the exported prior (also ``prior.npz``).

    ``resume``: continue from ``run_dir``'s checkpoint and edge cache when present (else
    both are rebuilt). ``stop_epoch``: stop after that epoch (a later call resumes).
    """
    import torch

    cfg = cfg if cfg is not None else BoundaryTrainConfig()
    data, ckpt = run_files(run_dir, "edges.npz", "checkpoint.pt", resume)
    if os.path.exists(data):
        with np.load(data) as z:
            x, y = z["x"], z["y"]
    else:
        x, y = prepare_edges(files, root, cfg, synthetic, log)
        from ..io.atomic import atomic_path

        with atomic_path(data) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, x=x, y=y)
    mean = x.mean(0).astype(np.float32)
    std = (x.std(0) + 1e-6).astype(np.float32)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(max(1, cfg.threads))
    net = _net(x.shape[1], cfg.hidden)
    opt = torch.optim.Adam(net.parameters(), cfg.lr)
    start = 0
    if os.path.exists(ckpt):
        st = torch.load(ckpt, weights_only=True)
        net.load_state_dict(st["net"])
        opt.load_state_dict(st["opt"])
        start = int(st["epoch"])
    pos = float(y.mean()) if len(y) else 0.5
    lossf = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor((1 - pos) / max(pos, 1e-6)))
    end = cfg.epochs if stop_epoch is None else min(cfg.epochs, int(stop_epoch))
    for ep in range(start, end):
        rng = np.random.default_rng([cfg.seed, ep])
        xe = (_dropout(x, cfg.drop_rate, rng) - mean) / std
        xt, yt = torch.from_numpy(xe.astype(np.float32)), torch.from_numpy(y)
        gen = torch.Generator().manual_seed(cfg.seed * 1000 + ep)
        perm = torch.randperm(len(yt), generator=gen)
        total = 0.0
        for b in range(0, len(yt), cfg.batch_size):
            idx = perm[b : b + cfg.batch_size]
            opt.zero_grad()
            loss = lossf(net(xt[idx]).squeeze(1), yt[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        from ..io.atomic import atomic_path

        with atomic_path(ckpt) as tmp:
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "epoch": ep + 1}, tmp)
        log(f"epoch {ep + 1}/{cfg.epochs} loss {total / max(len(yt), 1):.4f}")
        start = ep + 1
    meta = {"config": asdict(cfg), "train_files": list(files),
            "synthetic": [list(s) for s in synthetic], "n_edges": int(len(y)),
            "boundary_share": pos, "target": "ground-truth class change",
            "attributes": list(ATTRIBUTE_SLOTS), "epochs_done": start}  # fmt: skip
    prior = prior_from_net(net, mean, std, cfg, meta)
    prior.save(os.path.join(run_dir, "prior.npz"))
    return prior


def prepare_voxels(files, root, cfg: BoundaryTrainConfig, synthetic=SYNTHETIC, log=print):
    """Per scene: voxel inputs and a seeded edge sample (i, j, y) for the embedding."""
    rng = np.random.default_rng(cfg.seed + 1)
    vs, es, ys, off = [], [], [], [0]
    for sg in _scenes(files, root, synthetic, cfg.threads, log):
        keep = sg.valid & ((sg.y > 0) | (rng.random(len(sg.y)) < cfg.negative_fraction))
        idx = np.flatnonzero(keep)
        if len(idx) > cfg.max_edges_per_scene:
            idx = np.sort(rng.choice(idx, cfg.max_edges_per_scene, replace=False))
        vs.append(sg.v)
        es.append(np.asarray(sg.graph.edges, np.int64)[idx] + off[-1])
        ys.append(sg.y[idx])
        off.append(off[-1] + len(sg.v))
    edge_scene = np.concatenate([np.full(len(y), k) for k, y in enumerate(ys)])
    return (np.concatenate(vs), np.asarray(off), np.concatenate(es), np.concatenate(ys),
            edge_scene)  # fmt: skip


def train_embedding(
    run_dir: str,
    cfg: Optional[BoundaryTrainConfig] = None,
    *,
    dim: int = 4,
    weight: float = 1.0,
    files: Sequence[str] = TRAIN_FILES,
    root: str = "../shared/data",
    synthetic: Sequence = SYNTHETIC,
    resume: bool = True,
    stop_epoch: Optional[int] = None,
    log: Callable[[str], None] = print,
) -> BoundaryEmbedding:
    """Train the Siamese per-voxel embedding (``||z_i - z_j||^2`` scores a class change,
    BCE on ``a * d2 - b``) in ``run_dir`` (``voxels.npz``, ``embedding.pt``,
    ``embedding.npz``); attribute groups are dropped per scene and epoch (never per voxel:
    that would fake boundaries). Resumable and seeded per epoch as :func:`train_boundary`."""
    import torch

    cfg = cfg if cfg is not None else BoundaryTrainConfig()
    data, ckpt = run_files(run_dir, "voxels.npz", "embedding.pt", resume)
    if os.path.exists(data):
        with np.load(data) as z:
            v, off, e, y, es = z["v"], z["off"], z["e"], z["y"], z["es"]
    else:
        v, off, e, y, es = prepare_voxels(files, root, cfg, synthetic, log)
        from ..io.atomic import atomic_path

        with atomic_path(data) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, v=v, off=off, e=e, y=y, es=es)
    mean = v.mean(0).astype(np.float32)
    std = (v.std(0) + 1e-6).astype(np.float32)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(max(1, cfg.threads))
    net = _net(v.shape[1], cfg.hidden)
    net[-1] = torch.nn.Linear(cfg.hidden[-1], dim)
    ab = torch.nn.Parameter(torch.tensor([1.0, 1.0]))
    opt = torch.optim.Adam(list(net.parameters()) + [ab], cfg.lr)
    start = 0
    if os.path.exists(ckpt):
        st = torch.load(ckpt, weights_only=True)
        net.load_state_dict(st["net"])
        ab.data.copy_(st["ab"])
        opt.load_state_dict(st["opt"])
        start = int(st["epoch"])
    pos = float(y.mean()) if len(y) else 0.5
    lossf = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor((1 - pos) / max(pos, 1e-6)))
    n_sc = len(off) - 1
    end = cfg.epochs if stop_epoch is None else min(cfg.epochs, int(stop_epoch))
    for ep in range(start, end):
        rng = np.random.default_rng([cfg.seed, ep, 7])
        total = 0.0
        for k in rng.permutation(n_sc):
            drop = tuple(gp for gp in ATTRIBUTE_GROUPS if rng.random() < cfg.drop_rate)
            vk = drop_voxel_groups(v[off[k] : off[k + 1]], drop)
            ek = e[es == k] - off[k]
            yk = y[es == k]
            if len(yk) == 0:
                continue
            z = net(torch.from_numpy((vk - mean) / std))
            d2 = ((z[ek[:, 0]] - z[ek[:, 1]]) ** 2).sum(1)
            loss = lossf(ab[0] * d2 - ab[1], torch.from_numpy(yk))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach())
        from ..io.atomic import atomic_path

        with atomic_path(ckpt) as tmp:
            torch.save({"net": net.state_dict(), "ab": ab.detach(), "opt": opt.state_dict(),
                        "epoch": ep + 1}, tmp)  # fmt: skip
        log(f"embedding epoch {ep + 1}/{cfg.epochs} loss {total / max(n_sc, 1):.4f}")
        start = ep + 1
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    emb = BoundaryEmbedding(
        mean=mean, std=std,
        weights=[m.weight.detach().numpy().T.astype(np.float32).copy() for m in lin],
        biases=[m.bias.detach().numpy().astype(np.float32).copy() for m in lin],
        weight=weight,
        meta={"config": asdict(cfg), "dim": dim, "epochs_done": start, "n_edges": int(len(y)),
              "train_files": list(files), "target": "ground-truth class change"},
    )  # fmt: skip
    save_models(os.path.join(run_dir, "embedding.npz"), embedding=emb)
    return emb


# ------------------------------------------------------------------ measurement


def fixed_size_count(scene: Any, area_per_superpoint: float, cell: float = 1.0) -> int:
    """Superpoints for one per ``area_per_superpoint`` m^2 of occupied ground area
    (:func:`overseg.evaluate.heldout.occupied_ground_area`: distinct ``cell`` x ``cell`` m
    xy cells holding a sample; :func:`~overseg.evaluate.heldout.superpoints_for_area`)."""
    from ..evaluate.heldout import occupied_ground_area, superpoints_for_area

    area = occupied_ground_area(np.asarray(scene.xyz), cell)
    return superpoints_for_area(area, area_per_superpoint)


def _cluster(sg: SceneGraph, target: int, ew, threads: int, z=None) -> np.ndarray:
    g = sg.graph
    t, scale = target_and_scale(g, target, None, DEFAULT_CONFIG.resolution, DEFAULT_CONFIG,
                                threads)  # fmt: skip
    desc = g.descriptors.copy()
    if g.layout.xyz_columns is not None:
        desc[:, g.layout.xyz_columns] /= np.float32(scale)
    if z is not None:
        desc = np.ascontiguousarray(np.concatenate([desc, z], axis=1))
    kw = {} if ew is None else {"edge_weights": ew[0], "boundary_exponent": ew[1]}
    vlab = ops.cluster_superpoints(
        g.edges, desc, weights=g.counts.astype(np.float64), n_superpoints=min(t, g.n_voxels),
        size_exponent=DEFAULT_CONFIG.size_exponent, boundary_weight=DEFAULT_CONFIG.boundary_weight,
        coarsen=DEFAULT_CONFIG.coarsen, threads=threads, **kw,
    )  # fmt: skip
    return np.asarray(vlab, np.int64)[g.inverse]


def evaluate_boundary(
    scenes: Sequence[SceneGraph],
    variants: dict,
    *,
    counts: Sequence[int] = (250, 1050, 4000),
    areas: Sequence[float] = (25.0, 100.0),
    threads: int = 2,
    log: Callable[[str], None] = print,
) -> list[dict]:
    """Per-file scores of each variant: ``variants[name] = None`` (geometric mode) or
    ``(prior, drop, gamma, boundary_exponent[, embedding, embed_weight])`` (prior may be
    None: embedding only). Settings: the counts and one superpoint per ``area`` m^2 of
    occupied ground. Rows: file, variant, setting, score dict."""
    rows = []
    for sg in scenes:
        probs = {}
        settings = [(str(c), c) for c in counts]
        settings += [(f"{a:g}m2", fixed_size_count(sg.scene, a)) for a in areas]
        for name, var in variants.items():
            ew_fn, z = None, None
            if var is not None:
                prior, drop, gamma, be = var[:4]
                if prior is not None:
                    key = (id(prior), tuple(drop))
                    if key not in probs:
                        probs[key] = prior.probability(drop_groups(sg.x, drop))
                    p = probs[key]
                    ew_fn = (np.clip(1.0 - p.astype(np.float64), 1e-3, 1.0) ** gamma,
                             float(be))  # fmt: skip
                if len(var) > 4 and var[4] is not None:
                    emb = var[4]
                    emb.weight = float(var[5])
                    z = emb.embed(drop_voxel_groups(sg.v, drop))
            for sname, c in settings:
                sp = _cluster(sg, c, ew_fn, threads, z)
                r = protocol.score(sg.scene.labels, sp, sg.scene.edges, threads=threads)
                rows.append({"file": sg.name, "variant": name, "setting": sname, "target": c,
                             "score": r})  # fmt: skip
        log(f"evaluated {sg.name}")
    return rows


#: the rule of issue 21 item 5: the learned mode becomes the default only if, on the held-back
#: test files (micro-averaged), it beats geometric mode given the same inputs on OOA AND BR
#: at every one of these settings, with BP at most ``bp_max_loss`` points lower
DEFAULT_RULE = {"settings": ("1050", "25m2", "100m2"), "bp_max_loss": 1.0}


def meets_default_rule(summary: dict, variant: str, base: str = "geometric") -> bool:
    """Whether ``variant`` meets :data:`DEFAULT_RULE` against ``base`` in ``summary``."""
    for s in DEFAULT_RULE["settings"]:
        v, b = summary[(variant, s)], summary[(base, s)]
        if not (v["ooa"] > b["ooa"] and v["br"] > b["br"]
                and v["bp"] >= b["bp"] - DEFAULT_RULE["bp_max_loss"]):  # fmt: skip
            return False
    return True


def summarise(rows: Sequence[dict], files: Optional[Sequence[str]] = None) -> dict:
    """Micro-averaged (variant, setting) -> score over ``files`` (default all)."""
    agg: dict = {}
    for r in rows:
        if files is None or r["file"] in files:
            agg.setdefault((r["variant"], r["setting"]), []).append(r["score"])
    return {k: protocol.combine(v) for k, v in agg.items()}
