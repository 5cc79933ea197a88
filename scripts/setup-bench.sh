#!/usr/bin/env bash
# Installs the benchmark's reference peer, Cyclone DDS's ddsperf (Debian cyclonedds-tools,
# pinned, by scripts/setup-debian.sh). Needs root (apt-get), as on CI and the development
# machines.
set -euo pipefail
"$(dirname "$0")/setup-debian.sh" cyclonedds-tools=0.10.2-2
# `ddsperf help` prints its usage and exits 3: check what it prints, not its status.
{ ddsperf help 2>&1 || true; } | grep -q "ddsperf \[OPTIONS\] MODE" \
  || { echo "setup-bench: ddsperf did not install" >&2; exit 1; }
