#!/usr/bin/env bash
# Installs Debian packages at pinned versions: setup-debian.sh NAME=VERSION... With no
# arguments, the test command's own (tmux, which the dashboard's test drives). Idempotent:
# does nothing for a package already at its version. Needs root (apt-get), as on CI and the
# development machines.
set -euo pipefail
if [ "$#" = 0 ]; then
  set -- tmux=3.3a-3
fi
missing=()
for spec in "$@"; do
  name=${spec%%=*} version=${spec#*=}
  if [ "$(dpkg-query -W -f '${Version}' "$name" 2>/dev/null || true)" != "$version" ]; then
    missing+=("$spec")
  fi
done
[ "${#missing[@]}" = 0 ] && exit 0
if [ "$(id -u)" != 0 ]; then
  echo "setup-debian: installing ${missing[*]} needs root (apt-get)" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -qq "${missing[@]}" >/dev/null \
  || { apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null; }
for spec in "${missing[@]}"; do
  name=${spec%%=*} version=${spec#*=}
  if [ "$(dpkg-query -W -f '${Version}' "$name" 2>/dev/null || true)" != "$version" ]; then
    echo "setup-debian: $name $version did not install" >&2
    exit 1
  fi
done
