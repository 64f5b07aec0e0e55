"""Exceptions raised by overseg."""

from __future__ import annotations


class OversegError(Exception):
    """Base class of every error overseg raises on purpose."""


class InputError(OversegError, ValueError):
    """An argument or a file is not what the function needs.

    The message names the argument (or file), what was expected and what was given.
    """
