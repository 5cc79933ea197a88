#!/usr/bin/env bash
# Creates .venv with the pinned Python peers of the interop tests (tests/interop/requirements.txt)
# and builds fmrl's own Python package (python/) into it. Idempotent: reinstalls the
# requirements only when they change; the package build is cargo's, so it is quick when the
# Rust sources have not changed (it shares target/ and the dev profile with the workspace).
set -euo pipefail
cd "$(dirname "$0")/.."
req=tests/interop/requirements.txt
stamp=.venv/.requirements
if ! { [ -x .venv/bin/python ] && cmp -s "$req" "$stamp"; }; then
  python3 -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  cp "$req" "$stamp"
fi
VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" \
  .venv/bin/maturin develop --quiet --locked --manifest-path python/Cargo.toml
