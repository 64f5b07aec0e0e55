"""The ``overseg`` parser and :func:`main`: parse, pre-flight checks, run, one-line errors."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from .. import __version__
from ..errors import InputError, MissingDependencyError
from .checks import cap_threads, check_inputs, check_outputs
from .command import Command
from .common import CliError
from .registry import COMMANDS
from .signals import EXIT_FAILURE, EXIT_USAGE, Interrupt

__all__ = ["build_parser", "main", "preflight", "OneLineParser"]

#: errors reported as one line and exit code 2 (bad input, not a bug)
_INPUT_ERRORS = (CliError, InputError, MissingDependencyError, FileNotFoundError,
                 IsADirectoryError, PermissionError)


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage block) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def build_parser(commands: Sequence[Command] = COMMANDS, *,
                 discover: bool | None = None) -> argparse.ArgumentParser:
    """The ``overseg`` parser with a subparser for each of ``commands`` (default: all).

    ``discover`` is deprecated and ignored (commands are no longer discovered)."""
    if discover is not None:
        warnings.warn("build_parser(discover=...) is deprecated and ignored: every command "
                      "is in overseg.cli.registry.COMMANDS", DeprecationWarning, stacklevel=2)
    parser = OneLineParser(prog="overseg",
                           description="LiDAR point cloud oversegmentation into superpoints.")
    parser.add_argument("--version", action="version", version=f"overseg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for cmd in commands:
        cmd.add_parser(sub)
    return parser


def preflight(cmd: Command, args: argparse.Namespace) -> None:
    """Every check of ``cmd`` before any work, the same way for every command: its own
    option checks, its inputs readable, its outputs writable and not colliding (with each
    other or an input), and ``--threads`` capped at the usable cores."""
    if cmd.check is not None:
        cmd.check(args)
    inputs = list(cmd.inputs(args))
    check_inputs(inputs)
    check_outputs(list(cmd.outputs(args)), inputs)
    if cmd.threads is not None:
        cap_threads(args, cmd.threads)


def _is_worker_failure(exc: BaseException) -> bool:
    """A process pool broken by a dead worker, or a Dask worker/cluster failure."""
    module = type(exc).__module__ or ""
    return type(exc).__name__ in ("BrokenProcessPool", "KilledWorker") or module.split(".")[0] in (
        "distributed",
        "tornado",
    )


def _error_message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``overseg ARGV`` (default: ``sys.argv[1:]``) and return the exit code: 0 done,
    1 a failure (a worker died, out of memory), 2 bad input (one line on stderr), 130
    interrupted (SIGINT), 143 terminated (SIGTERM)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = "overseg"
    guard = Interrupt(prog)
    try:
        with guard:
            parser = build_parser()
            args = parser.parse_args(argv)
            cmd = getattr(args, "command_spec", None)
            if cmd is None:
                parser.print_help(sys.stderr)
                return EXIT_USAGE
            args.argv = argv
            prog = guard.prog = f"overseg {cmd.name}"
            preflight(cmd, args)
            rc = int(cmd.run(args) or 0)
        if guard.interrupted:
            guard.report()
            return guard.exit_code
        return rc
    except SystemExit:
        if guard.interrupted:
            guard.report()
            return guard.exit_code
        raise
    except BaseException as exc:
        if guard.interrupted or isinstance(exc, KeyboardInterrupt):
            guard.interrupted = True
            guard.report()
            return guard.exit_code
        if isinstance(exc, _INPUT_ERRORS):
            print(f"{prog}: error: {_error_message(exc)}", file=sys.stderr)
            return EXIT_USAGE
        if _is_worker_failure(exc):
            print(f"{prog}: error: a worker process or the Dask cluster failed "
                  f"({type(exc).__name__}: {_error_message(exc)}); no output was written",
                  file=sys.stderr)
            return EXIT_FAILURE
        if isinstance(exc, MemoryError):
            print(f"{prog}: error: out of memory (try --tile-size for large scans)",
                  file=sys.stderr)
            return EXIT_FAILURE
        raise
