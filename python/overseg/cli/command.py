"""The one shape of an ``overseg`` subcommand: :class:`Command`.

Every subcommand is a :class:`Command` in :data:`overseg.cli.registry.COMMANDS`. It declares

* its arguments: ``add_arguments(parser)`` adds them to the subcommand's parser;
* its pre-flight checks: ``check(args)``, run before any work (paths readable, outputs
  writable, option combinations), raising :class:`~overseg.cli.common.CliError`;
* its outputs: ``outputs(args)``, the :class:`Output` files and folders it will write, which
  :func:`overseg.cli.checks.check_outputs` checks the same way for every command (known
  format, writable folder, not an input, no two outputs on the same path) before ``check``;
* its work: ``run(args) -> int``, the exit code. Heavy libraries (torch, scipy, the dataset
  builder) are imported inside ``run``, so that building the parser stays fast and needs no
  optional package.
* its pre-flight imports: ``imports(args)``, the libraries the work needs (scipy, torch;
  the LAS readers are added for LAS paths), loaded by the pre-flight so that a memory
  limit fails in one line before any work (:mod:`overseg.cli.preload`); ``None`` for a
  command that does no heavy work.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Optional

__all__ = ["Command", "Output", "Input"]

Args = argparse.Namespace


@dataclass(frozen=True)
class Output:
    """A path a command writes.

    ``kind``: ``"cloud"`` (a point cloud file, format from the extension), ``"png"``,
    ``"html"``, ``"npz"`` (a superpoint graph), ``"file"`` (any other file: JSON, markdown,
    a log), ``"dir"`` (a folder the command creates or fills). ``superpoints``: a cloud output
    that must store superpoint ids (KITTI .bin cannot). ``overwrite_inputs``: the output may
    replace an input (``--overwrite``). A ``"dir"`` output names the ``files`` it writes
    inside (their stale temporaries are removed). ``make_parents``: missing parent folders
    are created by the command (the nearest existing one must be writable).
    """

    option: str
    path: str
    kind: str = "cloud"
    superpoints: bool = True
    overwrite_inputs: bool = False
    files: tuple = ()
    make_parents: bool = False


@dataclass(frozen=True)
class Input:
    """A path a command reads: ``kind`` ``"file"`` (a readable file), ``"dir"`` (a readable
    folder) or ``"any"`` (checked later by the command or the library: a streamed run
    reports a missing file among many per file)."""

    option: str
    path: str
    kind: str = "file"


def _none(args: Args) -> Sequence:
    return ()


@dataclass(frozen=True)
class Command:
    """One ``overseg`` subcommand (see the module docstring)."""

    name: str
    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[Args], int]
    check: Optional[Callable[[Args], None]] = None
    inputs: Callable[[Args], Sequence[Input]] = _none
    outputs: Callable[[Args], Sequence[Output]] = _none
    threads: Optional[str] = "--threads"
    imports: Optional[Callable[[Args], Sequence[str]]] = None

    def add_parser(self, subparsers) -> argparse.ArgumentParser:
        """The subcommand's parser, with its arguments and ``command=self`` as a default."""
        p = subparsers.add_parser(self.name, help=self.help, description=self.description)
        self.add_arguments(p)
        p.set_defaults(command_spec=self)
        return p
