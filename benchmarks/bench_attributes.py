"""The attribute default (issue 21 items 1 and 5): geometric mode with the scan's attribute
columns against xyz only, on the held-back test files, by the rule that decides defaults.

    python benchmarks/bench_attributes.py                       # the test files, the rule
    python benchmarks/bench_attributes.py --split val
    python benchmarks/bench_attributes.py FILE [FILE ...] --json rows.json

Modes (:func:`overseg.evaluate.evaluate_heldout`, geometric mode, ``model=None``):

- ``xyz``: no attribute columns (``segment(xyz)``, ``--features none``);
- ``attributes``: the columns of :func:`overseg.pipeline.inputs.attribute_columns` with
  ``"auto"`` (intensity, colour, NIR, returns, normalised per scan and flight line: what
  ``segment(PointCloud, attributes="auto")`` and ``overseg segment --features auto`` use),
  computed per point and averaged per 0.05 m evaluation sample;
- ``raw_intensity_colour`` (for the record): the raw intensity and colour of each sample,
  what ``overseg segment`` used by default before this measurement.

Settings: 1050 superpoints per file and one superpoint per 25 m^2 and 100 m^2 of occupied
ground (the settings of ``overseg.train.boundary.DEFAULT_RULE``). The verdict is
``meets_default_rule`` of that rule: the attributes win only if they beat xyz on OOA and BR
at every setting with BP at most 1 point lower (micro-averaged). The default of
:data:`overseg.pipeline.DEFAULT_ATTRIBUTES` follows it (``--check`` fails when it does not).
Files: the positional arguments (paths or ``synthetic:KIND[:N[:SEED]]``), else the held-back
files of ``--split`` under ../shared/data (``$OVERSEG_SHARED_DATA``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench_common import use_overseg  # noqa: E402

use_overseg()

from bench_model import SHARED  # noqa: E402
from overseg import evaluate as ev  # noqa: E402
from overseg import protocol, synthetic  # noqa: E402
from overseg.evaluate.heldout import rule_summary  # noqa: E402
from overseg.pipeline import DEFAULT_ATTRIBUTES  # noqa: E402
from overseg.train.boundary import (  # noqa: E402
    DEFAULT_RULE,
    TEST_FILES,
    VAL_FILES,
    meets_default_rule,
)

MODES = {
    "xyz": {"model": None, "attributes": "none"},
    "attributes": {"model": None, "attributes": "auto"},
    # for the record, not in the verdict: the raw intensity and colour of each sample, the
    # columns of the CLI's former default (--features auto before the rule)
    "raw_intensity_colour": None,
}


def _scene(spec: str):
    """A path, or the PointCloud of a ``synthetic:KIND[:N[:SEED]]`` spec (the attribute modes
    read per-point fields)."""
    if not spec.startswith("synthetic:"):
        return spec
    parts = (spec.split(":") + ["", "", ""])[1:4]
    cloud = synthetic.generate_scene(parts[0] or "urban", n_points=int(parts[1] or 200_000),
                                     seed=int(parts[2] or 0))  # fmt: skip
    cloud.meta["name"] = spec
    return cloud


def _settings() -> tuple[list[int], list[float]]:
    counts = [int(s) for s in DEFAULT_RULE["settings"] if s.isdigit()]
    areas = [float(s[:-2]) for s in DEFAULT_RULE["settings"] if s.endswith("m2")]
    return counts, areas


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("files", nargs="*", help="files or synthetic: specs (default: --split)")
    p.add_argument("--split", default="test", choices=["val", "test"])
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("-o", "--output", default=None, help="markdown file (default: stdout)")
    p.add_argument("--json", default=None, help="also write the summary, rows and verdict")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when DEFAULT_ATTRIBUTES disagrees with the verdict")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    held = {"test": TEST_FILES, "val": VAL_FILES}[a.split]  # the model card's held-back files
    files = a.files or [str(SHARED / n) for n in held]
    missing = [f for f in files if not f.startswith("synthetic:") and not Path(f).exists()]
    if missing:
        raise SystemExit(f"files not found: {', '.join(missing)}")
    counts, areas = _settings()
    t0 = time.perf_counter()
    res = ev.evaluate_heldout([_scene(f) for f in files], MODES, counts=counts, areas=areas,
                              threads=a.threads, progress=not a.quiet)  # fmt: skip
    wall = time.perf_counter() - t0
    wins = meets_default_rule(rule_summary(res), "attributes", base="xyz")
    default = "auto" if wins else "none"
    used = sorted({c for r in res["results"] for c in r.get("attributes", ())})
    md = (
        f"## bench_attributes: geometric mode, attribute columns vs xyz only, "
        f"{len(files)} file(s)\n\n"
        f"- files: {', '.join(os.path.basename(f) for f in files)}\n"
        f"- attribute columns used (any file): {', '.join(used) or 'none'}\n"
        f"- rule: overseg.train.boundary.DEFAULT_RULE {DEFAULT_RULE}; wall {wall:.0f} s\n"
        f"- verdict: attributes {'meet' if wins else 'do not meet'} the rule -> default "
        f"{default!r} (overseg.pipeline.DEFAULT_ATTRIBUTES = {DEFAULT_ATTRIBUTES!r})\n\n"
    ) + ev.heldout_markdown(res)
    if a.output:
        Path(a.output).write_text(md, encoding="utf-8")
    else:
        print(md, end="")
    if a.json:
        keep = ("scene", "mode", "setting", "target", "n_superpoints", "ooa", "br", "bp",
                "attributes", *protocol.RAW_COUNTS)  # fmt: skip
        out = {
            "files": [os.path.basename(f) for f in files],
            "rule": {"settings": list(DEFAULT_RULE["settings"]),
                     "bp_max_loss": DEFAULT_RULE["bp_max_loss"]},  # fmt: skip
            "summary": [{k: s[k] for k in ("mode", "setting", "files", "ooa", "br", "bp",
                                           "superpoints")} for s in res["summary"]],
            "rows": [{k: r[k] for k in keep if k in r} for r in res["results"]],
            "meets_rule": bool(wins),
            "default": default,
        }  # fmt: skip
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    if a.check and default != DEFAULT_ATTRIBUTES:
        print(f"DEFAULT_ATTRIBUTES is {DEFAULT_ATTRIBUTES!r}, the measurement says {default!r}",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
