#!/usr/bin/env bash
# Headless Chromium and chromedriver for the console's browser tests (ace-cli/tests/console.rs),
# from Debian's packages (`chromium`, `chromium-driver`), installed only when missing.
#
# Usage: tools/setup-chromium.sh   (idempotent; quiet when both are there)
set -euo pipefail

if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then
    exit 0
fi
bash "$(dirname "$0")/apt-install.sh" setup-chromium chromium chromium-driver
command -v chromedriver >/dev/null
