#!/usr/bin/env bash
# Developer build without pip: compiles _core into build/dev-$NAME and installs it
# atomically into python/overseg/ so that `PYTHONPATH=python` imports it. Processes that
# already loaded the old module keep it (rename, not overwrite).
#   tools/dev_build.sh [NAME]     (NAME defaults to "main")
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:-main}
bdir=build/dev-$name
py=$(command -v python3)
if [ ! -f "$bdir/CMakeCache.txt" ]; then
  cmake -S . -B "$bdir" -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython_EXECUTABLE="$py" >/dev/null
fi
if ! cmake --build "$bdir" -j 2 > "$bdir/build.log" 2>&1; then
  grep -E 'error|Error' -A3 "$bdir/build.log" | head -n 60 >&2
  echo "build failed (full log: $bdir/build.log)" >&2
  exit 1
fi
so=$(ls "$bdir"/_core*.so 2>/dev/null | head -n1)
[ -n "$so" ] || { echo "build failed" >&2; exit 1; }
base=$(basename "$so")
cp "$so" "python/overseg/.$base.tmp.$$"
mv -f "python/overseg/.$base.tmp.$$" "python/overseg/$base"
echo "installed python/overseg/$base"
