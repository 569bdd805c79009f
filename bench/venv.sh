#!/usr/bin/env bash
# Creates (once) the Python virtual environment the peer benchmarks run in, and prints its
# python. Usage: PY=$(bench/venv.sh); "$PY" bench/some_peer.py ...
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --upgrade pip >&2
fi
if ! "$venv/bin/python" -c "import numpy, scipy, potpourri3d, pyFM, robust_laplacian" 2>/dev/null; then
  "$venv/bin/pip" install --quiet numpy scipy potpourri3d pyfmaps robust-laplacian >&2
fi
echo "$venv/bin/python"
