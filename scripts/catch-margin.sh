#!/usr/bin/env bash
# Trains DAgger policies in stricter games (`fmrl train dagger --catch-margin M`) from one
# REINFORCE policy and certifies each against the game itself, then writes
# docs/catch-margin.md. Every certification first runs SECONDS_SHORT on all cores, one margin
# after another; then margin 0 and the best margin of those run SECONDS_LONG each (the
# target's budget) on all cores, one after another, and the checker re-checks the best
# margin's certificate. Run nothing else meanwhile.
# Usage: scripts/catch-margin.sh [MARGINS besides 0, the game itself (default "0.01 0.02 0.03")]
set -euo pipefail
cd "$(dirname "$0")/.."
MARGINS="0 ${1:-0.01 0.02 0.03}"
SECONDS_SHORT=${SECONDS_SHORT:-120}
SECONDS_LONG=${SECONDS_LONG:-600}
SEED=${SEED:-0}
cargo build --release -p fmrl --locked
fmrl=target/release/fmrl
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
started=$(date -u '+%Y-%m-%d %H:%M UTC')
"$fmrl" train reinforce --steps 3000000 --seed "$SEED" --out "$work/reinforce.fmrlpol" --quiet --json \
  > "$work/reinforce.json"
for m in $MARGINS; do
  "$fmrl" train dagger --init "$work/reinforce.fmrlpol" --seed "$SEED" --catch-margin "$m" \
    --out "$work/dagger-$m.fmrlpol" --quiet --json > "$work/train-$m.json"
  "$fmrl" certify --policy "$work/dagger-$m.fmrlpol" --time-limit "$SECONDS_SHORT" --quiet \
    --out "$work/short-$m.jsonl" --json > "$work/short-$m.json"
done
# The margin with the least open volume in the short runs, beside margin 0.
best=$(python3 - "$work" $MARGINS <<'EOF'
import json, sys
work, margins = sys.argv[1], sys.argv[2:]
print(min(margins, key=lambda m: json.load(open(f"{work}/short-{m}.json"))["open_fraction"]))
EOF
)
long=$(printf '%s\n' 0 "$best" | sort -u)
for m in $long; do
  "$fmrl" certify --policy "$work/dagger-$m.fmrlpol" --time-limit "$SECONDS_LONG" --quiet \
    --out "$work/long-$m.jsonl" --json > "$work/long-$m.json"
done
start=$(date +%s.%N)
"$fmrl" certify check "$work/long-$best.jsonl" --policy "$work/dagger-$best.fmrlpol" --quiet \
  --json > "$work/check.json"
python3 -c 'import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 1))' \
  "$start" "$(date +%s.%N)" > "$work/check.seconds"
# The best margin's policy is kept, once its certificate checks, for
# `fmrl certify --policy docs/dagger-margin.fmrlpol`.
cp "$work/dagger-$best.fmrlpol" docs/dagger-margin.fmrlpol
python3 - "$work" "$started" "$SECONDS_SHORT" "$SECONDS_LONG" "$SEED" "$MARGINS" "$long" \
  "$(nproc) cores, $(uname -sr)" "$(git rev-parse --short HEAD)" "$best" <<'EOF' \
  > docs/catch-margin.md
import json, sys
work, started, short, long_s, seed, margins, long, machine, commit, best = sys.argv[1:]
margins, long = margins.split(), long.split()
load = lambda name: json.load(open(f"{work}/{name}.json"))
print("# DAgger in a stricter game: certified fractions by catch margin\n")
print(f"Written by `scripts/catch-margin.sh` on {started} ({machine}; fmrl at commit {commit}); "
      "do not edit by hand. docs/PERFORMANCE.md says why the margin matters.\n")
print(f"One REINFORCE policy (`fmrl train reinforce --steps 3000000 --seed {seed}`), then per "
      f"margin M `fmrl train dagger --seed {seed} --catch-margin M` and `fmrl certify "
      f"--time-limit {short}` on every core, against the game itself (catch margin 0). "
      "Held-out misses are those of the 10,000 serves of `fmrl eval`.\n")
print("| catch margin | labels | held-out misses | certified | failing boxes | failing | open |")
print("|---:|---:|---:|---:|---:|---:|---:|")
for m in margins:
    t, c = load(f"train-{m}"), load(f"short-{m}")
    print(f"| {m} | {t['totals']['labels']} | {t['held_out']['misses']} | "
          f"{c['certified_fraction']:.4f} | {c['failing']} | {c['failing_fraction']:.2e} | "
          f"{c['open_fraction']:.4f} |")
print(f"\nThen {' and '.join(long)} with a budget of {long_s} s each, on every core, one after "
      f"another; `fmrl certify check` re-checked the certificate of margin {best}:\n")
print("| catch margin | boxes | certified | failing boxes | open | prover | checker |")
print("|---:|---:|---:|---:|---:|---:|---|")
k, seconds = load("check"), open(f"{work}/check.seconds").read().strip()
verdicts = []
for m in long:
    c = load(f"long-{m}")
    checker = (f"accepted: {k['certified']} boxes re-proved in {seconds} s" if m == best
               else "not run")
    print(f"| {m} | {c['boxes']} | {c['certified_fraction']:.6f} | {c['failing']} | "
          f"{c['open_fraction']:.3e} | {c['seconds']:.0f} s | {checker} |")
    decided = c["open_fraction"] <= 1e-6
    how = (f"decided all of S within the budget ({c['seconds']:.0f} s, at most 1e-6 open)"
           if decided else f"left {c['open_fraction']:.3e} of S open after {c['seconds']:.0f} s")
    fails = ("every serve of S is certified to be returned"
             if c["failing"] == 0 and c["open"] == 0 else f"{c['failing']} failing boxes")
    verdicts.append(f"- Margin {m} {how}; {fails}.")
print("\n" + "\n".join(verdicts))
print(f"\nThe policy of margin {best} is `docs/dagger-margin.fmrlpol`.")
EOF
echo "wrote docs/catch-margin.md"
