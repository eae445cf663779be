#!/usr/bin/env bash
# Peer comparison of sflm against NumPy and OpenCV: see bench/README.md.
# Usage: bench/run_peers.sh [peers.py options]   (e.g. --out bench/peers.md)
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
bench_setup requirements.txt

# These OpenBLAS settings slow NumPy down on this machine; drop them for the peers only.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    "$venv/bin/python" "$bench_dir/peers.py" --sflm "$sflm" "$@"
