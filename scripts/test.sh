#!/usr/bin/env bash
# Every check fmrl has: formatting, lints, and all tests. This is the README's test command and
# what CI runs (.ci/run). It installs nothing by hand: Rust dependencies come from Cargo.lock.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test"
cargo test --workspace --locked
