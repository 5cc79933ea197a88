#!/usr/bin/env bash
# Runs the small secured pipeline of tests/interop/test_security.py N times (`fmrl launch
# --keystore`, one keystore for all runs) and prints, per run, the failures the learner counted
# against the failures the diagnosers answered, with the DAgger serves and stop reason. Extra
# arguments go to `fmrl launch`, e.g. `--set pong_sim:wait_for_learner=false` for the
# simulator that plays before the learner's first status. Run from anywhere; uses
# target/debug (scripts/test.sh builds it).
#   scripts/secured_pipeline_loop.sh 5 [FMRL LAUNCH ARGUMENTS...]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
shift || true
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for i in $(seq 1 "$runs"); do
  target/debug/fmrl --quiet launch --keystore "$work/keystore" --domain-id 93 --out "$work/run-$i" \
    --json --held-out-serves 1000 --time-limit-s 300 \
    --set learner:reinforce_steps=200000 --set learner:max_iterations=3 \
    --set learner:serves_per_iteration=3000 --set learner:validation_serves=1000 \
    --set learner:repair_rounds=1 --set learner:certify_rounds=1 \
    --set learner:certify_budget_s=6 --set learner:certify_task_s=2 "$@" > "$work/run-$i.json"
  python3 - "$work/run-$i/learner/report.json" "$i" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
t = r["dagger_totals"]
print(f"run {sys.argv[2]}: failures counted {r['failures_seen']}, diagnosed {t['failures']}, "
      f"DAgger serves {t['serves']}, stop {r['dagger_stop']}")
PY
done
