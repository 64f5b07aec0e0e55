"""The docs cover the public surface: every name of overseg.__all__ and every subcommand of
``overseg`` has a page / entry.

Two levels: the generated sources (the API pages and the CLI reference that
docs/_ext/overseg_docs.py writes at build time, checked without building), and the built
inventory ``objects.inv`` (with OVERSEG_DOCS_HTML=<html folder>, as tools/build_docs.sh runs
it, or a quick build without the gallery under ``-m slow``). Skips when Sphinx is absent.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))

import overseg  # noqa: E402
import overseg_docs  # noqa: E402
from overseg.cli import build_parser  # noqa: E402

PUBLIC = [n for n in overseg.__all__ if not n.startswith("_")]


def subcommand_names() -> list[str]:
    return list(overseg_docs.subcommands(build_parser()))


def test_parser_has_the_documented_subcommands():
    names = subcommand_names()
    for name in ("segment", "render", "demo", "colorize", "view", "evaluate", "train"):
        assert name in names


def test_every_public_name_is_on_the_top_level_page():
    mods = overseg_docs.documented_modules()
    page = overseg_docs.module_page("overseg", set(mods))
    for name in PUBLIC:
        directive = [ln for ln in page.splitlines()
                     if ln.startswith(".. ") and (ln.endswith(f":: overseg.{name}")
                                                  or ln.endswith(f":: {name}"))]
        assert directive, f"overseg.{name} has no entry on the API page"


def test_public_modules_have_pages():
    mods = set(overseg_docs.documented_modules())
    for name in ("overseg", "overseg.io", "overseg.ops", "overseg.tiles", "overseg.hierarchy",
                 "overseg.graph", "overseg.render", "overseg.evaluate", "overseg.cli"):
        assert name in mods
    assert not any(part.startswith("_") for m in mods for part in m.split("."))


def test_every_subcommand_and_option_is_in_the_cli_reference():
    parser = build_parser()
    text = "\n".join(overseg_docs.cli_rst(parser))
    for name, (_, sub) in overseg_docs.subcommands(parser).items():
        assert f".. _cli-{name}:" in text
        assert f".. program:: overseg {name}" in text
        for action in sub._actions:
            for opt in action.option_strings:
                assert opt in text, f"overseg {name} {opt} missing from the CLI reference"


def test_each_guide_page_is_in_the_toctree():
    index = (DOCS / "index.md").read_text()
    for page in sorted((DOCS / "guide").glob("*.md")) + sorted((DOCS / "reference").glob("*")):
        assert f"{page.parent.name}/{page.stem}" in index, page


def load_inventory(html: Path) -> dict[str, dict[str, object]]:
    from sphinx.util.inventory import InventoryFile

    with open(html / "objects.inv", "rb") as fh:
        inv = InventoryFile.load(fh, str(html), os.path.join)
    return {kind: dict(entries) for kind, entries in getattr(inv, "data", inv).items()}


def built_html(tmp_path_factory) -> Path:
    given = os.environ.get("OVERSEG_DOCS_HTML")
    if given:
        return Path(given)
    out = tmp_path_factory.mktemp("docs_html")
    subprocess.run(
        [sys.executable, "-m", "sphinx", "-b", "html", "-q", "-D", "plot_gallery=0",
         "-d", str(out / ".doctrees"), str(DOCS), str(out)],
        check=True, cwd=ROOT,
    )
    return out


@pytest.fixture(scope="module")
def inventory(tmp_path_factory):
    return load_inventory(built_html(tmp_path_factory))


needs_build = pytest.mark.skipif(
    not os.environ.get("OVERSEG_DOCS_HTML"),
    reason="set OVERSEG_DOCS_HTML to a built site (tools/build_docs.sh does), or run -m slow",
)


def check_inventory(inv):
    py = {k: v for kind, entries in inv.items() if kind.startswith("py:") for k, v in
          entries.items()}
    missing = [n for n in PUBLIC if n != "__version__" and f"overseg.{n}" not in py]
    assert not missing, f"no API entry for: {missing}"
    labels = inv.get("std:label", {})
    missing = [n for n in subcommand_names() if f"cli-{n}" not in labels]
    assert not missing, f"no CLI reference entry for: {missing}"
    options = inv.get("std:cmdoption", {})
    # Sphinx names a subcommand's options PROGRAM-WITH-HYPHENS.OPTION
    for name in subcommand_names():
        assert any(k.startswith(f"overseg-{name}.") for k in options), name
    assert "overseg-segment.--tile-size" in options


@needs_build
def test_built_inventory_has_every_public_name_and_subcommand(inventory):
    check_inventory(inventory)


@pytest.mark.slow
@pytest.mark.skipif(bool(os.environ.get("OVERSEG_DOCS_HTML")), reason="checked on that build")
def test_quick_build_has_every_public_name_and_subcommand(tmp_path_factory):
    pytest.importorskip("sphinx_gallery")
    check_inventory(load_inventory(built_html(tmp_path_factory)))
