"""argparse ``type=`` converters shared by every subcommand: a bad value becomes a one-line
usage error (exit code 2) naming what was expected."""

from __future__ import annotations

import argparse

__all__ = ["positive_int", "nonneg_int", "positive_float", "nonneg_float"]


def _number(text: str, kind: type, expected: str, ok) -> float:
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not ok(v) or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    return _number(text, int, "a positive integer", lambda v: v >= 1)


def nonneg_int(text: str) -> int:
    return _number(text, int, "an integer >= 0", lambda v: v >= 0)


def positive_float(text: str) -> float:
    return _number(text, float, "a positive number", lambda v: v > 0)


def nonneg_float(text: str) -> float:
    return _number(text, float, "a number >= 0", lambda v: v >= 0)
