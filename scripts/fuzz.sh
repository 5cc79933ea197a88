#!/usr/bin/env bash
# The cargo-fuzz targets in fuzz/ (every decoder of untrusted input: CDR messages, policy and
# dataset files, MCAP bags), each started from the real inputs of fuzz_seeds.
#   scripts/fuzz.sh            1,000,000 executions per target (the documented full run)
#   scripts/fuzz.sh --quick    10 s per target, unoptimised (the README's test command runs
#                              this: a smoke run, where building dominates)
#   scripts/fuzz.sh --runs N   N executions per target
# Installs the pinned cargo-fuzz if it is missing. Builds on stable Rust without a sanitizer
# (-s none; libFuzzer with coverage), with debug assertions (integer overflow panics),
# optimised except for --quick.
# A crash leaves its input in fuzz/artifacts/<target>/ and fails the run: fix it, then move the
# input to fuzz/regressions/<target>/, where `cargo test` replays it.
set -euo pipefail
cd "$(dirname "$0")/.."
CARGO_FUZZ_VERSION=0.13.1
runs=1000000
seconds=0
profile=(-O)
profile_dir=release
case "${1:-}" in
  "") ;;
  --quick) runs=0; seconds=10; profile=(--dev); profile_dir=debug ;;
  --runs)
    [[ "${2:-}" =~ ^[0-9]+$ && "$2" -gt 0 ]] || { echo "fuzz.sh: --runs needs a positive count" >&2; exit 2; }
    runs=$2 ;;
  *) echo "fuzz.sh: unknown argument '$1' (use --quick or --runs N)" >&2; exit 2 ;;
esac
if [[ "$(cargo fuzz --version 2>/dev/null)" != "cargo-fuzz $CARGO_FUZZ_VERSION" ]]; then
  echo "== installing cargo-fuzz $CARGO_FUZZ_VERSION"
  cargo install cargo-fuzz --version "$CARGO_FUZZ_VERSION" --locked --quiet
fi
echo "== seed inputs (fuzz_seeds)"
cargo build --locked --quiet -p fmrl-e2e --bin fuzz_seeds
target/debug/fuzz_seeds fuzz/corpus >/dev/null
echo "== building the fuzz targets"
(cd fuzz && cargo fuzz build -s none "${profile[@]}" -a)
bin_dir=fuzz/target/x86_64-unknown-linux-gnu/$profile_dir
status=0
for target in cdr_messages policy_file dataset_file mcap_file; do
  mkdir -p "fuzz/artifacts/$target"
  limit=(-runs="$runs")
  (( seconds > 0 )) && limit=(-max_total_time="$seconds")
  log="fuzz/artifacts/$target/last-run.log"
  if "$bin_dir/$target" "${limit[@]}" -artifact_prefix="fuzz/artifacts/$target/" \
      "fuzz/corpus/$target" >"$log" 2>&1; then
    echo "$target: $(grep -E '^Done [0-9]+ runs' "$log" || tail -1 "$log"), 0 crashes"
  else
    echo "$target: CRASHED; input and log in fuzz/artifacts/$target/" >&2
    grep -E "panicked|ERROR|allocation" "$log" | head -5 >&2 || true
    status=1
  fi
done
exit $status
