#!/usr/bin/env bash
# Every check fmrl has: formatting, lints, all Rust tests, and the interop tests against
# independent peers (onnx, onnxruntime, rosidl_adapter, Cyclone DDS, rclpy on Fast DDS, a secured
# Fast DDS peer). This is the README's test command and what CI runs
# (.ci/run). Rust dependencies come from Cargo.lock; the Python peers are installed, pinned, by
# scripts/setup-python.sh into .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== OpenSSL headers (the openssl crate of DDS Security builds against them)"
./scripts/setup-openssl.sh
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo build (every binary: the end-to-end tests start them as processes)"
cargo build --workspace --bins --locked
cargo build --workspace --examples --locked
echo "== benchmark peer (ddsperf, pinned; the bench smoke test runs it) and tmux (pinned; the dashboard's test drives it)"
./scripts/setup-bench.sh
./scripts/setup-debian.sh
echo "== cargo test"
cargo test --workspace --locked
echo "== fuzz targets, 10 s each (scripts/fuzz.sh; the full run is 1,000,000 executions each)"
./scripts/fuzz.sh --quick
echo "== interop tests (pytest, pinned peers in .venv; the secured Fast DDS peer, built here)"
./scripts/setup-python.sh
./scripts/setup-secure-peer.sh
FMRL_BIN=target/debug/fmrl .venv/bin/python -m pytest -q tests/interop
