#!/usr/bin/env bash
# Installs Debian packages for a set-up script: as root, or through sudo; `apt-get update` only
# when the first try fails (a fresh machine's package lists are empty).
#
# Usage: tools/apt-install.sh WHO PACKAGE...   (WHO names the caller in messages)
set -euo pipefail

who="$1"
shift
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then
        SUDO="sudo"
    else
        echo "$who: $* missing and installing needs root: apt-get install $*" >&2
        exit 1
    fi
fi
echo "$who: installing $* (apt)" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get install -y --no-install-recommends "$@" >/dev/null \
    || { $SUDO apt-get update >/dev/null && $SUDO apt-get install -y --no-install-recommends "$@" >/dev/null; }
