#!/usr/bin/env bash
# Make MuJoCo's shared library available for the Rust crate mujoco-rs 7 (mj 3.17.0).
#
# mujoco-rs needs MUJOCO_DYNAMIC_LINK_DIR = an absolute dir holding a file named exactly
# `libmujoco.so`. We take libmujoco.so.3.17.0 from the official PyPI wheel into a per-user
# cache outside the clone keyed by version, and link that cache dir to <repo>/.mujoco/lib
# (gitignored); see tools/lib/wheel-library.sh.
#
# Usage: tools/setup-mujoco.sh            (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
#        PYTHON      python interpreter with pip (default: python3)
# Prints the library dir (absolute) on stdout as the last line.
set -euo pipefail

MJ_VERSION="3.17.0"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/wheel-library.sh
source "$REPO_ROOT/tools/lib/wheel-library.sh"
wheel_library setup-mujoco mujoco "$MJ_VERSION" "mujoco/libmujoco.so.$MJ_VERSION" libmujoco.so \
    "$REPO_ROOT/.mujoco/lib" "mujoco-$MJ_VERSION.dist-info/licenses/"
