"""Per-stage wall-clock and CPU timings of one :func:`overseg.segment` run, with an optional
tqdm bar (one step per stage)."""

from __future__ import annotations

import time

__all__ = ["StageTimer"]


class StageTimer:
    """``done(name)`` closes stage ``name``; ``timings`` / ``cpu_timings`` add up per name."""

    def __init__(self, names: list[str], progress: bool):
        self.timings: dict[str, float] = {}
        self.cpu_timings: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._last = self._t0
        self._c0 = self._clast = time.process_time()
        self._bar = None
        if progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=len(names), desc="segment", unit="stage", leave=False)
            self._bar.set_postfix_str(names[0])
        self._names = names
        self._i = 0

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self._last
        self._last = now
        cnow = time.process_time()
        self.cpu_timings[name] = self.cpu_timings.get(name, 0.0) + cnow - self._clast
        self._clast = cnow
        if self._bar is not None:
            self._i += 1
            self._bar.update(1)
            if self._i < len(self._names):
                self._bar.set_postfix_str(self._names[self._i])

    def reorder(self, names: list[str]) -> None:
        """New stage order (same stages) for the progress bar."""
        self._names = names

    def close(self) -> dict:
        self.timings["total"] = time.perf_counter() - self._t0
        self.cpu_timings["total"] = time.process_time() - self._c0
        if self._bar is not None:
            self._bar.close()
        return self.timings
