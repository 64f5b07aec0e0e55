"""Semantic consistency of embeddings (the paper's Figure 4): how often a point's nearest
neighbours in embedding space share its label, within its block, across blocks and at
chance level."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import (
    as_float_matrix,
    as_index_array,
    as_list,
    as_path,
    check_count,
    check_mapping,
    check_positive,
    describe,
)

__all__ = ["feature_consistency", "block_ids", "plot_consistency"]


def feature_consistency(
    embeddings: Any,
    labels: Any,
    blocks: Any,
    *,
    ks: Sequence[int] = (1, 5, 10),
    queries_per_class: int = 200,
    pool_size: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Semantic consistency of embeddings (the paper's Figure 4).

    For each class, up to ``queries_per_class`` labeled query points are drawn; for each
    query the share of its top-k nearest neighbours (Euclidean distance in embedding space)
    that carry its label is measured, with neighbours drawn from

    * ``same_block``: the other labeled points of the query's block,
    * ``cross_block``: labeled points of the other blocks,
    * ``random``: k labeled points drawn at random from the whole scene (no embedding: the
      chance level set by the class frequencies).

    Each candidate pool is subsampled to ``pool_size`` points (seeded), so that the three
    settings compare pools of equal size. Ignored points (-1) are never queries or
    candidates.

    Returns
    -------
    dict: ``classes`` (ids present), ``ks``, ``per_class[setting][k]`` -> list of shares
    (percent, one per class; NaN when a class has no candidates), ``mean[setting][k]`` (mean
    over classes), ``queries`` per class.
    """
    emb = as_float_matrix(
        embeddings, "embeddings", dtypes=(np.float32,), default_dtype=np.float32
    )
    lab = as_index_array(labels, "labels", length=len(emb), low=-1)
    blk = as_index_array(blocks, "blocks", length=len(emb))
    ks = sorted(check_count(k_, "ks") for k_ in as_list(ks, "ks", "a list of k values"))
    if not ks:
        raise InputError("ks: expected at least one k")
    kmax = ks[-1]
    rng = np.random.default_rng(seed)
    labeled = np.flatnonzero(lab >= 0)
    classes = [int(c) for c in np.unique(lab[labeled])]
    settings = ("same_block", "cross_block", "random")
    per_class: dict[str, dict[int, list[float]]] = {s_: {k_: [] for k_ in ks} for s_ in settings}
    nq = []
    by_block: dict[int, np.ndarray] = {}
    for b in np.unique(blk[labeled]):
        by_block[int(b)] = labeled[blk[labeled] == b]

    def shares(q: int, pool: np.ndarray) -> np.ndarray | None:
        pool = pool[pool != q]
        if len(pool) == 0:
            return None
        if len(pool) > pool_size:
            pool = rng.choice(pool, pool_size, replace=False)
        d = ((emb[pool] - emb[q]) ** 2).sum(axis=1)
        kk = min(kmax, len(pool))
        nn = pool[np.argsort(d, kind="stable")[:kk]]
        same = (lab[nn] == lab[q]).astype(np.float64)
        return np.array([same[: min(k_, kk)].mean() for k_ in ks])

    for c in classes:
        members = labeled[lab[labeled] == c]
        qs = (
            members
            if len(members) <= queries_per_class
            else rng.choice(members, queries_per_class, replace=False)
        )
        nq.append(int(len(qs)))
        acc = {s_: [] for s_ in settings}
        for q in qs:
            b = int(blk[q])
            r = shares(int(q), by_block[b])
            if r is not None:
                acc["same_block"].append(r)
            others = labeled[blk[labeled] != b]
            r = shares(int(q), others)
            if r is not None:
                acc["cross_block"].append(r)
            rnd = (
                rng.choice(labeled[labeled != q], min(kmax, len(labeled) - 1), replace=False)
                if len(labeled) > 1
                else []
            )
            if len(rnd):
                same = (lab[rnd] == c).astype(np.float64)
                acc["random"].append(np.array([same[:k_].mean() for k_ in ks]))
        for s_ in settings:
            arr = np.array(acc[s_]) if acc[s_] else None
            for i, k_ in enumerate(ks):
                per_class[s_][k_].append(
                    float(100.0 * arr[:, i].mean()) if arr is not None else float("nan")
                )
    mean = {
        s_: {k_: float(np.nanmean(per_class[s_][k_])) if classes else float("nan") for k_ in ks}
        for s_ in settings
    }
    return {"classes": classes, "ks": ks, "per_class": per_class, "mean": mean, "queries": nq}


def block_ids(xyz: Any, block_size: float) -> np.ndarray:
    """Square xy blocks of ``block_size`` metres: (N,) int64 block id per point."""
    block_size = check_positive(block_size, "block_size")
    p = as_float_matrix(xyz, "xyz").astype(np.float64, copy=False)
    if p.shape[1] < 2:
        raise InputError(f"xyz: expected shape (N, 2+), got {describe(p)}")
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    q = np.floor(
        (p[:, :2] - p[:, :2].min(axis=0)) / check_positive(block_size, "block_size")
    ).astype(np.int64)
    _, inv = np.unique(q, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def plot_consistency(fc: dict[str, Any], path: str, class_names: Sequence[str] = ()) -> None:
    """Bar charts (one panel per k) of :func:`feature_consistency` results, as PNG."""
    from PIL import Image, ImageDraw, ImageFont

    settings = ("same_block", "cross_block", "random")
    colors = {
        "same_block": (31, 119, 180),
        "cross_block": (255, 127, 14),
        "random": (160, 160, 160),
    }
    check_mapping(fc, "fc", ("classes", "ks", "mean", "per_class"), "a feature_consistency() dict")
    path = as_path(path, "path")
    class_names = as_list(class_names, "class_names", "a list of class names")
    classes = fc["classes"]
    names = [class_names[c] if c < len(class_names) else str(c) for c in classes] + ["mean"]
    ks = fc["ks"]
    bw, gap, ml, mt, mb, ph = 14, 16, 50, 40, 70, 260
    pw = max(330, len(names) * (3 * bw + gap) + gap)
    width, height = len(ks) * (pw + ml + 20) + 10, mt + ph + mb + 30
    img = Image.new("RGB", (width, height), (255, 255, 255))
    dr = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    for pi, k_ in enumerate(ks):
        x0, y0 = 10 + pi * (pw + ml + 20) + ml, mt
        dr.rectangle([x0, y0, x0 + pw, y0 + ph], outline=(0, 0, 0))
        dr.text(
            (x0 + pw / 2 - 60, 12), f"Top-{k_} semantic consistency (%)", fill=(0, 0, 0), font=font
        )
        for v in range(0, 101, 20):
            y = y0 + ph - v / 100 * ph
            dr.line([x0 - 4, y, x0, y], fill=(0, 0, 0))
            dr.line([x0 + 1, y, x0 + pw - 1, y], fill=(232, 232, 232))
            dr.text((x0 - 30, y - 6), str(v), fill=(0, 0, 0), font=font)
        for ci, nm in enumerate(names):
            gx = x0 + gap + ci * (3 * bw + gap)
            for si, s_ in enumerate(settings):
                val = (
                    fc["mean"][s_][k_]
                    if nm == "mean" and ci == len(classes)
                    else fc["per_class"][s_][k_][ci]
                )
                if val != val:  # NaN
                    continue
                top = y0 + ph - val / 100 * ph
                dr.rectangle([gx + si * bw, top, gx + (si + 1) * bw - 2, y0 + ph], fill=colors[s_])
            dr.text((gx, y0 + ph + 6), nm[:10], fill=(0, 0, 0), font=font)
        ly = y0 + ph + 30
        for si, s_ in enumerate(settings):
            lx = x0 + si * 105
            dr.rectangle([lx, ly, lx + 12, ly + 10], fill=colors[s_])
            dr.text((lx + 16, ly - 1), s_.replace("_", " "), fill=(0, 0, 0), font=font)
    img.save(path, format="PNG")
