"""Time every native kernel against a plain numpy/scipy reference on a synthetic scan.

    python benchmarks/bench_kernels.py                      # 10M points, all kernels
    python benchmarks/bench_kernels.py --points 1000000 --only knn,voxelize
    python benchmarks/bench_kernels.py --list

Each kernel (threads=2 by default) and its reference run in the same invocation, each
in a fresh subprocess so that the peak RSS reported is that measurement's own
(``resource.getrusage().ru_maxrss``, which includes the loaded inputs; the input size is
printed next to it). Inputs (the cloud and derived arrays such as voxel grids or kNN
tables) are built once in a "prepare" subprocess and cached under benchmarks/data/
(git-ignored), keyed by point count and seed. The table is printed and appended, with
a machine description, to benchmarks/RESULTS.md.

Adding a kernel (the registry pattern; one call per kernel, nothing else to edit)::

    @register("my_kernel", needs=("cloud",), note="what is timed")
    def _my_kernel(inp, threads):            # inp: dict of cached inputs
        return (lambda: ops.my_kernel(inp["xyz"], threads=threads),   # timed kernel
                lambda: my_numpy_reference(inp["xyz"]))               # timed reference or None

The decorated function returns the two zero-argument callables; the harness times
each once (after building its inputs, which is not timed). ``needs`` names input
builders from ``INPUTS`` (add one with ``@input_builder("name")`` when a kernel needs
something new, e.g. a graph).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
from _bench_common import cpu_model, overseg_env, use_overseg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
use_overseg()

from overseg import ops  # noqa: E402

DATA_DIR = HERE / "data"
RESULTS = HERE / "RESULTS.md"

# ---------------------------------------------------------------- registry

CASES: dict[str, dict] = {}
INPUTS: dict[str, Callable] = {}


def register(name: str, *, needs: tuple[str, ...] = ("cloud",), note: str = ""):
    def deco(fn):
        CASES[name] = {"fn": fn, "needs": needs, "note": note}
        return fn

    return deco


def input_builder(name: str, *, deps: tuple[str, ...] = ("cloud",)):
    def deco(fn):
        INPUTS[name] = {"fn": fn, "deps": deps}
        return fn

    return deco


class Inputs(dict):
    """Lazily built, disk-cached inputs shared by the measurements of one run."""

    def __init__(self, n_points: int, seed: int):
        super().__init__()
        self.n_points, self.seed = n_points, seed
        self.dir = DATA_DIR / f"kernels_n{n_points}_s{seed}"
        self.dir.mkdir(parents=True, exist_ok=True)

    def need(self, name: str) -> None:
        if name in self.loaded_groups():
            return
        spec = INPUTS[name]
        for d in spec["deps"]:
            self.need(d)
        path = self.dir / f"{name}.npz"
        if path.exists():
            with np.load(path) as z:
                self.update({k: z[k] for k in z.files})
        else:
            arrays = spec["fn"](self)
            np.savez(path, **arrays)
            self.update(arrays)
        self.setdefault("_groups", set()).add(name)

    def loaded_groups(self):
        return self.get("_groups", set())


# ---------------------------------------------------------------- inputs


def _builtin_scene(n: int, seed: int):
    """Terrain + box buildings + scattered poles (used when overseg.synthetic is absent)."""
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / 40.0))  # ~40 pts/m^2 on the ground
    n_ground = int(n * 0.6)
    xy = rng.random((n_ground, 2)) * side
    z = 2.0 * np.sin(xy[:, 0] / 37.0) + 1.5 * np.cos(xy[:, 1] / 23.0)
    parts, labels = [np.c_[xy, z]], [np.zeros(n_ground, np.int64)]
    n_box = n - n_ground
    n_b = max(1, int(side / 25) ** 2)
    centres = rng.random((n_b, 2)) * side
    sizes = rng.uniform(6, 20, (n_b, 3))
    which = rng.integers(0, n_b, n_box)
    face = rng.integers(0, 5, n_box)
    u, v = rng.random(n_box), rng.random(n_box)
    c, s = centres[which], sizes[which]
    x = c[:, 0] + np.where(face == 0, 0, np.where(face == 1, s[:, 0], u * s[:, 0]))
    y = c[:, 1] + np.where(face == 2, 0, np.where(face == 3, s[:, 1], v * s[:, 1]))
    zz = np.where(face == 4, s[:, 2], np.where(face < 2, v, u) * s[:, 2])
    parts.append(np.c_[x, y, zz])
    labels.append(np.where(face == 4, 2, 1).astype(np.int64))
    xyz = np.concatenate(parts) + rng.normal(0, 0.02, (n, 3))
    lab = np.concatenate(labels)
    perm = rng.permutation(n)
    return xyz[perm], lab[perm], rng.random(n).astype(np.float32)


@input_builder("cloud", deps=())
def _cloud(inp: Inputs):
    try:
        from overseg import synthetic

        pc = synthetic.generate_scene("urban", n_points=inp.n_points, seed=inp.seed)
        xyz = np.asarray(pc.xyz, dtype=np.float64)
        labels = np.asarray(
            pc.labels if pc.labels is not None else np.zeros(len(xyz)), dtype=np.int64
        )
        inten = np.asarray(pc.attributes.get("intensity", np.zeros(len(xyz))), dtype=np.float32)
        source = "overseg.synthetic.generate_scene('urban')"
    except (ImportError, AttributeError):
        xyz, labels, inten = _builtin_scene(inp.n_points, inp.seed)
        source = "built-in terrain+boxes"
    return {"xyz": xyz, "labels": labels, "intensity": inten, "source": np.array(source)}


@input_builder("knn16")
def _knn16(inp: Inputs):
    idx, _ = ops.knn(inp["xyz"], 16, threads=0)
    return {"knn16": idx}


@input_builder("voxels")
def _voxels(inp: Inputs):
    g = ops.voxelize(inp["xyz"], 0.1, threads=0)
    lab = ops.voxel_majority(inp["labels"], g)
    return {
        "vox_coords": g.coords,
        "vox_means": g.means,
        "vox_inverse": g.inverse,
        "vox_labels": lab,
    }


@input_builder("voxel_graph", deps=("cloud", "voxels"))
def _voxel_graph(inp: Inputs):
    means = inp["vox_means"]
    idx, _ = ops.knn(means, 10, threads=0)
    edges = ops.symmetric_edges(idx)
    feats = ops.geometric_features(means, idx).as_array()
    cell = np.floor(means[:, :2] / 4.0).astype(np.int64)
    cell -= cell.min(axis=0)
    region = cell[:, 0] * (cell[:, 1].max() + 1) + cell[:, 1]
    region = np.unique(region, return_inverse=True)[1].reshape(-1)
    return {"vox_knn10": idx, "vox_edges": edges, "vox_feats": feats, "vox_region": region}


@input_builder("bev", deps=("cloud",))
def _bev(inp: Inputs):
    r = ops.rasterize_bev(inp["xyz"], 0.5, threads=0)
    h, w = r.image.shape[:2]
    rng = np.random.default_rng(1)
    blocks = rng.integers(-1, 5000, ((h + 15) // 16, (w + 15) // 16))
    label_image = np.kron(blocks, np.ones((16, 16), np.int64))[:h, :w]
    return {"bev_pixel_index": r.pixel_index, "bev_label_image": label_image}


# ---------------------------------------------------------------- references


def voxelize_ref(xyz, size):
    """floor + np.unique on packed integer keys (inverse and counts)."""
    c = np.floor(xyz / size).astype(np.int64)
    c -= c.min(axis=0)
    span = c.max(axis=0) + 1
    key = (c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return inverse, counts


def knn_edges_ref(xyz, k):
    from scipy.spatial import cKDTree

    _, idx = cKDTree(xyz).query(xyz, k + 1, workers=2)
    n = len(xyz)
    rows = np.repeat(np.arange(n, dtype=np.int64), k)
    cols = idx[:, 1:].reshape(-1).astype(np.int64)
    a, b = np.minimum(rows, cols), np.maximum(rows, cols)
    key = np.unique(a * n + b)
    return np.stack([key // n, key % n], axis=1)


def features_ref(xyz, idx, chunk=500_000):
    """Batched numpy: gather, covariance by einsum, np.linalg.eigh, SPG formulas."""
    n = len(xyz)
    out = np.empty((n, 4), np.float32)
    for s in range(0, n, chunk):
        nb = idx[s : s + chunk]
        pts = np.concatenate([xyz[s : s + chunk, None, :], xyz[np.maximum(nb, 0)]], axis=1)
        d = pts - pts.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", d, d) / pts.shape[1]
        w, v = np.linalg.eigh(cov)
        lam = np.maximum(w[:, ::-1], 0)
        sq = np.sqrt(lam) + 1e-300
        u = (np.abs(v[:, :, ::-1]) * lam[:, None, :]).sum(axis=2)
        out[s : s + chunk, 0] = (sq[:, 0] - sq[:, 1]) / sq[:, 0]
        out[s : s + chunk, 1] = (sq[:, 1] - sq[:, 2]) / sq[:, 0]
        out[s : s + chunk, 2] = sq[:, 2] / sq[:, 0]
        out[s : s + chunk, 3] = np.abs(u[:, 2]) / (np.linalg.norm(u, axis=1) + 1e-300)
    return out


def bev_ref(xyz, pixel, intensity):
    lo = xyz[:, :2].min(axis=0)
    col = np.floor((xyz[:, 0] - lo[0]) / pixel).astype(np.int64)
    row_s = np.floor((xyz[:, 1] - lo[1]) / pixel).astype(np.int64)
    h, w = row_s.max() + 1, col.max() + 1
    pix = (h - 1 - row_s) * w + col
    count = np.bincount(pix, minlength=h * w)
    zmax = np.full(h * w, -np.inf)
    np.maximum.at(zmax, pix, xyz[:, 2])
    zmin = np.full(h * w, np.inf)
    np.minimum.at(zmin, pix, xyz[:, 2])
    mean_i = np.bincount(pix, weights=intensity, minlength=h * w) / np.maximum(count, 1)
    return np.stack([zmax, zmin, count, mean_i], -1).reshape(h, w, 4), pix


def morton_ref(coords):
    c = (coords - coords.min(axis=0)).astype(np.uint64)
    code = np.zeros(len(c), np.uint64)
    for b in range(21):
        for a in range(3):
            code |= ((c[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + (2 - a))
    return code


def _pack(c, span):
    return (c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]


def kernel_map_ref(coords):
    c = coords.astype(np.int64) - coords.min(axis=0) + 1
    span = c.max(axis=0) + 2
    key = _pack(c, span)
    order = np.argsort(key)
    sk = key[order]
    out = np.full((len(c), 27), -1, np.int64)
    j = 0
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                q = _pack(c + [dx, dy, dz], span)
                pos = np.minimum(np.searchsorted(sk, q), len(sk) - 1)
                hit = sk[pos] == q
                out[hit, j] = order[pos[hit]]
                j += 1
    return out


def downsample_ref(coords, stride=2):
    p = np.floor_divide(coords.astype(np.int64), stride)
    p -= p.min(axis=0)
    key = _pack(p, p.max(axis=0) + 1)
    _, inv = np.unique(key, return_inverse=True)
    return inv


def split_components_ref(edges, region, label):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(region)
    keep = (region[edges[:, 0]] == region[edges[:, 1]]) & (label[edges[:, 0]] == label[edges[:, 1]])
    e = edges[keep]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def oracle_ref(labels, sp):
    ok = labels >= 0
    lab, s = labels[ok], sp[ok]
    nl = lab.max() + 1
    counts = np.bincount(s * nl + lab, minlength=(sp.max() + 1) * nl).reshape(-1, nl)
    return counts.max(axis=1).sum() / max(ok.sum(), 1) * 100


def boundary_ref(labels, sp, edges):
    ok = (labels[edges[:, 0]] >= 0) & (labels[edges[:, 1]] >= 0)
    e = edges[ok]
    n = len(labels)
    gt = labels[e[:, 0]] != labels[e[:, 1]]
    pr = sp[e[:, 0]] != sp[e[:, 1]]

    def dilate(mask):
        node = np.zeros(n, bool)
        node[e[mask, 0]] = True
        node[e[mask, 1]] = True
        return node[e[:, 0]] | node[e[:, 1]]

    br = (gt & dilate(pr)).sum() / max(gt.sum(), 1) * 100
    bp = (pr & dilate(gt)).sum() / max(pr.sum(), 1) * 100
    return br, bp


def _directed(idx):
    rows = np.repeat(np.arange(len(idx), dtype=np.int64), idx.shape[1])
    cols = idx.reshape(-1)
    keep = cols >= 0
    return np.stack([rows[keep], cols[keep]], 1)


# ---------------------------------------------------------------- cases


@register("voxelize", note="0.1 m voxels vs numpy floor + unique(packed keys)")
def _case_voxelize(inp, threads):
    xyz = inp["xyz"]
    return (lambda: ops.voxelize(xyz, 0.1, threads=threads), lambda: voxelize_ref(xyz, 0.1))


@register("knn", note="k=16 vs scipy cKDTree build + query(k=17, workers=2)")
def _case_knn(inp, threads):
    from scipy.spatial import cKDTree

    xyz = inp["xyz"]
    return (
        lambda: ops.knn(xyz, 16, threads=threads),
        lambda: cKDTree(xyz).query(xyz, 17, workers=2),
    )


@register("knn_query", note="k=4, 1M queries vs cKDTree query(workers=2)")
def _case_knn_query(inp, threads):
    from scipy.spatial import cKDTree

    xyz = inp["xyz"]
    rng = np.random.default_rng(3)
    q = xyz[rng.integers(0, len(xyz), min(len(xyz), 1_000_000))] + rng.normal(
        0, 0.05, (min(len(xyz), 1_000_000), 3)
    )
    return (
        lambda: ops.knn_query(xyz, q, 4, threads=threads),
        lambda: cKDTree(xyz).query(q, 4, workers=2),
    )


@register("knn_edges", note="k=16 symmetric edges vs cKDTree + numpy unique pairs")
def _case_knn_edges(inp, threads):
    xyz = inp["xyz"]
    return (lambda: ops.knn_edges(xyz, 16, threads=threads), lambda: knn_edges_ref(xyz, 16))


@register(
    "geometric_features",
    needs=("cloud", "knn16"),
    note="k=16 neighbourhoods vs numpy einsum + eigh",
)
def _case_features(inp, threads):
    xyz, idx = inp["xyz"], inp["knn16"]
    return (
        lambda: ops.geometric_features(xyz, idx, threads=threads),
        lambda: features_ref(xyz, idx),
    )


@register("rasterize_bev", note="0.25 m pixels, intensity channel vs numpy bincount/maximum.at")
def _case_bev(inp, threads):
    xyz, inten = inp["xyz"], inp["intensity"]
    return (
        lambda: ops.rasterize_bev(xyz, 0.25, attrs=inten, threads=threads),
        lambda: bev_ref(xyz, 0.25, inten.astype(np.float64)),
    )


@register(
    "lift_masks",
    needs=("cloud", "bev"),
    note="per-point lookup of a BEV label image vs numpy indexing",
)
def _case_lift(inp, threads):
    img, pix = inp["bev_label_image"], inp["bev_pixel_index"]

    def ref():
        flat = img.reshape(-1)
        return np.where(pix >= 0, flat[np.maximum(pix, 0)], -1)

    return (lambda: ops.lift_masks(img, pix, threads=threads), ref)


@register(
    "serialize",
    needs=("cloud", "voxels"),
    note="z-order codes of 0.1 m voxel coords vs numpy bit loop",
)
def _case_serialize(inp, threads):
    c = inp["vox_coords"]
    return (lambda: ops.serialize(c, "z", threads=threads), lambda: morton_ref(c))


@register(
    "kernel_map",
    needs=("cloud", "voxels"),
    note="3x3x3 neighbour map of voxels vs numpy searchsorted",
)
def _case_kernel_map(inp, threads):
    c = inp["vox_coords"]
    return (lambda: ops.kernel_map(c, threads=threads), lambda: kernel_map_ref(c))


@register("downsample_map", needs=("cloud", "voxels"), note="stride-2 parents vs numpy unique")
def _case_downsample(inp, threads):
    c = inp["vox_coords"]
    return (lambda: ops.downsample_map(c, 2, threads=threads), lambda: downsample_ref(c))


@register(
    "split_components",
    needs=("cloud", "voxels", "voxel_graph"),
    note="voxel kNN graph, 4 m cells x label vs scipy connected_components",
)
def _case_split(inp, threads):
    e, reg, lab = inp["vox_edges"], inp["vox_region"], inp["vox_labels"]
    return (
        lambda: ops.split_components(e, reg, lab, threads=threads),
        lambda: split_components_ref(e, reg, lab),
    )


@register(
    "merge_small",
    needs=("cloud", "voxels", "voxel_graph"),
    note="min_size 20 on the split pieces (no reference)",
)
def _case_merge(inp, threads):
    e, reg, lab = inp["vox_edges"], inp["vox_region"], inp["vox_labels"]
    pieces = ops.split_components(e, reg, lab)
    return (lambda: ops.merge_small(e, pieces, lab, 20, threads=threads), None)


@register(
    "cluster_superpoints",
    needs=("cloud", "voxels", "voxel_graph"),
    note=("exact greedy (coarsen=None), voxel graph, geometric features, "
          "1 superpoint / 50 voxels (no reference)"),
)
def _case_cluster(inp, threads):
    e, f = inp["vox_edges"], inp["vox_feats"]
    target = max(1, len(f) // 50)
    return (lambda: ops.cluster_superpoints(e, f, n_superpoints=target, threads=threads), None)


@register(
    "cluster_coarsen",
    needs=("cloud", "voxels", "voxel_graph"),
    note=("cluster_superpoints(coarsen=2) vs the exact greedy (reference column); "
          "segment() uses coarsen=1.5"),
)
def _case_cluster_coarsen(inp, threads):
    e, f = inp["vox_edges"], inp["vox_feats"]
    target = max(1, len(f) // 50)
    return (
        lambda: ops.cluster_superpoints(e, f, n_superpoints=target, coarsen=2.0, threads=threads),
        lambda: ops.cluster_superpoints(e, f, n_superpoints=target, threads=threads),
    )


@register(
    "oracle_accuracy",
    needs=("cloud", "voxels", "voxel_graph"),
    note="voxel labels vs 4 m cells, numpy bincount",
)
def _case_ooa(inp, threads):
    lab, sp = inp["vox_labels"], inp["vox_region"]
    return (lambda: ops.oracle_accuracy(lab, sp, threads=threads), lambda: oracle_ref(lab, sp))


@register(
    "boundary_metrics",
    needs=("cloud", "voxels", "voxel_graph"),
    note="directed voxel kNN k=10 edges, numpy dilation",
)
def _case_br(inp, threads):
    lab, sp = inp["vox_labels"], inp["vox_region"]
    e = _directed(inp["vox_knn10"])
    return (
        lambda: ops.boundary_metrics(lab, sp, e, threads=threads),
        lambda: boundary_ref(lab, sp, e),
    )


# ---------------------------------------------------------------- measurement


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _rss_mb() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def worker(args) -> None:
    inp = Inputs(args.points, args.seed)
    case = CASES[args.case]
    for need in case["needs"]:
        inp.need(need)
    if args.which == "prepare":
        print(json.dumps({"ok": True, "source": str(inp.get("source", ""))}))
        return
    kernel, reference = case["fn"](inp, args.threads)
    fn = kernel if args.which == "kernel" else reference
    if fn is None:
        print(json.dumps({"skipped": True}))
        return
    before = _rss_mb()
    t0 = time.perf_counter()
    fn()
    dt = time.perf_counter() - t0
    print(json.dumps({"seconds": dt, "peak_rss_mb": _peak_rss_mb(), "rss_before_mb": before}))


def _run_sub(argv: list[str], timeout: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), *argv]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=overseg_env())
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:.0f} s"}
    if p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-1:] or ["?"]
        return {"error": tail[0][:120]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def machine_description() -> str:
    cpu = cpu_model(platform.processor() or platform.machine())
    mem = ""
    try:
        with open("/proc/meminfo") as f:
            mem = f"{int(f.readline().split()[1]) / 2**20:.0f} GiB RAM, "
    except OSError:
        pass
    load = ""
    if hasattr(os, "getloadavg"):
        load = "load average at start %.1f / %.1f / %.1f (1/5/15 min)" % os.getloadavg()
    return (f"{cpu}, {os.cpu_count()} logical cores, {mem}Python {platform.python_version()}, "
            f"numpy {np.__version__}; {load}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated case names")
    ap.add_argument("--skip-reference", action="store_true")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per measurement, seconds")
    ap.add_argument(
        "--no-append", action="store_true", help="print only; do not append to RESULTS.md"
    )
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--which", choices=["prepare", "kernel", "reference"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        worker(args)
        return 0
    if args.list:
        for name, c in CASES.items():
            print(f"{name:22s} {c['note']}")
        return 0
    names = [s for s in args.only.split(",") if s] or list(CASES)
    unknown = [s for s in names if s not in CASES]
    if unknown:
        print(f"unknown case(s): {', '.join(unknown)}; see --list", file=sys.stderr)
        return 2
    command = "python benchmarks/bench_kernels.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    started = _dt.datetime.now(_dt.timezone.utc)
    machine = machine_description()
    common = [
        "--points",
        str(args.points),
        "--seed",
        str(args.seed),
        "--threads",
        str(args.threads),
    ]
    rows, source = [], ""
    for name in names:
        prep = _run_sub([*common, "--case", name, "--which", "prepare"], args.timeout)
        if "error" in prep:
            rows.append((name, prep, {}))
            print(f"{name}: prepare failed: {prep['error']}", file=sys.stderr)
            continue
        source = prep.get("source", source)
        k = _run_sub([*common, "--case", name, "--which", "kernel"], args.timeout)
        r = (
            {"skipped": True}
            if args.skip_reference
            else _run_sub([*common, "--case", name, "--which", "reference"], args.timeout)
        )
        rows.append((name, k, r))
        print(f"{name}: kernel {k} reference {r}", file=sys.stderr, flush=True)

    def cell_t(m):
        if "error" in m:
            return "error: " + m["error"]
        return "—" if m.get("skipped") or "seconds" not in m else f"{m['seconds']:.2f}"

    def cell_m(m):
        return f"{m['peak_rss_mb']:.0f}" if "peak_rss_mb" in m else "—"

    lines = [
        f"## Kernels vs numpy/scipy references — {started:%Y-%m-%d %H:%M} UTC",
        "",
        f"Machine: {machine}.",
        f"Command: `{command}`. Cloud: {args.points:,} points ({source}), seed {args.seed}; "
        f"kernels with threads={args.threads}; each measurement in its own subprocess "
        "(peak RSS includes the loaded inputs).",
        "",
        "| kernel | what | kernel s | reference s | speed-up | kernel peak RSS MB "
        "| reference peak RSS MB |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, k, r in rows:
        ratio = "—"
        if "seconds" in k and "seconds" in r and k["seconds"] > 0:
            ratio = f"{r['seconds'] / k['seconds']:.1f}x"
        lines.append(
            f"| {name} | {CASES[name]['note']} | {cell_t(k)} | {cell_t(r) if r else '—'} "
            f"| {ratio} | {cell_m(k)} | {cell_m(r) if r else '—'} |"
        )
    table = "\n".join(lines) + "\n"
    print(table)
    if not args.no_append:
        with open(RESULTS, "a") as f:
            f.write("\n" + table)
        print(f"appended to {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
