"""Command line interface: ``overseg`` (console script) and ``python -m overseg``.

Modules (one per command group, each command a :class:`~overseg.cli.command.Command`):

* :mod:`~overseg.cli.registry`: :data:`COMMANDS`, every subcommand in ``--help`` order;
* :mod:`~overseg.cli.segment`: ``segment``; :mod:`~overseg.cli.visual`: ``render``,
  ``colorize``, ``view``; :mod:`~overseg.cli.demo`: ``demo``; :mod:`~overseg.cli.dataset`:
  ``build-dataset``, ``show-sample``; :mod:`~overseg.cli.train`: ``train``;
  :mod:`~overseg.cli.evaluate`: ``evaluate``;
* :mod:`~overseg.cli.command`: the :class:`Command`, :class:`Output` and :class:`Input`
  declarations; :mod:`~overseg.cli.app`: :func:`build_parser` and :func:`main`;
  :mod:`~overseg.cli.checks`: the pre-flight checks of paths; :mod:`~overseg.cli.argtypes`:
  argparse ``type=`` converters; :mod:`~overseg.cli.common`: the one-line error, warning
  lines and cloud/field readers; :mod:`~overseg.cli.signals`: SIGINT / SIGTERM handling.

Bad arguments, missing or corrupt files and other input errors print one line
(``overseg <command>: error: ...``) to stderr and exit with code 2, without a traceback.
Every input and output path a command declares, and its options, are checked before any
work starts (:func:`overseg.cli.app.preflight`). Ctrl-C (SIGINT) at any stage prints one
line ``overseg <command>: interrupted`` and exits with code 130 (SIGTERM: ``terminated``,
143); files are written under a temporary ``.NAME.PID.partial`` name and renamed when
complete, and the temporaries a killed run left are removed by the next run that writes the
same output. A worker process that dies, or memory running out, is one line and exit code 1.
"""

from __future__ import annotations

import warnings

from .app import build_parser, main, preflight
from .checks import (
    cap_threads,
    check_output_file,
    check_scheduler,
    remove_stale_partials,
    write_whole,
)
from .command import Command, Input, Output
from .common import CliError, superpoint_metrics
from .registry import COMMANDS
from .signals import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_TERMINATED, EXIT_USAGE

__all__ = [
    "main",
    "build_parser",
    "preflight",
    "COMMANDS",
    "Command",
    "Input",
    "Output",
    "CliError",
    "EXIT_FAILURE",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "cap_threads",
    "check_output_file",
    "check_scheduler",
    "remove_stale_partials",
    "write_whole",
    "superpoint_metrics",
]


def __getattr__(name: str):
    if name in ("CLI_MODULES", "OWN_COMMANDS"):
        warnings.warn(f"overseg.cli.{name} is deprecated: every command is in "
                      "overseg.cli.COMMANDS", DeprecationWarning, stacklevel=2)
        if name == "OWN_COMMANDS":
            return tuple(c.name for c in COMMANDS)
        return [f"overseg.cli.{m}" for m in ("dataset", "train", "evaluate")]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
