# Sourced by the bench scripts: `bench_setup REQUIREMENTS` creates bench/.venv if missing,
# installs bench/REQUIREMENTS into it and builds sflm in release mode; it sets `bench_dir`,
# `venv` (the virtualenv) and `sflm` (the binary).
bench_setup() {
    bench_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
    local repo_root target_dir
    repo_root="$(dirname "$bench_dir")"
    venv="$bench_dir/.venv"
    if [[ ! -x "$venv/bin/python" ]]; then
        python3 -m venv "$venv"
    fi
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$bench_dir/$1"
    (cd "$repo_root" && cargo build --release -p sflm-cli)
    target_dir="${CARGO_TARGET_DIR:-target}"
    [[ "$target_dir" = /* ]] || target_dir="$repo_root/$target_dir"
    sflm="$target_dir/release/sflm"
}
