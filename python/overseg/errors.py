"""Exceptions raised by overseg."""

from __future__ import annotations


class OversegError(Exception):
    """Base class of every error overseg raises on purpose."""


class InputError(OversegError, ValueError):
    """An argument or a file is not what the function needs.

    The message names the argument (or file), what was expected and what was given.
    """


class MissingDependencyError(OversegError, ImportError):
    """An optional dependency of the requested feature is not installed.

    The message names the package and the ``pip install "overseg[EXTRA]"`` that provides it.
    """


def missing_dependency(
    feature: str, package: str, extra: str, exc: BaseException
) -> MissingDependencyError:
    """The error to raise when ``feature`` needs ``package`` (from the extra ``extra``)."""
    return MissingDependencyError(
        f'{feature} needs {package}, which is not installed: pip install "overseg[{extra}]" ({exc})'
    )


class ResultCountWarning(UserWarning, RuntimeWarning):
    """The number of superpoints returned differs from the number asked for; the message
    says why (tiny extent, fewer voxels than superpoints, a fixed regularization, ...).

    A ``UserWarning`` (and, for code that filtered the older ``RuntimeWarning``, also one).
    """
