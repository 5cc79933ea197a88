#!/usr/bin/env bash
# fmrl's main job with sensible defaults, as separate offline stages (the node pipeline over DDS
# replaces this once it exists): reference controllers, a deliberately short REINFORCE run (the
# paper's "poor policy"), DAgger with the diagnosis expert from it, and held-out evaluations.
# Output goes to ${FMRL_OUT:-bags/run-<time>}. Environment: FMRL_STEPS (REINFORCE budget,
# default 3000000), FMRL_SEED (default 0), FMRL_MAX_LABELS (default 5000).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${FMRL_OUT:-bags/run-$(date -u +%Y%m%dT%H%M%SZ)}
steps=${FMRL_STEPS:-3000000}
seed=${FMRL_SEED:-0}
max_labels=${FMRL_MAX_LABELS:-5000}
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
echo "== DAgger with the diagnosis expert, at most $max_labels labels"
"$fmrl" train dagger --init "$out/reinforce.fmrlpol" --seed "$seed" --max-labels "$max_labels" \
  --out "$out/dagger.fmrlpol" --dataset-out "$out/dataset.jsonl"
echo "== held-out evaluation of both policies"
"$fmrl" eval --policy "$out/reinforce.fmrlpol" --serves 10000
"$fmrl" eval --policy "$out/dagger.fmrlpol" --serves 10000
echo "results in $out"
