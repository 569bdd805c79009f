#!/usr/bin/env bash
# One command for the collection peer benchmark (see bench/README.md): builds cycomatch,
# creates the Python environment with pyFM once, runs bench/peer_collection.py and writes its
# table into BENCHMARKS.md. Extra arguments go to the script, e.g.
#   bench/peer_collection.sh --dataset tosca_r --glob 'dog*'
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
PY=$(bench/venv.sh)
exec "$PY" bench/peer_collection.py --write BENCHMARKS.md "$@"
