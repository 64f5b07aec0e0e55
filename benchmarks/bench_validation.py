"""A validation that discriminates (issue 21 item 4): held-back whole files scored at 250,
1050 and 4000 superpoints per file and at a fixed superpoint size (one superpoint per 25 m^2
and per 100 m^2 of occupied 1 m ground cells), per file and micro-averaged, for geometric
mode and (optionally) a model, with the protocol of :mod:`overseg.evaluate.heldout`.

    python benchmarks/bench_validation.py --split val                # geometric mode only
    python benchmarks/bench_validation.py --split val --model default
    python benchmarks/bench_validation.py --split test --model PATH -o /tmp/test.md
    python benchmarks/bench_validation.py FILE [FILE ...] --model PATH --counts 250,1050

Files: the positional arguments (paths, or ``synthetic:KIND[:N[:SEED]]`` specs), else the
held-back files of ``--split`` (``val``, ``test`` or ``all``; the lists of
benchmarks/bench_model.py, under ../shared/data or ``$OVERSEG_SHARED_DATA``). Choose a model
on the validation files; run the test files once, after the choice. Writes a markdown table
(``-o``, default stdout) and, with ``--json``, every row with its raw counts.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

use_overseg()

from bench_model import HELD_OUT, SHARED  # noqa: E402
from overseg import evaluate as ev  # noqa: E402


def _numbers(text: str, kind: type) -> list:
    try:
        return [kind(t) for t in text.split(",") if t.strip()]
    except ValueError:
        msg = f"expected comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def held_back_files(split: str) -> list[str]:
    """The held-back files of ``split`` ("val", "test" or "all") under the shared data."""
    names = HELD_OUT["val"] + HELD_OUT["test"] if split == "all" else HELD_OUT[split]
    paths = [str(SHARED / n) for n in names]
    missing = [p for p in paths if not Path(p).exists()]
    if missing:
        raise SystemExit(f"held-back files not found: {', '.join(missing)}")
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("files", nargs="*", help="files or synthetic: specs (default: --split)")
    p.add_argument("--split", default="val", choices=["val", "test", "all"])
    p.add_argument("--model", default=None,
                   help="also score this model (\"default\" or a checkpoint path)")
    p.add_argument("--name", default="learned", help="mode name of --model in the table")
    p.add_argument("--counts", type=lambda t: _numbers(t, int),
                   default=list(ev.HELDOUT_COUNTS), help="fixed counts (default 250,1050,4000)")
    p.add_argument("--areas", type=lambda t: _numbers(t, float), default=list(ev.HELDOUT_AREAS),
                   help="m2 of occupied ground per superpoint (default 25,100)")
    p.add_argument("--label-field", default="classification")
    p.add_argument("--label-map", default="asprs-default")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("-o", "--output", default=None, help="markdown file (default: stdout)")
    p.add_argument("--json", default=None, help="also write every row as JSON")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    files = a.files or held_back_files(a.split)
    modes = {"geometric": None}
    if a.model is not None:
        modes[a.name] = a.model
    t0 = time.perf_counter()
    res = ev.evaluate_heldout(
        files, modes, counts=a.counts, areas=a.areas, label_field=a.label_field,
        label_map=a.label_map, threads=a.threads, progress=not a.quiet,
    )
    wall = time.perf_counter() - t0
    head = (
        f"## bench_validation: {', '.join(modes)} on {len(files)} held-back file(s)\n\n"
        f"- files: {', '.join(os.path.basename(f) for f in files)}\n"
        f"- modes: {', '.join(f'{m} (model={v!r})' for m, v in modes.items())}\n"
        f"- protocol: overseg.evaluate.heldout ({ev.COUNT_TOLERANCE:.0%} count tolerance, "
        f"{res['protocol']['grid']:g} m sampling, k={res['protocol']['k']}, tolerance 1, "
        f"ground cell {res['protocol']['ground_cell']:g} m); wall {wall:.0f} s\n\n"
    )
    md = head + ev.heldout_markdown(res)
    if a.output:
        Path(a.output).write_text(md, encoding="utf-8")
    else:
        print(md, end="")
    if a.json:
        ev.write_json(res, a.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
