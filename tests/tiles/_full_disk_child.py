"""``overseg segment`` of a folder, streamed, with the disk filled at one point of the run
(driven by test_defects.py inside a private mount namespace with a small tmpfs).

Usage: ``python _full_disk_child.py WHEN IN_DIR OUT_DIR FILLER`` with WHEN one of
``spill`` (before the scratch copy), ``results`` (before the first tile's result file),
``ids`` (right after the per-point id file, a memory map, is created) or ``none``.
"""

from __future__ import annotations

import sys


def fill(path: str) -> None:
    """Write ``path`` until the disk is full."""
    block = b"\0" * (1 << 16)
    with open(path, "wb") as f:
        try:
            while True:
                f.write(block)
                f.flush()
        except OSError:
            pass


def main() -> int:
    when, in_dir, out_dir, filler = sys.argv[1:5]
    from overseg.cli import main as cli
    from overseg.tiles import drivers, pass1

    def before(module, name, after=False):
        real = getattr(module, name)

        def filled(*a, **k):
            setattr(module, name, real)
            if after:
                out = real(*a, **k)
                fill(filler)
                return out
            fill(filler)
            return real(*a, **k)

        setattr(module, name, filled)

    if when == "spill":
        before(drivers, "spill")
    elif when == "results":
        before(pass1, "tile_task")
    elif when == "ids":
        import numpy as np

        # the per-point id file: created (sparse), then the disk fills up
        before(np.lib.format, "open_memmap", after=True)
    argv = [
        "segment",
        in_dir,
        "-o",
        out_dir,
        "--tile-size",
        "20",
        "--halo",
        "2",
        "--model",
        "none",
        "--voxel-size",
        "0.2",
        "--n-superpoints",
        "150",
        "--scheduler",
        "serial",
        "--features",
        "none",
        "-q",
    ]
    return cli(argv)


if __name__ == "__main__":
    sys.exit(main())
