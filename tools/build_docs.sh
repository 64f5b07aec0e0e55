#!/usr/bin/env bash
# Build the docs site (docs/ -> docs/_build/html, or the folder given) with warnings as errors:
# a broken reference (nitpicky), a reST error or a missing docstring of a public name, and a
# failing gallery example all fail the build. Every docs/examples/plot_*.py is run. Then
# tests/docs/test_docs.py checks the built inventory: every name of overseg.__all__ and every
# subcommand of `overseg` has an entry.
# Needs: pip install ".[docs]"  (Sphinx, MyST, sphinx-gallery, furo; torch and Dask for examples)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/_build/html}
start=$(date +%s)
rm -rf docs/auto_examples docs/generated   # examples and API pages are made fresh every time
python -m sphinx -b html -n -W --keep-going -T -E docs "$out"
echo "docs: built $out in $(( $(date +%s) - start )) s"
# the same package the build documented (docs/conf.py): this checkout's when its _core is built
# (the compiled module, not the committed _core.pyi stub)
if compgen -G "python/overseg/_core*.so" >/dev/null && [ "${OVERSEG_DOCS_INSTALLED:-}" != 1 ]; then
    export PYTHONPATH="$PWD/python${PYTHONPATH:+:$PYTHONPATH}"
fi
OVERSEG_DOCS_HTML="$out" python -m pytest -q -p no:cacheprovider tests/docs/test_docs.py
