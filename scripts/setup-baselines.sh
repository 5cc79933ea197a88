#!/usr/bin/env bash
# Creates .venv-baselines for `fmrl experiment baselines`: the pinned learning libraries of
# python/baselines-requirements.txt (PyTorch and stable-baselines3; large, so never part of the
# test command) and fmrl's Python package built into it. Idempotent: reinstalls the
# requirements only when they change. FMRL_WHEELS=DIR installs from downloaded wheels too.
set -euo pipefail
cd "$(dirname "$0")/.."
req=python/baselines-requirements.txt
venv=.venv-baselines
stamp=$venv/.requirements
if ! { [ -x "$venv/bin/python" ] && cmp -s "$req" "$stamp"; }; then
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    ${FMRL_WHEELS:+--find-links "$FMRL_WHEELS"} -r "$req"
  cp "$req" "$stamp"
fi
VIRTUAL_ENV="$PWD/$venv" PATH="$PWD/$venv/bin:$PATH" \
  "$venv/bin/maturin" develop --quiet --locked --manifest-path python/Cargo.toml
