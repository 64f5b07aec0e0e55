"""The resume manifest of a streamed run: ``OUTDIR/.overseg-state/<scan>/manifest.json``.

It records the settings of the run (a re-run with other settings starts afresh), the plan
(voxel size, grid, the tiles and which inputs have points in them: once it is written the
scratch files are complete) and the outputs written. Only what is a property of an input
file (unreadable, truncated, empty) is recorded as that input's error; a failure of the run
itself (a full disk) is never recorded, so a re-run after it is fixed just goes on.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from ..io.atomic import atomic_path
from .outdir import no_space

__all__ = ["STATE_DIR", "STATE_VERSION", "Manifest", "settings_hash", "write_json"]

#: scratch and resume state of segment_files, inside the output folder
STATE_DIR = ".overseg-state"
STATE_VERSION = 1


def settings_hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` atomically."""
    with no_space(path), atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True, default=str))


def _entry(key: str, doc: str) -> property:
    """A property reading and setting the manifest's ``key`` entry (None while unset)."""

    def get(self: "Manifest") -> Any:
        return self.data.get(key)

    def set_(self: "Manifest", value: Any) -> None:
        self.data[key] = value

    return property(get, set_, doc=doc)


class Manifest:
    """The manifest of one state folder (``state``); :meth:`save` writes it atomically."""

    def __init__(self, state: Path, settings: dict, resume: bool):
        """Open the manifest of ``state`` for a run with ``settings``: an earlier run's
        state is kept when ``resume`` and its settings are the same, else removed."""
        self.state = state
        self.path = state / "manifest.json"
        shash = settings_hash(settings)
        data: dict[str, Any] = {}
        if resume and self.path.is_file():
            try:
                data = json.loads(self.path.read_text())
            except (OSError, json.JSONDecodeError):
                data = {}
        if data.get("settings_hash") != shash:
            shutil.rmtree(state, ignore_errors=True)
            data = {"settings_hash": shash, "settings": settings, "outputs": {}}
        with no_space(state):
            state.mkdir(parents=True, exist_ok=True)
        self.data = data

    plan = _entry("plan", "The tile plan of the run (a dict), None until set.")
    graph = _entry("graph", "Path of the superpoint-graph file written, None until set.")

    @property
    def outputs(self) -> dict[str, str]:
        return self.data.setdefault("outputs", {})

    def all_done(self, targets: dict[str, str], graph: Path | None) -> bool:
        """Every input's output (and the graph, when asked) was written by an earlier run
        and is still there."""
        done = self.data.get("outputs", {})
        if not targets or not all(
            done.get(i) == t and Path(t).exists() for i, t in targets.items()
        ):
            return False
        return graph is None or self.data.get("graph") == str(graph) and graph.exists()

    def save(self) -> None:
        write_json(self.path, self.data)
