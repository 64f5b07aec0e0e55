"""Digests of generate_scene outputs over ~30 argument combinations (bit-identity check).

Run from the repository root::

    PYTHONPATH=python python tests/synthetic/scene_digests.py -o before.json
    PYTHONPATH=python python tests/synthetic/scene_digests.py -o after.json --compare before.json

Each entry hashes xyz, labels, every attribute (name, dtype, bytes) and the meta (repr of
sorted items, numpy arrays by their bytes). Not collected by pytest (no ``test_`` prefix).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

#: (n_points, seed, extent, utm_offset, kwargs) every scene kind is generated with
EVERY_KIND = [
    (0, 0, None, False, {}),
    (1, 0, None, False, {}),
    (997, 3, None, False, {}),
    (40_000, 0, None, False, {}),
    (40_000, 0, None, False, {"rgb": True}),
    (40_000, 7, None, True, {"rgb": True}),
    # more than one 2**21-point processing chunk
    (2_200_000, 1, None, False, {"rgb": True}),
]
#: and the combinations of one kind
PER_KIND = {
    "urban": [
        (30_000, 1, (50.0, 80.0), False, {}),
        (30_000, 2, (100.0, 200.0, 150.0, 260.0), False, {"rgb": True}),
        (30_000, 2, 70.0, (1000.0, 2000.0, 30.0), {}),
        (30_000, 4, None, False, {"density": 10.0, "noise": 0.0}),
        (30_000, 5, None, True, {"density": 60.0, "noise": 0.05, "rgb": True}),
        (60_000, 9, (120.0,), False, {"rgb": True}),
    ],
    "street": [
        (30_000, 1, 25.0, False, {}),
        (30_000, 2, None, (1000.0, 2000.0, 30.0), {"density": 2000.0}),
        (30_000, 4, None, False, {"noise": 0.0, "rgb": True}),
        (30_000, 5, (40.0, 10.0, 90.0, 20.0), False, {"rgb": True}),
    ],
    "indoor": [
        (30_000, 1, (12.0, 9.0), False, {}),
        (30_000, 2, None, False, {"density": 8000.0, "noise": 0.0, "rgb": True}),
        (30_000, 4, (0.0, 0.0, 20.0, 6.0), (10.0, 20.0, 1.0), {"noise": 0.01}),
    ],
}
#: (kind, n_points, seed, extent, utm_offset, kwargs)
COMBOS = [(kind, *c) for kind, own in PER_KIND.items() for c in EVERY_KIND + own]


def _meta_digest(meta) -> str:
    h = hashlib.sha256()
    for k in sorted(meta):
        v = meta[k]
        h.update(k.encode())
        if isinstance(v, np.ndarray):
            h.update(str(v.dtype).encode() + str(v.shape).encode() + v.tobytes())
        else:
            h.update(repr(v).encode())
    return h.hexdigest()[:16]


def digest(cloud) -> dict:
    out = {
        "xyz": hashlib.sha256(np.ascontiguousarray(cloud.xyz).tobytes()).hexdigest()[:16],
        "labels": hashlib.sha256(np.ascontiguousarray(cloud.labels).tobytes()).hexdigest()[:16],
        "meta": _meta_digest(cloud.meta),
    }
    for name in sorted(cloud.attributes):
        a = np.ascontiguousarray(cloud.attributes[name])
        out["attr:" + name] = str(a.dtype) + ":" + hashlib.sha256(a.tobytes()).hexdigest()[:16]
    return out


def run() -> dict:
    from overseg.synthetic import generate_scene

    res = {}
    for kind, n, seed, extent, utm, kw in COMBOS:
        key = f"{kind} n={n} seed={seed} extent={extent} utm={utm} {sorted(kw.items())}"
        c = generate_scene(kind, n, seed, extent, utm, **kw)
        res[key] = digest(c)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--compare")
    a = ap.parse_args(argv)
    res = run()
    with open(a.output, "w") as fh:
        json.dump(res, fh, indent=1, sort_keys=True)
    if a.compare:
        with open(a.compare) as fh:
            ref = json.load(fh)
        differ = [k for k in ref if k in res and res[k] != ref[k]]
        only = sorted(set(ref) ^ set(res))
        for k in differ:
            bad = [f for f in set(ref[k]) | set(res[k]) if ref[k].get(f) != res[k].get(f)]
            print("DIFFER", k, bad)
        print(f"{len(res)} combinations, {len(differ)} differ, {len(only)} only in one run")
        return 1 if differ or only else 0
    print(f"{len(res)} combinations written to {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
