"""Every ``overseg`` subcommand, in the order ``overseg --help`` lists them.

A new subcommand is a :class:`~overseg.cli.command.Command` in a module of this package,
added to :data:`COMMANDS` here (no discovery: the registry imports each module)."""

from __future__ import annotations

from . import dataset, demo, evaluate, segment, train, visual
from .command import Command

__all__ = ["COMMANDS", "get"]

COMMANDS: tuple[Command, ...] = (
    segment.COMMAND,
    visual.RENDER,
    demo.COMMAND,
    visual.COLORIZE,
    visual.VIEW,
    dataset.BUILD_DATASET,
    dataset.SHOW_SAMPLE,
    train.COMMAND,
    evaluate.COMMAND,
)


def get(name: str) -> Command:
    """The command called ``name``."""
    for cmd in COMMANDS:
        if cmd.name == name:
            return cmd
    raise KeyError(name)
