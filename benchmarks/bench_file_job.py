"""Issue 22 item 6: the file job ``overseg segment IN.laz -o OUT.laz`` against laspy's own
read + write of the same file, in one run.

Every figure is a fresh process (wall seconds, CPU seconds = user + system, peak RSS from
``os.wait4``), interleaved per repeat so that a loaded machine slows each the same:

- laspy floor: ``laspy.read(IN)`` + ``las.write(OUT)`` (lazrs, parallel when available),
- numpy floor: 1-D voxel keys + ``np.unique(return_inverse=True)`` at 0.1 m on the file's xyz
  (the read itself not timed),
- ``overseg segment`` as a whole process, "before" (``--baseline``: another tree's
  ``python/`` folder, e.g. the session's starting tree) and "after" (this checkout), with the
  ratio to the laspy floor of the same repeat; both outputs are compared point for point
  (every field of every record; the files' bytes too).

    python benchmarks/bench_file_job.py --points 10000000 --baseline /work/wt/base/python \\
        --repeat 2 --results benchmarks/RESULTS.md

The input (``--input``, default a generated synthetic urban scene with UTM offsets, seed 0)
is generated once and reused.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

OVERSEG_DIR = use_overseg()  # the overseg timed as 'after' (installed, or --source)

REPO = Path(__file__).resolve().parents[1]

LASPY = """
import json, sys, time, laspy
t = time.perf_counter()
las = laspy.read(sys.argv[1])
t1 = time.perf_counter()
las.write(sys.argv[2])
t2 = time.perf_counter()
print(json.dumps({"read": t1 - t, "write": t2 - t1}))
"""

FLOOR = """
import json, sys, time, laspy, numpy as np
las = laspy.read(sys.argv[1])
xyz = np.stack([las.x, las.y, las.z], 1)
del las
c0 = time.process_time(); t = time.perf_counter()
k = np.floor((xyz - xyz.min(0)) / 0.1).astype(np.int64)
span = k.max(0) + 1
key = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
np.unique(key, return_inverse=True)
print(json.dumps({"wall": time.perf_counter() - t, "cpu": time.process_time() - c0}))
"""


def run(cmd: list[str], env: dict | None = None) -> dict:
    """Wall, CPU (user + sys) and peak RSS (GiB) of one child process."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out = proc.stdout.read()
    err = proc.stderr.read()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{err.decode()[-3000:]}")
    res = {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "rss": ru.ru_maxrss / 2**20}
    last = out.decode().strip().splitlines()
    if last and last[-1].startswith("{"):
        res["child"] = json.loads(last[-1])
    return res


def pf_of(path: Path) -> str:
    import laspy

    with laspy.open(str(path)) as r:
        return f"{r.header.point_format.id} (LAS {r.header.version})"


def env_for(python_dir: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = python_dir
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--input", type=Path, default=None)
    ap.add_argument("--point-format", type=int, default=6,
                    help="LAS point format of the generated input (6: LAS 1.4, layered LAZ, "
                         "the format overseg.save writes; 3: LAS 1.2, pointwise LAZ)")
    ap.add_argument("--baseline", default=None, help="the other tree's python/ folder")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--n-superpoints", type=int, default=10_000)
    ap.add_argument("--tmp", type=Path, default=Path("/tmp"))
    ap.add_argument("--results", type=Path, default=None, help="append the results here")
    args = ap.parse_args()
    after_dir = str(Path(OVERSEG_DIR).parent)
    suffix = "" if args.point_format == 6 else f"_pf{args.point_format}"
    src = args.input or args.tmp / f"bench_file_job_{args.points}{suffix}.laz"
    if not src.exists():
        base = args.tmp / f"bench_file_job_{args.points}.laz"
        if not base.exists():
            code = ("import sys; import overseg; from overseg.synthetic import generate_scene; "
                    "overseg.save(sys.argv[1], generate_scene('urban', "
                    "n_points=int(sys.argv[2]), seed=0, utm_offset=True))")
            run([sys.executable, "-c", code, str(base), str(args.points)], env_for(after_dir))
        if base != src:  # the same points in an older point format (LAS 1.2 for 0-3)
            # (classes above 31 do not fit formats 0-5: they become 1, unclassified)
            code = ("import sys, laspy, numpy as np; las = laspy.read(sys.argv[1]); "
                    "pf = int(sys.argv[3]); c = np.asarray(las.classification); "
                    "las.classification = np.where(c > 31, 1, c) if pf <= 5 else c; "
                    "laspy.convert(las, point_format_id=pf, "
                    "file_version='1.2' if pf <= 3 else '1.4').write(sys.argv[2])")
            run([sys.executable, "-c", code, str(base), str(src), str(args.point_format)])
    size = src.stat().st_size / 1e6
    trees = [("after", after_dir)]
    if args.baseline:
        trees.insert(0, ("before", args.baseline))
    rows: dict[str, list[dict]] = {"laspy": [], "floor": []}
    for name, _ in trees:
        rows[name] = []
    outs = {}
    for r in range(args.repeat):
        order = trees if r % 2 == 0 else trees[::-1]
        rows["laspy"].append(run([sys.executable, "-c", LASPY, str(src),
                                  str(args.tmp / "bench_file_job_laspy.laz")]))
        print("laspy", rows["laspy"][-1], flush=True)
        for name, tree in order:
            out = args.tmp / f"bench_file_job_{name}.laz"
            outs[name] = out
            rows[name].append(run([sys.executable, "-m", "overseg", "segment", str(src), "-o",
                                   str(out), "--n-superpoints", str(args.n_superpoints),
                                   "--quiet", "--overwrite"], env_for(tree)))
            print(name, rows[name][-1], flush=True)
    rows["floor"].append(run([sys.executable, "-c", FLOOR, str(src)]))
    same = same_bytes = None
    if "before" in outs:
        import laspy

        a, b = (laspy.read(str(outs[k])).points.array for k in ("before", "after"))
        same = a.dtype == b.dtype and a.tobytes() == b.tobytes()
        same_bytes = outs["before"].read_bytes() == outs["after"].read_bytes()

    def med(name, key):
        return statistics.median(x[key] for x in rows[name])

    lines = [
        f"\n## bench_file_job.py, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} "
        f"UTC ({args.points:,} points, {size:.0f} MB LAZ, point format {pf_of(src)}, "
        f"{args.repeat} interleaved repeats)\n",
        f"- load before: {LOAD0}; after: {os.popen('uptime').read().strip()}",
        f"- trees: before = `PYTHONPATH={args.baseline}`, after = `PYTHONPATH={after_dir}`",
        "",
        "| process | wall s (median; all) | CPU s (median) | peak RSS GiB (max) "
        "| wall / laspy process (median of the per-repeat ratios) "
        "| wall / laspy read + write inside its process |",
        "|---|---|---|---|---|---|",
    ]
    for name in ["laspy"] + [t for t, _ in trees]:
        walls = ", ".join(f"{x['wall']:.2f}" for x in rows[name])
        ratio = "1.00" if name == "laspy" else "{:.2f}".format(statistics.median(
            a["wall"] / b["wall"] for a, b in zip(rows[name], rows["laspy"])))
        inner = "{:.2f}".format(statistics.median(
            a["wall"] / (b["child"]["read"] + b["child"]["write"])
            for a, b in zip(rows[name], rows["laspy"])))
        label = {"laspy": "laspy read + write (lazrs)"}.get(name, f"`overseg segment` ({name})")
        lines.append(f"| {label} | {med(name, 'wall'):.2f}; {walls} | {med(name, 'cpu'):.2f} | "
                     f"{max(x['rss'] for x in rows[name]):.2f} | {ratio} | {inner} |")
    fl = rows["floor"][0]["child"]
    lines.append(f"\n- numpy floor (voxel keys + np.unique at 0.1 m): {fl['wall']:.2f} s wall, "
                 f"{fl['cpu']:.2f} s CPU")
    lp = rows["laspy"][-1].get("child", {})
    if lp:
        lines.append(f"- laspy inside (last repeat): read {lp['read']:.2f} s, "
                     f"write {lp['write']:.2f} s")
    if same is not None:
        lines.append(f"- before and after outputs: the same points and fields: {same}; "
                     f"byte-identical files: {same_bytes}")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.results:
        with open(args.results, "a") as f:
            f.write(text)


LOAD0 = os.popen("uptime").read().strip()

if __name__ == "__main__":
    main()
