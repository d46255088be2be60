#!/usr/bin/env bash
# Every check CI runs, in one place: Rust tests, Rust lints and formatting, the Python
# lint, the stub check of the compiled module, the API reference build, the wheel installed
# and run without a Rust toolchain, and the whole pytest suite.
# Run after `pip install ".[test]"` (the README's second command does both).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== cargo test (core crate)"
cargo test -p seqslam-core --release --quiet
echo "== ruff"
ruff check python tests benches examples scripts
echo "== mypy stubtest of seqslam_rs._core"
python -m mypy.stubtest seqslam_rs._core
echo "== API reference (pdoc, warnings are errors)"
api_out=$(mktemp -d)
python scripts/api_docs.py "$api_out"
rm -rf "$api_out"
echo "== wheel: abi3 build, installed and run in a fresh venv without Rust"
bash scripts/wheel_check.sh
echo "== browser for the match-browser test (Debian's chromium and chromium-driver)"
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
    sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get install -y -q chromium chromium-driver \
        || { $sudo apt-get update -q && $sudo apt-get install -y -q chromium chromium-driver; }
fi
echo "== pytest"
python -m pytest -q
