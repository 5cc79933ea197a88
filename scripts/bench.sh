#!/usr/bin/env bash
# Measures every hot path beside its reference and rewrites BENCHMARKS.md: installs ddsperf
# (scripts/setup-bench.sh), builds the release binaries, runs `fmrl bench` with any extra
# arguments (e.g. --sections compute,dds --json). Most of the time is the pipeline section: a
# launch and the same work in one process, each certifying for up to the parameters file's
# certify_rounds times certify_budget_s (shorter with
# `--launch-arg=--set --launch-arg=learner:certify_budget_s=60`); then the certifier section,
# whose run over all of the serve space takes its target's 10 minutes. Run nothing else
# meanwhile.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-bench.sh
cargo build --release --workspace --bins --locked
exec target/release/fmrl bench "$@"
