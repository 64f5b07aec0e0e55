"""Deprecated: the dataset commands live in :mod:`overseg.cli.dataset`; the helpers moved to
:mod:`overseg.dataset.scenes` (``parse_scene_args``) and :mod:`overseg.dataset.preview`
(``render_sample``, ``colorize``). These names stay importable here for one release."""

from __future__ import annotations

import warnings

_MOVED = {
    "SCENE_SUFFIXES": "scenes",
    "parse_scene_args": "scenes",
    "render_sample": "preview",
    "colorize": "preview",
}


def __getattr__(name: str):
    where = _MOVED.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"overseg.dataset.cli.{name} moved to overseg.dataset.{where}.{name}",
                  DeprecationWarning, stacklevel=2)
    if where == "scenes":
        from . import scenes as module
    else:
        from . import preview as module
    return getattr(module, name)
