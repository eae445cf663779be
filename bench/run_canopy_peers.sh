#!/usr/bin/env bash
# Canopy peers: sflm against OpenCV StereoSGBM and StereoBM on the same pairs, see
# bench/README.md ("Canopy peers").
# Usage: bench/run_canopy_peers.sh [canopy_peers.py options]   (e.g. --out bench/canopy_peers.md)
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
bench_setup canopy-requirements.txt

# The Middlebury Aloe pair and its ground truth, from OpenCV's sample data as Debian ships it
# (opencv-doc, about 96 MB, fetched once). Without apt-get or the package the pair is skipped
# and the report says so.
aloe="$bench_dir/.data/aloe"
if [[ ! -f "$aloe/aloeGT.png" ]] && command -v apt-get >/dev/null && command -v dpkg-deb >/dev/null; then
    tmp="$(mktemp -d)"
    data=./usr/share/doc/opencv-doc/examples/data
    if (cd "$tmp" && apt-get download opencv-doc >/dev/null 2>&1) \
        && dpkg-deb --fsys-tarfile "$tmp"/opencv-doc_*.deb \
            | tar -x -C "$tmp" "$data/aloeL.jpg" "$data/aloeR.jpg" "$data/aloeGT.png"; then
        mkdir -p "$aloe"
        mv "$tmp/$data"/aloe{L.jpg,R.jpg,GT.png} "$aloe/"
    else
        echo "note: could not get opencv-doc's Aloe pair; it is skipped" >&2
    fi
    rm -rf "$tmp"
fi

# These OpenBLAS settings slow NumPy down on this machine; drop them for the peers only.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    "$venv/bin/python" "$bench_dir/canopy_peers.py" --sflm "$sflm" \
    --aloe-dir "$aloe" "$@"
