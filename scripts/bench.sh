#!/usr/bin/env bash
# Measures every hot path beside its reference and rewrites BENCHMARKS.md: installs ddsperf
# (scripts/setup-bench.sh), builds the release binaries, runs `fmrl bench` with any extra
# arguments (e.g. --sections compute,dds --json). The whole run takes about four minutes on
# 2 cores, two or three of them the pipeline; run nothing else meanwhile.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-bench.sh
cargo build --release --workspace --bins --locked
exec target/release/fmrl bench "$@"
