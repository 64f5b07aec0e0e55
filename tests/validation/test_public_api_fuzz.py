"""Every public function, called with bad values, raises an overseg error, never a crash.

The enumeration: every function of the ``__all__`` of the public modules (:data:`MODULES`),
each called with every required argument (positional and keyword-only) set to one of
:data:`BAD` (None, an empty (0, 3) array, NaN points, a file name that does not exist, a
(4, 2) array, 3.5, -1, [], {}). The call must either return or raise an
:class:`overseg.errors.OversegError` (:class:`~overseg.errors.InputError` naming the
argument, for bad input).

What is allowed besides:

* a ``TypeError`` only for a call-signature error (a wrong number of arguments, an unknown
  or missing keyword): Python raises it before the function runs. The calls built here
  always bind (``inspect.Signature.bind`` is checked first), so any ``TypeError`` seen
  comes from inside a function and fails the test, as do ``AttributeError``,
  ``IndexError``, numpy's ``ValueError`` / ``AxisError``, ``KeyError``,
  ``FileNotFoundError`` (a missing input file is an ``InputError`` naming the argument)
  and ``RuntimeError``.
* the names in :data:`PENDING`, in modules this test's fixes did not cover yet.

Deterministic and fast: no function here does real work on these inputs except those of
:data:`SKIP` (whole programs), which are left out; the calls run in a temporary folder (a
writer given "nonexistent.las" as its output writes it there).
"""

from __future__ import annotations

import importlib
import inspect
import warnings

import numpy as np
from overseg.errors import OversegError

MODULES = [
    "overseg",
    "overseg.ops",
    "overseg.pipeline",
    "overseg.evaluate",
    "overseg.spatial",
    "overseg.protocol",
    "overseg.hierarchy",
    "overseg.attributes",
    "overseg.io",
    "overseg.render",
    "overseg.baselines",
    "overseg.graph",
    "overseg.tiles",
    "overseg.colorize",
    "overseg.view",
    "overseg.synthetic",
    "overseg.dataset",
    "overseg.labelmaps",
    "overseg.providers",
    "overseg.validation",
]

BAD = [
    None,
    np.zeros((0, 3)),
    np.full((5, 3), np.nan),
    "nonexistent.las",
    np.zeros((4, 2)),
    3.5,
    -1,
    [],
    {},
]

#: whole programs (argument parsers, file drivers, the demo): real work, covered elsewhere
SKIP = {"main", "segment_files", "demo"}

#: functions (``module.qualname`` of their definition) known to escape with a raw exception
#: (AttributeError, TypeError, numpy ValueError ...) and not fixed yet; empty: every public
#: function answers bad input with an OversegError (the test fails for a listed name that no
#: longer escapes, so the set cannot go stale)
PENDING: set[str] = set()


def public_functions() -> list[tuple[str, object]]:
    """(``module.qualname`` of the definition, function) of every public function, once."""
    seen: dict[object, str] = {}
    for mn in MODULES:
        mod = importlib.import_module(mn)
        for name in getattr(mod, "__all__", []):
            f = getattr(mod, name, None)
            if inspect.isfunction(f) and name not in SKIP and f not in seen:
                seen[f] = f"{f.__module__}.{f.__qualname__}"
    return sorted(((q, f) for f, q in seen.items()), key=lambda t: t[0])


def required(f) -> tuple[list[str], list[str]]:
    """Names of the required positional and keyword-only parameters of ``f``."""
    params = inspect.signature(f).parameters.values()
    pos = [p.name for p in params if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY,
                                                                         p.POSITIONAL_OR_KEYWORD)]
    kw = [p.name for p in params if p.default is p.empty and p.kind is p.KEYWORD_ONLY]
    return pos, kw


def escapes(f) -> list[str]:
    """The calls of ``f`` with the :data:`BAD` values that raise something else than an
    OversegError."""
    pos, kw = required(f)
    sig = inspect.signature(f)
    out = []
    for bad in BAD:
        args, kwargs = [bad] * len(pos), {k: bad for k in kw}
        sig.bind(*args, **kwargs)  # a call-signature error here would be the test's fault
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                f(*args, **kwargs)
        except OversegError:
            pass
        except Exception as exc:  # noqa: BLE001 - what the test looks for
            out.append(f"({type(bad).__name__} {str(bad)[:20]!r}) -> {type(exc).__name__}: {exc}")
    return out


def test_every_public_function_raises_overseg_errors(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    failures, fixed = [], []
    for qual, f in public_functions():
        bad = escapes(f)
        if bad and qual not in PENDING:
            failures += [f"{qual}{b[:200]}" for b in bad]
        elif not bad and qual in PENDING:
            fixed.append(qual)
    assert not failures, "\n".join(failures)
    assert not fixed, f"fixed, remove from PENDING: {fixed}"


def test_enumeration_is_not_empty():
    funcs = dict(public_functions())
    assert len(funcs) > 150
    assert "overseg.pipeline.stages.cluster" in funcs
    assert not any(q.rsplit(".", 1)[-1] in SKIP for q in funcs)


def test_pending_names_exist():
    # every PENDING name is a public function (a renamed one must leave the set)
    funcs = dict(public_functions())
    assert PENDING <= set(funcs), PENDING - set(funcs)
