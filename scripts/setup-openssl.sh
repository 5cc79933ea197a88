#!/usr/bin/env bash
# OpenSSL's headers, which the openssl crate behind DDS Security builds against (through
# pkg-config). A machine where pkg-config finds OpenSSL is left as it is; otherwise the pinned
# Debian packages are installed (scripts/setup-debian.sh, needs root).
set -euo pipefail
if pkg-config --exists openssl 2>/dev/null; then
  exit 0
fi
"$(dirname "$0")/setup-debian.sh" libssl-dev=3.0.19-1~deb12u2 pkg-config=1.8.1-1
pkg-config --exists openssl || { echo "setup-openssl: OpenSSL's headers did not install" >&2; exit 1; }
