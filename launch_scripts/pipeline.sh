#!/usr/bin/env bash
# fmrl's main job: the whole pipeline from scratch as separate ROS 2 node processes over DDS
# (`fmrl launch`): a simulator/actor pair, the learner (REINFORCE warm-up, DAgger with the
# diagnosis expert, verification-guided repair), two diagnosers and two verifiers, configured by
# launch_scripts/fmrl_params.yaml. It ends with the final policy evaluated on the 10,000 held-out
# serves. Results and per-node logs go to ${FMRL_OUT:-bags/run-<time>}; extra arguments go to
# `fmrl launch` (e.g. --pairs 2, --set learner:reinforce_steps=1000000, --json).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${FMRL_OUT:-bags/run-$(date -u +%Y%m%dT%H%M%SZ)}
./scripts/setup-openssl.sh
cargo build --release --locked --workspace --bins
exec target/release/fmrl launch --params-file launch_scripts/fmrl_params.yaml --out "$out" "$@"
