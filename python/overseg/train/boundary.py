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
from ..errors import InputError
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
from ..pipeline import (
    choose_voxel_size,
    cluster,
    describe,
    neighbours,
    target_and_scale,
    voxelize,
)

__all__ = [
    "BoundaryTrainConfig",
    "SceneGraph",
    "scene_graph",
    "prepare_edges",
    "prepare_voxels",
    "prepare_scenes",
    "load_scene",
    "teacher_regions",
    "majority",
    "TARGETS",
    "TrainRun",
    "train_run",
    "train_boundary",
    "train_embedding",
    "target_file",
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
    "formats/extra_bytes.laz",
    "formats/sample_rgb.las",
)
#: synthetic training scenes (kind, n_points, seed): material-dependent intensity and colour
SYNTHETIC: tuple[tuple[str, int, int], ...] = (
    ("urban", 150_000, 101),
    ("street", 150_000, 102),
    ("indoor", 100_000, 103),
    ("indoor", 150_000, 104),
)


@dataclass
class BoundaryTrainConfig:
    """Settings of a prior / embedding training run (both read the same prepared scenes)."""

    #: hidden layer widths of the MLPs
    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 6
    #: edges per optimiser step (prior; the embedding takes one step per scene)
    batch_size: int = 4096
    lr: float = 3e-3
    #: share of the non-boundary edges kept per scene, and at most this many edges per scene
    negative_fraction: float = 0.15
    max_edges_per_scene: int = 60_000
    #: probability that an edge (prior) / a scene (embedding) loses an attribute group
    drop_rate: float = 0.3
    seed: int = 0
    #: the exported prior's edge weights ``(1 - p) ** gamma`` and ``boundary_exponent``
    gamma: float = 1.0
    boundary_exponent: float = 0.5
    threads: int = 2
    #: what counts as a boundary: one of :data:`TARGETS`
    target: str = "class"
    #: teacher-region blocks keep at least this many points (thinned 1 km tiles hold a few
    #: hundred per 50 m block; build_dataset's 1000 would drop them all)
    region_min_points: int = 100


#: the training targets (see the module docstring)
TARGETS: tuple[str, ...] = ("class", "region")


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
    y_region: Optional[np.ndarray] = None  # (E,) float32 teacher-region change
    valid_region: Optional[np.ndarray] = None  # (E,) bool both in a region, one block


def load_scene(source: Any, root: str = "", threads: int = 2):
    """(EvalScene, attribute voxel means (M, C) or None, their names) of a labeled file
    (``source``: a path under ``root``) or a synthetic scene (``(kind, n_points, seed)``,
    generated with material-dependent attributes): the evaluation protocol's sample and
    :func:`overseg.attributes.point_attributes` ``(cloud, "auto")`` averaged over its voxels."""
    from .. import io
    from ..attributes import point_attributes

    if isinstance(source, (tuple, list)):
        from ..synthetic import generate_scene

        kind, n, seed = source
        cloud = generate_scene(kind, n_points=int(n), seed=int(seed), attributes=True, rgb=True)
        name = f"synthetic:{kind}:{int(n)}:{int(seed)}"
    else:
        cloud, name = io.read(os.path.join(root, source)), str(source)
    sc = evaluate.prepare_scene(cloud, name=name, threads=threads)
    cols = point_attributes(cloud, "auto", missing="skip")
    if not cols.names:
        return sc, None, ()
    grid = ops.voxelize(np.asarray(cloud.xyz, np.float64), sc.grid, threads=threads)
    if grid.n_voxels != sc.n_points:
        raise RuntimeError(f"{name}: attribute voxels differ from the protocol sample")
    means = ops.voxel_mean(np.asarray(cols.values, np.float64), grid, threads=threads)
    return sc, means, tuple(cols.names)


def teacher_regions(scene: Any, *, threads: int = 2, min_points: int = 100):
    """Refined teacher regions (:func:`overseg.dataset.regions.scene_regions`, classical
    teacher, build_dataset's settings but ``min_points`` and no coverage limit) of an
    ``evaluate.EvalScene``'s sample: its intensity / colour feed the BEV images, its labels
    split the regions."""
    from ..dataset.regions import scene_regions
    from ..io import PointCloud

    attrs = {} if scene.intensity is None else {"intensity": np.asarray(scene.intensity)}
    if scene.colors is not None:
        attrs.update(zip(("red", "green", "blue"), np.asarray(scene.colors).T))
    cloud = PointCloud(np.asarray(scene.xyz), attributes=attrs, labels=np.asarray(scene.labels))
    return scene_regions(cloud, name=scene.name, threads=threads, labels=None, label_map=None,
                         min_points=int(min_points), min_coverage=0.0)  # fmt: skip


def majority(inverse: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Most frequent non-negative value per group (``inverse``: group of each item, ``n``
    groups; -1 where a group has none; ties -> the smallest value)."""
    inv = np.asarray(inverse, np.int64)
    val = np.asarray(values, np.int64)
    ok = val >= 0
    out = np.full(int(n), -1, np.int64)
    if not ok.any():
        return out
    key = inv[ok] * (int(val.max()) + 1) + val[ok]
    u, cnt = np.unique(key, return_counts=True)
    grp, v = u // (int(val.max()) + 1), u % (int(val.max()) + 1)
    order = np.lexsort((v, -cnt, grp))
    first = np.ones(len(order), bool)
    first[1:] = grp[order][1:] != grp[order][:-1]
    out[grp[order][first]] = v[order][first]
    return out


def _group_means(values: np.ndarray, inverse: np.ndarray, n: int) -> np.ndarray:
    cnt = np.maximum(np.bincount(inverse, minlength=n), 1).astype(np.float64)
    return np.stack([np.bincount(inverse, weights=c, minlength=n) / cnt for c in values.T], 1)


def scene_graph(
    scene: Any, *, threads: int = 2, config=DEFAULT_CONFIG, features: bool = True,
    attributes: Optional[np.ndarray] = None, attribute_names: Sequence[str] = (),
    regions: Any = None,
) -> SceneGraph:  # fmt: skip
    """Voxel graph, model inputs and targets of an ``evaluate.EvalScene``.

    ``features=False``: xyz only, the attributes neither in the descriptors nor the models.
    ``attributes``: per-sample attribute columns named ``attribute_names`` for the models'
    slots (:func:`load_scene`; default: the scene's intensity / RGB). ``regions``: a
    :class:`~overseg.dataset.regions.SceneRegions` of the sample (the ``"region"`` target).
    """
    feats = scene.features() if features else None
    vs = choose_voxel_size(scene.xyz, config=config)
    g = voxelize(scene.xyz, feats, voxel_size=vs, threads=threads)
    g = neighbours(g, provider=None, config=config, threads=threads)
    g = describe(g, spatial_scale=1.0, config=config, threads=threads)
    inverse = np.asarray(g.inverse, np.int64)
    vlab = majority(inverse, np.asarray(scene.labels), g.n_voxels)
    names: tuple = ()
    model_feats = g.features
    if features and attributes is not None and len(attribute_names):
        model_feats = _group_means(np.asarray(attributes, np.float64), inverse, g.n_voxels)
        names = tuple(attribute_names)
    elif features:
        names = (("intensity",) if scene.intensity is not None else ()) + (
            ("red", "green", "blue") if scene.colors is not None else ())  # fmt: skip
    else:
        model_feats = None
    inp = edge_inputs(g.descriptors, g.layout, g.local, g.neighbors, g.edges, vs, model_feats,
                      names or None)  # fmt: skip
    vin = voxel_inputs(g.descriptors, g.layout, g.neighbors, model_feats, names or None)
    e = np.asarray(g.edges, np.int64)
    y = (vlab[e[:, 0]] != vlab[e[:, 1]]).astype(np.float32)
    valid = (vlab[e[:, 0]] >= 0) & (vlab[e[:, 1]] >= 0)
    yr = vr = None
    if regions is not None:
        vreg = majority(inverse, regions.region, g.n_voxels)
        vblk = majority(inverse, regions.block, g.n_voxels)
        yr = (vreg[e[:, 0]] != vreg[e[:, 1]]).astype(np.float32)
        vr = (vreg[e[:, 0]] >= 0) & (vreg[e[:, 1]] >= 0) & (vblk[e[:, 0]] == vblk[e[:, 1]])
    return SceneGraph(scene.name, scene, g, vlab, inp.x, vin.x, inp.present, y, valid,
                      y_region=yr, valid_region=vr)  # fmt: skip


def _cache_dir(run_dir: str, files, synthetic, cfg: BoundaryTrainConfig) -> str:
    import hashlib
    import json

    key = {"files": list(files), "synthetic": [list(t) for t in synthetic],
           "negative_fraction": cfg.negative_fraction, "seed": cfg.seed,
           "max_edges_per_scene": cfg.max_edges_per_scene,
           "region_min_points": cfg.region_min_points, "inputs": n_inputs_key()}  # fmt: skip
    h = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return os.path.join(run_dir, f"scenes-{h}")


def n_inputs_key() -> list:
    """What the cached inputs depend on in :mod:`overseg.model.boundary` (slot layout)."""
    return [list(ATTRIBUTE_SLOTS), sorted(ATTRIBUTE_GROUPS)]


def _sample(sg: SceneGraph, cfg: BoundaryTrainConfig, k: int) -> dict:
    """The kept edges of one scene (both targets) and its voxel inputs."""
    rng = np.random.default_rng([cfg.seed, k])
    yr = sg.y_region if sg.y_region is not None else np.zeros_like(sg.y)
    vr = sg.valid_region if sg.valid_region is not None else np.zeros_like(sg.valid)
    pos = (sg.valid & (sg.y > 0)) | (vr & (yr > 0))
    keep = (sg.valid | vr) & (pos | (rng.random(len(sg.y)) < cfg.negative_fraction))
    idx = np.flatnonzero(keep)
    if len(idx) > cfg.max_edges_per_scene:
        idx = np.sort(rng.choice(idx, cfg.max_edges_per_scene, replace=False))
    return {"x": sg.x[idx], "yc": sg.y[idx], "vc": sg.valid[idx], "yr": yr[idx],
            "vr": vr[idx], "e": np.asarray(sg.graph.edges, np.int64)[idx], "v": sg.v}


def prepare_scenes(
    run_dir: str,
    files: Sequence[str],
    root: str,
    cfg: BoundaryTrainConfig,
    synthetic: Sequence = SYNTHETIC,
    log: Callable[[str], None] = print,
) -> list[dict]:
    """The prepared scenes of a run (see the module docstring), each cached on its own in
    ``run_dir`` as soon as it is done (an interrupted preparation resumes)."""
    from ..io.atomic import atomic_path

    cache = _cache_dir(run_dir, files, synthetic, cfg)
    os.makedirs(cache, exist_ok=True)
    out = []
    for k, src in enumerate(list(files) + [tuple(t) for t in synthetic]):
        path = os.path.join(cache, f"{k:03d}.npz")
        if not os.path.exists(path):
            t = time.time()
            sc, attrs, names = load_scene(src, root, cfg.threads)
            reg = teacher_regions(sc, threads=cfg.threads, min_points=cfg.region_min_points)
            sg = scene_graph(sc, threads=cfg.threads, attributes=attrs, attribute_names=names,
                             regions=reg)  # fmt: skip
            with atomic_path(path) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, **_sample(sg, cfg, k))
            log(f"prepared {sc.name} ({time.time() - t:.1f} s, {reg.n_regions} teacher regions)")
        with np.load(path) as z:
            out.append({n: z[n] for n in z.files})
    return out


def _target(target: str) -> tuple[str, str]:
    if target not in TARGETS:
        raise InputError(f"target: expected one of {TARGETS}, got {target!r}")
    yk, vk = ("yc", "vc") if target == "class" else ("yr", "vr")
    return yk, vk


def prepare_edges(scenes: Sequence[dict], target: str = "class") -> tuple[np.ndarray, np.ndarray]:
    """The prior's training edges ``(x, y)`` of prepared scenes for ``target``."""
    yk, vk = _target(target)
    xs = [sc["x"][sc[vk]] for sc in scenes]
    ys = [sc[yk][sc[vk]].astype(np.float32) for sc in scenes]
    return np.concatenate(xs), np.concatenate(ys)


def prepare_voxels(scenes: Sequence[dict], target: str = "class"):
    """The embedding's data of prepared scenes for ``target``: voxel inputs, scene offsets,
    edges (i, j) into them, targets and the scene of each edge."""
    yk, vk = _target(target)
    vs, es, ys, off = [], [], [], [0]
    for sc in scenes:
        ok = sc[vk]
        vs.append(sc["v"])
        es.append(sc["e"][ok] + off[-1])
        ys.append(sc[yk][ok].astype(np.float32))
        off.append(off[-1] + len(sc["v"]))
    edge_scene = np.concatenate([np.full(len(y), k) for k, y in enumerate(ys)])
    return (np.concatenate(vs), np.asarray(off), np.concatenate(es), np.concatenate(ys),
            edge_scene)  # fmt: skip


def _standardisation(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Input mean and std; a column constant in the training data (a presence flag that is
    always 1 before dropout) gets std 1, so dropout's zeros stay in range."""
    std = x.std(0)
    return x.mean(0).astype(np.float32), np.where(std > 1e-4, std, 1.0).astype(np.float32)


def _dropout(x: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    out = x.copy()
    for group in ATTRIBUTE_GROUPS:
        mask = rng.random(len(x)) < rate
        out[mask] = drop_groups(out[mask], (group,))
    return out


def _net(n_in: int, hidden: Sequence[int], n_out: int = 1):
    import torch

    layers, d = [], n_in
    for h in hidden:
        layers += [torch.nn.Linear(d, h), torch.nn.ReLU()]
        d = h
    layers.append(torch.nn.Linear(d, n_out))
    return torch.nn.Sequential(*layers)


def _numpy_layers(net) -> dict:
    import torch

    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    return {"weights": [m.weight.detach().numpy().T.astype(np.float32).copy() for m in lin],
            "biases": [m.bias.detach().numpy().astype(np.float32).copy() for m in lin]}


def prior_from_net(net, mean, std, cfg: BoundaryTrainConfig, meta=None) -> BoundaryPrior:
    """The numpy :class:`BoundaryPrior` of a trained torch MLP."""
    return BoundaryPrior(mean=np.asarray(mean, np.float32), std=np.asarray(std, np.float32),
                         **_numpy_layers(net), gamma=cfg.gamma,
                         boundary_exponent=cfg.boundary_exponent, meta=dict(meta or {}))


def target_file(run_dir: str, stem: str, target: str, ext: str = ".npz") -> str:
    """``run_dir/STEM.npz`` for the class target, ``run_dir/STEM_TARGET.npz`` otherwise (the
    names of a run's checkpoints and exported models)."""
    suffix = "" if target == "class" else f"_{target}"
    return os.path.join(run_dir, f"{stem}{suffix}{ext}")


def run_files(run_dir: str, kind: str, target: str, resume: bool) -> tuple[str, str]:
    """The checkpoint and the export path of a ``kind`` ("prior" / "embedding") run for
    ``target`` in ``run_dir`` (created); without ``resume`` the checkpoint is removed, so
    the run starts afresh (the prepared scenes are deterministic and kept)."""
    os.makedirs(run_dir, exist_ok=True)
    ckpt = target_file(run_dir, {"prior": "checkpoint", "embedding": "embedding"}[kind], target,
                       ".pt")  # fmt: skip
    if not resume and os.path.exists(ckpt):
        os.remove(ckpt)
    return ckpt, target_file(run_dir, kind, target)


def _save_checkpoint(path: str, state: dict) -> None:
    import torch

    from ..io.atomic import atomic_path

    with atomic_path(path) as tmp:
        torch.save(state, tmp)


@dataclass
class TrainRun:
    """One training run's settings, paths and prepared scenes (:func:`train_run`)."""

    cfg: BoundaryTrainConfig
    checkpoint: str
    export: str
    scenes: list
    end: int  # the last epoch this call trains
    log: Callable[[str], None]
    meta: dict  # provenance for the exported model (files, synthetic scenes, config)


def train_run(
    run_dir: str,
    cfg: Optional[BoundaryTrainConfig],
    kind: str,
    *,
    files: Sequence[str] = TRAIN_FILES,
    root: str = "../shared/data",
    synthetic: Sequence = SYNTHETIC,
    resume: bool = True,
    stop_epoch: Optional[int] = None,
    log: Callable[[str], None] = print,
) -> TrainRun:
    """The run of :func:`train_boundary` (``kind="prior"``) / :func:`train_embedding`
    (``"embedding"``): their keywords are these. ``files`` under ``root`` and the
    ``synthetic`` scenes are the training data; ``resume``: continue from ``run_dir``'s
    checkpoint when present; ``stop_epoch``: stop after that epoch (a later call resumes)."""
    cfg = cfg if cfg is not None else BoundaryTrainConfig()
    _target(cfg.target)  # an unknown target fails before any work
    ckpt, export = run_files(run_dir, kind, cfg.target, resume)
    scenes = prepare_scenes(run_dir, files, root, cfg, synthetic, log)
    end = cfg.epochs if stop_epoch is None else min(cfg.epochs, int(stop_epoch))
    target = {"class": "ground-truth class change", "region": "refined teacher region change"}
    meta = {"config": asdict(cfg), "train_files": list(files),
            "synthetic": [list(t) for t in synthetic], "target": target[cfg.target],
            "attributes": list(ATTRIBUTE_SLOTS)}  # fmt: skip
    return TrainRun(cfg, ckpt, export, scenes, end, log, meta)


def train_boundary(run_dir: str, cfg: Optional[BoundaryTrainConfig] = None,
                   **run: Any) -> BoundaryPrior:  # fmt: skip
    """Train the prior in ``run_dir``; returns the exported prior (also ``prior.npz``,
    ``prior_region.npz`` for the region target). Keywords: :func:`train_run`'s."""
    import torch

    r = train_run(run_dir, cfg, "prior", **run)
    cfg, ckpt, log = r.cfg, r.checkpoint, r.log
    x, y = prepare_edges(r.scenes, cfg.target)
    mean, std = _standardisation(x)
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
    for ep in range(start, r.end):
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
        _save_checkpoint(ckpt, {"net": net.state_dict(), "opt": opt.state_dict(), "epoch": ep + 1})
        log(f"epoch {ep + 1}/{cfg.epochs} loss {total / max(len(yt), 1):.4f}")
        start = ep + 1
    meta = dict(r.meta, n_edges=int(len(y)), epochs_done=start, boundary_share=pos)
    prior = prior_from_net(net, mean, std, cfg, meta)
    prior.save(r.export)
    return prior


def train_embedding(run_dir: str, cfg: Optional[BoundaryTrainConfig] = None, *, dim: int = 4,
                    weight: float = 1.0, **run: Any) -> BoundaryEmbedding:  # fmt: skip
    """Train the Siamese per-voxel embedding (``||z_i - z_j||^2`` scores a boundary of
    ``cfg.target``, BCE on ``a * d2 - b``) in ``run_dir`` (``embedding[_region].pt`` /
    ``.npz``); attribute groups are dropped per scene and epoch (never per voxel: that
    would fake boundaries). Resumable and seeded per epoch as :func:`train_boundary`;
    keywords: :func:`train_run`'s."""
    import torch

    r = train_run(run_dir, cfg, "embedding", **run)
    cfg, ckpt, log = r.cfg, r.checkpoint, r.log
    v, off, e, y, es = prepare_voxels(r.scenes, cfg.target)
    mean, std = _standardisation(v)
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
    for ep in range(start, r.end):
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
        _save_checkpoint(ckpt, {"net": net.state_dict(), "ab": ab.detach(),
                                "opt": opt.state_dict(), "epoch": ep + 1})  # fmt: skip
        log(f"embedding epoch {ep + 1}/{cfg.epochs} loss {total / max(n_sc, 1):.4f}")
        start = ep + 1
    meta = dict(r.meta, n_edges=int(len(y)), epochs_done=start, dim=dim)
    emb = BoundaryEmbedding(mean=mean, std=std, **_numpy_layers(net), weight=weight, meta=meta)
    save_models(r.export, embedding=emb)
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
    vlab = cluster(g.replace(descriptors=desc), t, config=DEFAULT_CONFIG, threads=threads,
                   edge_weights=ew)  # fmt: skip
    return vlab[g.inverse]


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
