"""Scene arguments of ``overseg build-dataset``: files, folders and generated scenes."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError

__all__ = ["SCENE_SUFFIXES", "parse_scene_args"]

SCENE_SUFFIXES = (".las", ".laz", ".ply", ".npz", ".npy", ".txt", ".xyz", ".csv")


def parse_scene_args(items) -> list:
    """Scene arguments: files, directories (their point cloud files, sorted) and
    ``synthetic:KIND[:N_POINTS[:SEED]]`` (a generated, labelled scene)."""
    scenes: list = []
    for item in items:
        s = str(item)
        if s.startswith("synthetic:"):
            parts = s.split(":")
            kind = parts[1] if len(parts) > 1 and parts[1] else "urban"
            try:
                n = int(float(parts[2])) if len(parts) > 2 else 200_000
                seed = int(parts[3]) if len(parts) > 3 else 0
            except ValueError:
                raise InputError(f"scene {s!r}: expected synthetic:KIND[:N_POINTS[:SEED]] with "
                                 "integer N_POINTS and SEED") from None
            from .. import synthetic

            cloud = synthetic.generate_scene(kind=kind, n_points=n, seed=seed)
            scenes.append((f"synthetic-{kind}-{n}-{seed}", cloud))
            continue
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*")
                           if q.is_file() and q.suffix.lower() in SCENE_SUFFIXES)
            if not found:
                raise InputError(f"scene {s!r}: directory holds no point cloud files "
                                 f"({', '.join(SCENE_SUFFIXES)})")
            scenes.extend(str(q) for q in found)
        else:
            scenes.append(s)
    return scenes
