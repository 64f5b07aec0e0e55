"""Sphinx configuration of the overseg documentation (built by tools/build_docs.sh)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# the package of this checkout (python/) when its native module is built there (a development
# tree, tools/dev_build.sh), else the installed one (CI: pip install .); OVERSEG_DOCS_INSTALLED=1
# forces the installed one
# (the compiled module, not the committed _core.pyi stub)
_pkg = ROOT / "python" / "overseg"
checkout_built = any(_pkg.glob("_core*.so")) or any(_pkg.glob("_core*.pyd"))
if os.environ.get("OVERSEG_DOCS_INSTALLED") != "1" and checkout_built:
    sys.path.insert(0, str(ROOT / "python"))
sys.path.insert(0, str(DOCS / "_ext"))

# the API pages import every public submodule; ``python -m overseg`` would run the CLI
sys.modules.setdefault("overseg.__main__", __import__("types").ModuleType("overseg.__main__"))

import overseg  # noqa: E402

project = "overseg"
author = "overseg developers"
copyright = "overseg developers, BSD-3-Clause"
release = overseg.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "overseg_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "notes/**",
    "examples/README.txt",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
    "auto_examples/*.zip",
    "auto_examples/*.json",
    "auto_examples/*.md5",
]

# --- API reference: generated from the package at build time
# (overseg_docs writes one page per public module into docs/generated/ at each build)
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_member_order = "bysource"
autodoc_preserve_defaults = True
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
# the knob groups of overseg.SegmentConfig's docstring, rendered like "Parameters"
napoleon_custom_sections = [
    (name, "params_style")
    for name in ("Voxel rule", "Neighbourhoods", "Descriptors", "Count",
                 "Clustering (:func:`overseg.ops.cluster_superpoints`)")
]

# --- broken references fail the build (tools/build_docs.sh passes -n -W). Targets outside
# overseg (numpy, torch, typing, the free-text types of numpydoc "Parameters" sections such as
# "(N, 3) float array") cannot be resolved offline, so only class/object references that do
# not name overseg are let through; a broken :func:, :meth:, :mod:, :attr: or any overseg.*
# target is an error.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:(class|obj|data|exc)", r"(?!overseg\.).*"),
    (r"py:mod", r"(?!overseg(\.|$)).*"),  # standard-library modules (no intersphinx offline)
]

# --- MyST: the Markdown pages and the included files (RESULTS.md, ARCHITECTURE.md, model card)
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]  # included files start at their own heading depth

# --- executed examples: building the docs runs every docs/examples/plot_*.py
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "image_scrapers": ("overseg_docs.png_scraper",),
    "reset_modules": (),
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "remove_config_comments": True,
    "download_all_examples": False,
    "show_memory": False,
    "min_reported_time": 0,
    "within_subsection_order": "FileNameSortKey",
}

html_theme = "furo" if __import__("importlib.util").util.find_spec("furo") else "alabaster"
html_title = f"overseg {release}"
html_static_path: list[str] = []
