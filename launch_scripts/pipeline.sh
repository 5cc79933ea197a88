#!/usr/bin/env bash
# fmrl's main job with sensible defaults. Today it runs the offline stages that exist:
# reference controllers, a REINFORCE policy, and its held-out evaluation. Output goes to
# ${FMRL_OUT:-bags/run-<time>}. Environment: FMRL_STEPS (REINFORCE budget, default 20000000),
# FMRL_SEED (default 0).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${FMRL_OUT:-bags/run-$(date -u +%Y%m%dT%H%M%SZ)}
steps=${FMRL_STEPS:-20000000}
seed=${FMRL_SEED:-0}
mkdir -p "$out"
cargo build --release --locked -p fmrl
fmrl=target/release/fmrl
echo "== reference controllers on the 10,000 held-out serves"
for c in oracle chase random; do
  "$fmrl" eval --controller "$c" --serves 10000 --json | tee "$out/eval-$c.json"
done
echo "== REINFORCE, $steps environment steps, seed $seed"
"$fmrl" train reinforce --steps "$steps" --seed "$seed" --out "$out/reinforce.fmrlpol" --json \
  | tee "$out/train-reinforce.json"
echo "== REINFORCE policy on the held-out serves"
"$fmrl" eval --policy "$out/reinforce.fmrlpol" --serves 10000
echo "results in $out"
