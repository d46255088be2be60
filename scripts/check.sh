#!/usr/bin/env bash
# Every check CI runs, in one place: Rust tests, Rust lints and formatting, the Python
# lint, the stub check of the compiled module, and the whole pytest suite.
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
ruff check python tests benches
echo "== mypy stubtest of seqslam_rs._core"
python -m mypy.stubtest seqslam_rs._core
echo "== pytest"
python -m pytest -q
