#!/usr/bin/env bash
# Installs the benchmark's reference peer, Cyclone DDS's ddsperf (Debian cyclonedds-tools,
# pinned). Idempotent: does nothing when that version is installed. Needs root (apt-get), as on
# CI and the development machines.
set -euo pipefail
version=0.10.2-2
if [ "$(dpkg-query -W -f '${Version}' cyclonedds-tools 2>/dev/null || true)" = "$version" ]; then
  exit 0
fi
if [ "$(id -u)" != 0 ]; then
  echo "setup-bench: installing cyclonedds-tools=$version needs root (apt-get)" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -qq "cyclonedds-tools=$version" >/dev/null \
  || { apt-get update -qq && apt-get install -y -qq "cyclonedds-tools=$version" >/dev/null; }
# `ddsperf help` prints its usage and exits 3: check what it prints, not its status.
{ ddsperf help 2>&1 || true; } | grep -q "ddsperf \[OPTIONS\] MODE" \
  || { echo "setup-bench: ddsperf did not install" >&2; exit 1; }
