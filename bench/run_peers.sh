#!/usr/bin/env bash
# Peer comparison of sflm against NumPy and OpenCV: see bench/README.md.
# Usage: bench/run_peers.sh [peers.py options]   (e.g. --out bench/peers.md)
set -euo pipefail

bench_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo_root="$(dirname "$bench_dir")"
venv="$bench_dir/.venv"

if [[ ! -x "$venv/bin/python" ]]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r "$bench_dir/requirements.txt"

(cd "$repo_root" && cargo build --release -p sflm-cli)
target_dir="${CARGO_TARGET_DIR:-target}"
[[ "$target_dir" = /* ]] || target_dir="$repo_root/$target_dir"

# These OpenBLAS settings slow NumPy down on this machine; drop them for the peers only.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    "$venv/bin/python" "$bench_dir/peers.py" --sflm "$target_dir/release/sflm" "$@"
