"""Sphinx helpers of the overseg docs: the generated CLI reference, the gallery's picture
scraper and the missing-docstring check.

``.. overseg-cli::`` renders the argparse parser of :func:`overseg.cli.build_parser` (every
subcommand, its usage line, description and options), so the reference cannot drift from the
code: a new option or subcommand appears on the next build. Each subcommand gets a label
``cli-NAME`` and every option a ``std:cmdoption`` entry (``overseg NAME --option``), which
``tests/docs/test_docs.py`` looks up in ``objects.inv``.
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path, PurePosixPath
from typing import Any

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

logger = logging.getLogger(__name__)

_RST_SPECIAL = re.compile(r"([\\`*|_\[\]<>])")


def _text(s: str | None) -> str:
    """Plain help text as inline reST (markup characters escaped)."""
    return _RST_SPECIAL.sub(r"\\\1", " ".join((s or "").split()))


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if action.help in (None, argparse.SUPPRESS):
        return ""
    formatter = parser._get_formatter()
    return formatter._expand_help(action)


def _option_signature(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    formatter = parser._get_formatter()
    if not action.option_strings:
        return formatter._get_default_metavar_for_positional(action) if action.metavar is None \
            else formatter._metavar_formatter(action, action.dest)(1)[0]
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    metavar = formatter._format_args(action, formatter._get_default_metavar_for_optional(action))
    return ", ".join(f"{o} {metavar}" for o in action.option_strings)


def subcommands(parser: argparse.ArgumentParser) -> dict[str, tuple[str, argparse.ArgumentParser]]:
    """``{name: (one-line help, parser)}`` of every subcommand, in the parser's order."""
    out: dict[str, tuple[str, argparse.ArgumentParser]] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                out[name] = (helps.get(name, ""), sub)
    return out


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = parser._get_formatter()
    formatter._width = 88
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return formatter.format_help().strip()


def _options_rst(prog: str, parser: argparse.ArgumentParser) -> list[str]:
    lines = [f".. program:: {prog}", ""]
    positional = [a for a in parser._actions if not a.option_strings]
    optional = [a for a in parser._actions if a.option_strings and a.help != argparse.SUPPRESS]
    for title, actions in (("Arguments", positional), ("Options", optional)):
        if not actions:
            continue
        lines += [f"**{title}**", ""]
        for a in actions:
            lines += [f".. option:: {_option_signature(parser, a)}", ""]
            text = _text(_help(parser, a))
            default = a.default
            shown = default not in (None, False, argparse.SUPPRESS, [], ()) and a.option_strings
            version = isinstance(a, argparse._VersionAction)
            if shown and "default" not in text.lower() and not version:
                text += f" Default: ``{default}``."
            if a.choices is not None and a.option_strings and not isinstance(
                a, argparse._SubParsersAction
            ):
                text += " Choices: " + ", ".join(f"``{c}``" for c in a.choices) + "."
            lines += [f"   {text.strip() or '(no help text)'}", ""]
    return lines


def cli_rst(parser: argparse.ArgumentParser) -> list[str]:
    """The reST of the whole command-line reference."""
    subs = subcommands(parser)
    lines = [_text(parser.description), "", ".. code-block:: text", ""]
    lines += ["   " + ln for ln in _usage(parser).splitlines()] + [""]
    lines += [".. list-table::", "   :header-rows: 1", "", "   * - command", "     - what it does"]
    for name, (short, _) in subs.items():
        lines += [f"   * - :ref:`overseg {name} <cli-{name}>`", f"     - {_text(short)}"]
    lines += [""]
    lines += _options_rst(parser.prog, parser)
    for name, (short, sub) in subs.items():
        title = f"overseg {name}"
        lines += [f".. _cli-{name}:", "", title, "-" * len(title), ""]
        if short:
            lines += [f"*{_text(short)}*", ""]
        if sub.description:
            lines += [_text(sub.description), ""]
        lines += [".. code-block:: text", ""]
        lines += ["   " + ln for ln in _usage(sub).splitlines()] + [""]
        lines += _options_rst(sub.prog, sub)
        if sub.epilog:
            lines += [_text(sub.epilog), ""]
    return lines


class OversegCli(SphinxDirective):
    """``.. overseg-cli::`` -- the reference of every ``overseg`` subcommand."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from overseg.cli import build_parser

        parser = build_parser()
        if len(subcommands(parser)) == 0:
            logger.warning("overseg-cli: build_parser() has no subcommands",
                           location=self.get_location())
        node = nodes.section()
        node.document = self.state.document
        rst = StringList(cli_rst(parser), source="overseg-cli")
        nested_parse_with_titles(self.state, rst, node)
        return node.children


# ---------------------------------------------------------------- gallery pictures

_SCRAPED: dict[str, set[tuple[str, float]]] = {}


def png_scraper(block: Any, block_vars: dict[str, Any], gallery_conf: dict[str, Any]) -> str:
    """Pictures of a gallery example: every ``pathlib.Path`` global naming a ``.png`` file that
    the code block just wrote (or rewrote) is copied into the gallery and shown under it.

    The examples write their figures with overseg's own writers (``render_figure(...,
    path=picture)``, ``overseg segment --picture``), so the docs show exactly the files the
    package writes; no plotting library is involved.
    """
    from sphinx_gallery.scrapers import figure_rst

    seen = _SCRAPED.setdefault(str(block_vars["src_file"]), set())
    found = []
    for value in list(block_vars["example_globals"].values()):
        if isinstance(value, Path) and value.suffix.lower() == ".png" and value.is_file():
            key = (str(value.resolve()), value.stat().st_mtime)
            if key not in seen:
                seen.add(key)
                found.append(value)
    paths = []
    iterator = block_vars["image_path_iterator"]
    for src, dst in zip(found, iterator):
        shutil.copyfile(src, dst)
        paths.append(PurePosixPath(dst))
    return figure_rst(paths, gallery_conf["src_dir"]) if paths else ""


# ---------------------------------------------------------------- missing docstrings

_DOCUMENTED_KINDS = {"module", "class", "exception", "function", "method"}


_SURFACE: set[int] = set()


def public_surface() -> set[int]:
    """ids of the objects a user imports: every name of ``overseg.__all__`` and of the
    ``__all__`` of each public top-level unit (``overseg.io``, ``overseg.tiles``, ...), their
    modules included. The helpers a package keeps in its own submodules are documented too,
    but only these must have a docstring."""
    import importlib
    import pkgutil

    if _SURFACE:
        return _SURFACE
    root = importlib.import_module("overseg")
    units = [root]
    for info in pkgutil.iter_modules(root.__path__):
        if not info.name.startswith("_"):
            try:
                units.append(importlib.import_module(f"overseg.{info.name}"))
            except ImportError:
                continue
    for mod in units:
        _SURFACE.add(id(mod))
        for n in public_names(mod):
            _SURFACE.add(id(getattr(mod, n, None)))
    return _SURFACE


def _check_docstring(app, what, name, obj, options, lines) -> None:
    public = not any(part.startswith("_") for part in name.split("."))
    if what in _DOCUMENTED_KINDS and public and not any(line.strip() for line in lines):
        if id(obj) in public_surface():
            logger.warning("%s %s has no docstring (every public name is documented)", what,
                           name)


# ---------------------------------------------------------------- API reference pages
#
# One page per public module, written into docs/generated/ when the build starts, from the
# package as it is imported then (so the reference follows any module move): the module
# docstring, then every public name (the module's __all__) with autodoc. A name that a package
# re-exports from a public module that has its own page is a one-line alias pointing there,
# so every object is described once.


def _public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


def public_names(mod) -> list[str]:
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [n for n, v in vars(mod).items()
                 if getattr(v, "__module__", None) == mod.__name__ and callable(v)]
    return [n for n in names if not n.startswith("_")]


def documented_modules(root: str = "overseg") -> list[str]:
    """Every public module of the package, depth first: each gets a page. A name a package
    re-exports from one of them is described on the defining module's page."""
    import importlib
    import pkgutil

    out = []

    def walk(name: str) -> None:
        mod = importlib.import_module(name)
        out.append(name)
        if not hasattr(mod, "__path__"):
            return
        for info in sorted(pkgutil.iter_modules(mod.__path__), key=lambda i: i.name):
            if info.name.startswith("_"):
                continue
            sub_name = f"{name}.{info.name}"
            try:
                importlib.import_module(sub_name)
            except ImportError as exc:  # an optional dependency is missing: say so
                logger.warning("API reference: cannot import %s (%s)", sub_name, exc)
                continue
            walk(sub_name)

    walk(root)
    return out


def canonical(mod_name: str, attr: str, documented: set[str]) -> str:
    """The dotted name ``mod_name.attr`` is documented under when it is an alias of an
    object defined in another documented module (``overseg.load`` -> ``overseg.io.read``),
    else ``""``."""
    import importlib

    obj = getattr(importlib.import_module(mod_name), attr, None)
    home = getattr(obj, "__module__", None)
    qual = getattr(obj, "__qualname__", None)
    if not home or not qual or home == mod_name or home not in documented:
        return ""
    return f"{home}.{qual}"


def _kind(obj) -> str:
    import inspect

    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if callable(obj):
        return "function"
    return "data"


def module_page(name: str, documented: set[str]) -> str:
    import importlib

    from sphinx.pycode import ModuleAnalyzer, PycodeError

    mod = importlib.import_module(name)
    try:
        comments = ModuleAnalyzer.for_module(name).find_attr_docs()
    except PycodeError:
        comments = {}
    comments = {k: v for k, v in comments.items() if k[0] == ""}
    comments = {(name, k[1]): v for k, v in comments.items()}
    lines = [f"``{name}``", "=" * (len(name) + 4), "", f".. automodule:: {name}",
             "   :no-members:", ""]
    aliases = []
    for attr in public_names(mod):
        obj = getattr(mod, attr)
        kind = _kind(obj)
        real = canonical(name, attr, documented)
        if real:
            aliases.append((attr, kind, real))
            continue
        if kind == "class":
            lines += [f".. autoclass:: {name}.{attr}", "   :members:", "   :show-inheritance:", ""]
        elif kind == "data" and (name, attr) not in comments:
            # a constant has no docstring of its own (its __doc__ is its type's): name it
            # and its type; a ``#:`` comment above it in the source becomes its description
            lines += [f".. py:data:: {attr}", f"   :type: {type(obj).__name__}", "",
                      f"   Module constant (``{type(obj).__name__}``).", ""]
        else:
            lines += [f".. auto{kind}:: {name}.{attr}", ""]
            if kind == "data":
                lines += ["   :no-value:", ""]
    if aliases:
        lines += [".. rubric:: Re-exported names", ""]
        for attr, kind, real in aliases:
            lines += [f".. overseg-alias:: {name}.{attr}", f"   :target: {real}",
                      f"   :kind: {kind}", ""]
    subs = [m for m in documented if m.rpartition(".")[0] == name]
    if subs:
        lines += [".. rubric:: Modules", ""] + [f"* :mod:`{m}`" for m in subs] + [""]
    return "\n".join(lines)


_ROLE = {"class": "class", "exception": "exc", "function": "func", "data": "data"}


class OversegAlias(SphinxDirective):
    """``.. overseg-alias:: overseg.io.PointCloud`` with ``:target:`` (the defining module's
    name) and ``:kind:``: an entry for a re-exported name that links to the one description.

    The name is registered in the Python domain as an *alias* (like autodoc's ``:canonical:``),
    so ``:class:`overseg.io.PointCloud``` resolves and appears in ``objects.inv``, while a short
    or fuzzy reference (``PointCloud``) finds the defining entry only: no ambiguity.
    """

    required_arguments = 1
    option_spec = {"target": str, "kind": str}

    def run(self) -> list[nodes.Node]:
        name = self.arguments[0]
        kind = self.options.get("kind", "function")
        target = self.options["target"]
        node_id = name
        anchor = nodes.target("", "", ids=[node_id])
        self.state.document.note_explicit_target(anchor)
        domain = self.env.get_domain("py")
        domain.note_object(name, kind, node_id, aliased=True, location=self.get_location())
        short = name.rpartition(".")[2]
        text = f"``{short}`` -- alias of :{_ROLE.get(kind, 'obj')}:`{target}`."
        box = nodes.container()
        self.state.nested_parse(StringList([text], source=name), self.content_offset, box)
        return [anchor, *box.children]


ALIASES: dict[str, str] = {}  # re-exported name -> the defining module's name


def _through_alias(name: str) -> str:
    """``overseg.graph.SuperpointGraph.to_pyg`` -> ``overseg.graph.superpoint.SuperpointGraph
    .to_pyg``: a member reference through a re-exported class name."""
    head = name
    while head:
        if head in ALIASES:
            return ALIASES[head] + name[len(head):]
        head = head.rpartition(".")[0]
    return name


def _missing_reference(app, env, node, contnode):
    """Python references the domain does not find on its own: a member reached through a
    re-exported name (``overseg.graph.SuperpointGraph.to_pyg``), and a short reference written
    against a package's namespace (``:func:`knn``` in ``overseg.ops.features``, where ``knn``
    is ``overseg.ops.knn``), looked up in the enclosing packages, innermost first."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    module = node.get("py:module") or ""
    if not (module.startswith("overseg") or target.startswith("overseg")):
        return None
    domain = env.get_domain("py")
    candidates = [target] if target.startswith("overseg") else []
    parts = module.split(".") if module.startswith("overseg") else []
    candidates += [".".join(parts[:d] + [target]) for d in range(len(parts), 0, -1)]
    for cand in candidates:
        full = _through_alias(cand)
        found = domain.find_obj(env, "", None, full, node.get("reftype"), 0)
        if found:
            full, _ = found[0]
            new = node.deepcopy()
            new["reftarget"] = full
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"],
                                       full, new, contnode)
    return None


def write_api_pages(app) -> None:
    import importlib

    out = Path(app.srcdir) / "generated"
    out.mkdir(exist_ok=True)
    mods = documented_modules()
    documented = set(mods)
    keep = set()
    ALIASES.clear()
    for name in mods:
        mod = importlib.import_module(name)
        for attr in public_names(mod):
            real = canonical(name, attr, documented)
            if real:
                ALIASES[f"{name}.{attr}"] = real
    for name in mods:
        path = out / f"{name}.rst"
        text = module_page(name, documented)
        keep.add(path.name)
        if not path.exists() or path.read_text() != text:  # unchanged pages stay cached
            path.write_text(text)
    for stale in out.glob("*.rst"):
        if stale.name not in keep:
            stale.unlink()


def setup(app):
    app.add_directive("overseg-cli", OversegCli)
    app.add_directive("overseg-alias", OversegAlias)
    app.connect("builder-inited", write_api_pages)
    app.connect("missing-reference", _missing_reference)
    app.connect("autodoc-process-docstring", _check_docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
