"""Pre-flight imports: the libraries a command's work needs, loaded before the work starts.

Under a memory limit (``ulimit -v``) a lazy import deep in the work (torch in the learned
mode, scipy in the dataset builder) fails with a long ImportError ("failed to map segment
from shared object") after minutes of work, or spins in a native library's start-up. The
commands that do work import what the job needs here, in the pre-flight, and a failure
becomes one line
("out of memory while loading torch (address-space limit?)") and exit code 1.
"""

from __future__ import annotations

import importlib
import importlib.util
import resource
import signal
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from .command import Args, Input, Output

__all__ = ["PreloadError", "work_imports", "learned_imports", "las_imports", "preload"]

#: what building a dataset and training need (BEV teachers, region refinement)
SCIPY = ("scipy.ndimage", "scipy.spatial")
#: the LAS/LAZ readers and writers
LAS = ("laspy", "lazrs")
_LAS_SUFFIXES = (".las", ".laz")
#: words of an ImportError / OSError text that mean the loader ran out of memory
_MEMORY_WORDS = ("failed to map segment", "cannot allocate memory", "out of memory",
                 "memoryerror", "errno 12")


#: address space a first import maps (measured: scipy.ndimage + scipy.spatial ~150 MiB with
#: its OpenBLAS on 2 cores, torch ~3 GiB); below it an import under an address-space limit
#: may not fail but spin for ever in OpenBLAS's start-up (its allocator retries), so it is
#: refused before the import is tried
HEADROOM = {"scipy": 256 << 20, "torch": 1 << 30}


class PreloadError(Exception):
    """A library the work needs could not be loaded (the message is one line)."""


def _learned(args: Args) -> bool:
    model = getattr(args, "model", None)
    return model is not None and str(model).lower() not in ("none", "geometric")


def work_imports(args: Args) -> list[str]:
    """torch when ``--model`` names a learned encoder (a geometric segmentation needs no
    library beyond numpy and overseg's own kernels)."""
    return ["torch"] if _learned(args) else []


def learned_imports(args: Args) -> list[str]:
    """scipy and torch (training, dataset building)."""
    return [*SCIPY, "torch"]


def las_imports(paths: Iterable[str]) -> list[str]:
    """laspy and lazrs when one of ``paths`` is a LAS/LAZ file or a folder (of tiles)."""
    for p in paths:
        path = Path(p)
        if path.suffix.lower() in _LAS_SUFFIXES or path.is_dir():
            return list(LAS)
    return []


def _is_memory(exc: BaseException) -> bool:
    if isinstance(exc, MemoryError):
        return True
    text = f"{type(exc).__name__}: {exc}".lower()
    return any(w in text for w in _MEMORY_WORDS)


def preload(names: Sequence[str]) -> list[str]:
    """Import ``names`` (in order); returns those loaded. A module that is not installed is
    skipped (the work reports it with its own hint); any other failure to load raises
    :class:`PreloadError` with one line: out of memory (``MemoryError``, or an
    ImportError / OSError from a mapping refused by an address-space limit), or why."""
    loaded = []
    # a native library's start-up does not return to Python: a SIGTERM / SIGINT must end the
    # process at once (nothing is written yet), not wait for a Python handler
    handlers = {s: signal.signal(s, signal.SIG_DFL) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        for name in dict.fromkeys(names):
            if _load(name):
                loaded.append(name)
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    return loaded


def _headroom() -> int | None:
    """Bytes of address space left under RLIMIT_AS, or None (no limit, or unknown)."""
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as f:
            size = next(int(line.split()[1]) << 10 for line in f if line.startswith("VmSize:"))
    except (OSError, StopIteration, ValueError):
        return None
    return soft - size


def _installed(top: str) -> bool:
    """Whether ``top`` can be found; an import hook that refuses it counts as absent."""
    try:
        return importlib.util.find_spec(top) is not None
    except (ImportError, ValueError):
        return False


def _load(name: str) -> bool:
    top = name.split(".")[0]
    if top in HEADROOM and top not in sys.modules and _installed(top):
        left = _headroom()
        if left is not None and left < HEADROOM[top]:
            raise PreloadError(_line(name, MemoryError()))
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and name.startswith(exc.name):
            return False  # not installed: an optional extra, reported by the work itself
        raise PreloadError(_line(name, exc)) from None
    except (ImportError, MemoryError, OSError) as exc:
        raise PreloadError(_line(name, exc)) from None
    return True


def _line(name: str, exc: BaseException) -> str:
    if _is_memory(exc):
        return f"out of memory while loading {name} (address-space limit?)"
    text = str(exc).strip().splitlines()
    return f"could not load {name} ({type(exc).__name__}: {text[0] if text else ''})"


def command_imports(cmd, args: Args, inputs: Sequence[Input],
                    outputs: Sequence[Output]) -> list[str]:
    """What ``cmd``'s work needs: its own list, plus the LAS libraries for LAS paths."""
    if cmd.imports is None:
        return []
    names = list(cmd.imports(args))
    names += las_imports([i.path for i in inputs] + [o.path for o in outputs
                                                     if o.kind == "cloud"])
    return names
