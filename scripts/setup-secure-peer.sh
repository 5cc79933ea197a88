#!/usr/bin/env bash
# Builds the independent secured peer of the interop tests: tests/peers/fastdds_secure_peer.cpp
# against Debian's Fast DDS (libfastrtps-dev, built with the DDS Security plugins) and g++, both
# pinned and installed by scripts/setup-debian.sh, into target/peers/. Rebuilds only when the
# source is newer than the binary.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-debian.sh libfastrtps-dev=2.9.1+ds-1+deb12u2 g++=4:12.2.0-3
source=tests/peers/fastdds_secure_peer.cpp
out=target/peers/fastdds_secure_peer
mkdir -p target/peers
if [ ! -x "$out" ] || [ "$source" -nt "$out" ]; then
  g++ -O1 -std=c++17 -Wall -Werror -o "$out" "$source" -lfastrtps -lfastcdr
fi
# Its usage exits 2: check what it prints, not its status.
{ "$out" --help 2>&1 || true; } | grep -q "usage: fastdds_secure_peer" \
  || { echo "setup-secure-peer: $out does not run" >&2; exit 1; }
