"""Digests of overseg's outputs, to show that a refactor or a kernel change keeps them
bit-identical.

    PYTHONPATH=python python tools/output_digests.py -o before.json [--big]
    PYTHONPATH=python python tools/output_digests.py -o after.json --compare before.json

Covers, on every labeled scan of ../shared/data (when present) and on generated scenes:
geometric and learned labels at one count and for nested levels, with and without point
attributes; the voxel descriptors that the clustering sees; tiled in-memory runs with levels
and graphs; a streamed file run. ``--big`` adds the 10M-point benchmark cloud (the cloud of
benchmarks/bench_segment.py: synthetic urban, seed 0, UTM offset). Only public names are
used, so the script runs unchanged before and after a move of internals.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        if isinstance(a, (list, tuple)):
            h.update(digest(*a).encode())
            continue
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def scans() -> list[Path]:
    if not SHARED.is_dir():
        return []
    out = sorted(p for p in SHARED.rglob("*.la[sz]") if "copc" not in p.name)
    return out


def attribute_columns(cloud) -> np.ndarray | None:
    cols = [
        np.asarray(cloud.attributes[n], np.float64)
        for n in ("intensity", "red", "green", "blue")
        if n in cloud.attributes
    ]
    return np.stack(cols, 1) if cols else None


def run(big: bool) -> dict[str, str]:
    import overseg
    from overseg import synthetic

    try:
        from overseg import pipeline

        def voxel_descriptors(xyz, feats, *, voxel_size, model, threads):
            provider = pipeline.resolve(model)
            g = pipeline.voxelize(xyz, feats, voxel_size=voxel_size, threads=threads)
            g = pipeline.neighbours(g, provider=provider, threads=threads)
            g = pipeline.describe(g, spatial_scale=1.0, provider=provider, threads=threads)
            return g.replace(edges=g.edges.astype(np.int64))
    except ImportError:  # before the pipeline package
        from overseg._pipeline import voxel_descriptors
    from overseg.tiles import segment_files, segment_tiles

    out: dict[str, str] = {}
    clouds = [(p.relative_to(SHARED).as_posix(), overseg.load(p)) for p in scans()]
    for kind, n in (("urban", 300_000), ("street", 200_000), ("indoor", 200_000)):
        clouds.append(
            (
                f"synthetic_{kind}",
                synthetic.generate_scene(kind, n_points=n, seed=3, utm_offset=True),
            )
        )
    for name, cloud in clouds:
        xyz = cloud.xyz
        feats = attribute_columns(cloud)
        for model in (None, "default"):
            tag = f"{name}|{model}"
            out[f"{tag}|1050"] = digest(overseg.segment(xyz, 1050, model=model, threads=2))
            out[f"{tag}|levels"] = digest(
                overseg.segment(xyz, [4000, 1000, 250], model=model, threads=2)
            )
            if feats is not None:
                out[f"{tag}|1050|attrs"] = digest(
                    overseg.segment(xyz, 1050, model=model, features=feats, threads=2)
                )
            vs = overseg.choose_voxel_size(xyz, model=model)
            vd = voxel_descriptors(xyz, feats, voxel_size=vs, model=model, threads=2)
            out[f"{tag}|descriptors"] = digest(
                vd.inverse, vd.means, vd.counts, vd.edges, vd.descriptors
            )
        print(f"  {name}: done", file=sys.stderr, flush=True)

    cloud = synthetic.generate_scene("urban", n_points=300_000, seed=5, utm_offset=True)
    for model in (None, "default"):
        labels, graphs = segment_tiles(
            cloud.xyz,
            [6000, 1500, 300],
            tile_size=50.0,
            model=model,
            return_graphs=True,
            graph_labels=cloud.labels,
        )
        out[f"tiles|{model}|levels"] = digest(labels)
        out[f"tiles|{model}|graphs"] = digest(
            [
                digest(
                    *[
                        np.asarray(v)
                        for _, v in sorted(vars(g).items())
                        if isinstance(v, np.ndarray)
                    ]
                )
                for g in graphs
            ]
        )
        out[f"tiles|{model}|1500"] = digest(
            segment_tiles(cloud.xyz, 1500, tile_size=50.0, model=model)
        )
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "scan.laz"
        overseg.save(src, cloud)
        dst = Path(tmp) / "out"
        segment_files(src, dst, [6000, 1500], tile_size=50.0)
        got = overseg.load(next(dst.glob("*.la[sz]")))
        out["files|geometric"] = digest(
            *[got.attributes[k] for k in sorted(got.attributes) if k.startswith("superpoint")]
        )
    if big:
        t = time.perf_counter()
        cloud = synthetic.generate_scene("urban", n_points=10_000_000, seed=0, utm_offset=True)
        print(
            f"  10M cloud generated in {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True
        )
        for model in (None, "default"):
            out[f"10M|{model}|10000"] = digest(
                overseg.segment(cloud.xyz, 10000, model=model, threads=2)
            )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--compare", help="an earlier output of this script")
    ap.add_argument("--big", action="store_true", help="add the 10M-point benchmark cloud")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    got = run(args.big)
    Path(args.output).write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(f"{len(got)} digests -> {args.output}")
    if args.compare:
        ref = json.loads(Path(args.compare).read_text())
        common = sorted(set(ref) & set(got))
        diff = [k for k in common if ref[k] != got[k]]
        print(
            f"compared {len(common)} digests: {len(common) - len(diff)} identical, "
            f"{len(diff)} differ"
        )
        for k in diff:
            print("  differs:", k)
        for k in sorted(set(ref) ^ set(got)):
            print("  only in one run:", k)
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
