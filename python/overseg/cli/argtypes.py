"""argparse ``type=`` converters shared by every subcommand: a bad value becomes a one-line
usage error (exit code 2) naming what was expected.

The rules are those of :mod:`overseg.validation` (the one validation vocabulary:
:func:`~overseg.validation.check_count`, :func:`~overseg.validation.check_positive`,
:func:`~overseg.validation.check_nonnegative`); here the text is only parsed."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from ..errors import InputError
from ..validation import check_count, check_nonnegative, check_positive

__all__ = ["positive_int", "nonneg_int", "positive_float", "nonneg_float"]

#: the ``name`` given to the validation functions; argparse names the option itself
_NAME = "value"


def _convert(text: str, kind: type, expected: str, check: Callable[[Any], Any]) -> Any:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    try:
        return check(value)
    except InputError as exc:
        # "value: expected ..., got -3.0" -> "expected ..., got '-3'": the text as typed
        rule = str(exc).removeprefix(f"{_NAME}: ").rsplit(", got ", 1)[0]
        raise argparse.ArgumentTypeError(f"{rule}, got {text!r}") from None


def positive_int(text: str) -> int:
    return _convert(text, int, "a positive integer", lambda v: check_count(v, _NAME))


def nonneg_int(text: str) -> int:
    return _convert(text, int, "an integer >= 0",
                    lambda v: check_count(v, _NAME, minimum=0))


def positive_float(text: str) -> float:
    return _convert(text, float, "a positive number", lambda v: check_positive(v, _NAME))


def nonneg_float(text: str) -> float:
    return _convert(text, float, "a number >= 0", lambda v: check_nonnegative(v, _NAME))
