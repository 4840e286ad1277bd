#!/usr/bin/env bash
# Headless Chromium and chromedriver for the console's browser tests (ace-cli/tests/console.rs),
# from Debian's packages (`chromium`, `chromium-driver`), installed only when missing.
#
# Usage: tools/setup-chromium.sh   (idempotent; quiet when both are there)
set -euo pipefail

if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then
        SUDO="sudo"
    else
        echo "setup-chromium: chromium/chromedriver are missing and installing them needs root: apt-get install chromium chromium-driver" >&2
        exit 1
    fi
fi
echo "setup-chromium: installing chromium and chromium-driver (apt)" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null \
    || { $SUDO apt-get update >/dev/null && $SUDO apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null; }
command -v chromedriver >/dev/null
