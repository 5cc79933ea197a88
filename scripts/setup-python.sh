#!/usr/bin/env bash
# Creates .venv with the pinned Python peers of the interop tests (tests/interop/requirements.txt).
# Idempotent: reinstalls only when the requirements change.
set -euo pipefail
cd "$(dirname "$0")/.."
req=tests/interop/requirements.txt
stamp=.venv/.requirements
if [ -x .venv/bin/python ] && cmp -s "$req" "$stamp"; then
  exit 0
fi
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
cp "$req" "$stamp"
