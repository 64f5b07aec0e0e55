#!/usr/bin/env bash
# Regenerates python/overseg/_core.pyi from the built extension with nanobind's stub
# generator (signatures from the nb::arg names, docstrings from the bindings), so the stub
# is never edited by hand. tests/test_stubs.py fails when the committed stub is stale.
#   tools/dev_build.sh NAME && tools/gen_stubs.sh      (needs `pip install nanobind`)
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="python${PYTHONPATH:+:$PYTHONPATH}"
python3 -c "import nanobind.stubgen" 2>/dev/null || {
  echo "nanobind.stubgen not importable: pip install nanobind" >&2
  exit 1
}
python3 -m nanobind.stubgen -q -m overseg._core -o python/overseg/_core.pyi
echo "wrote python/overseg/_core.pyi (nanobind $(python3 -c 'import nanobind; print(nanobind.__version__)'))"
