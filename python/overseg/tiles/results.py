"""Task results: kept in memory (in-memory runs) or as ``.npz`` files of the state folder
(streamed runs), written atomically so that a re-run skips exactly the finished tasks."""

from __future__ import annotations

import os

import numpy as np

from ..io.atomic import atomic_path
from .outdir import no_space

__all__ = ["Results", "save"]


def save(path: str | None, result: dict) -> dict:
    """Write a task result atomically when the task has a result path; return what the
    driver keeps (the whole result in memory, else only its size)."""
    if path is None:
        return result
    with no_space(path), atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **result)
    return {"n": int(result["n"])}


class Results:
    """Task results in memory (``folder`` None) or as files of the state folder."""

    def __init__(self, folder: str | None):
        self.folder = folder
        self.memory: dict = {}
        if folder is not None:
            with no_space(folder):
                os.makedirs(folder, exist_ok=True)

    def path(self, name: str) -> str | None:
        return None if self.folder is None else os.path.join(self.folder, f"{name}.npz")

    def done(self, name: str) -> bool:
        p = self.path(name)
        return name in self.memory if p is None else os.path.exists(p)

    def put(self, name: str, value: dict) -> None:
        if self.folder is None:
            self.memory[name] = value

    def get(self, name: str) -> dict:
        if self.folder is None:
            return self.memory[name]
        with np.load(self.path(name)) as z:
            return {k: z[k] for k in z.files}
