#!/usr/bin/env bash
# Make MuJoCo's shared library available for the Rust crate mujoco-rs 7 (mj 3.17.0).
#
# mujoco-rs needs MUJOCO_DYNAMIC_LINK_DIR = an absolute dir holding a file named exactly
# `libmujoco.so`. We take libmujoco.so.3.17.0 from the official PyPI wheel (a wheel is a zip,
# so no venv is needed), keep it in a per-user cache outside the clone keyed by version, and
# link that cache dir to <repo>/.mujoco/lib (gitignored).
#
# Usage: tools/setup-mujoco.sh            (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
#        PYTHON      python interpreter with pip (default: python3)
# Prints the library dir (absolute) on stdout as the last line.
set -euo pipefail

MJ_VERSION="3.17.0"
PYTHON="${PYTHON:-python3}"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CACHE_ROOT="${ACE_CACHE:-$HOME/.cache/ace}"
CACHE_DIR="$CACHE_ROOT/mujoco-$MJ_VERSION"
LIB_FILE="libmujoco.so.$MJ_VERSION"
LINK_DIR="$REPO_ROOT/.mujoco/lib"

die() { echo "setup-mujoco: error: $*" >&2; exit 1; }
log() { echo "setup-mujoco: $*" >&2; }

mkdir -p "$CACHE_DIR"

if [[ ! -s "$CACHE_DIR/$LIB_FILE" ]]; then
    "$PYTHON" -m pip --version >/dev/null 2>&1 || die "'$PYTHON -m pip' is not available"
    WHEEL_DIR="$CACHE_DIR/wheel"
    mkdir -p "$WHEEL_DIR"
    shopt -s nullglob
    wheels=("$WHEEL_DIR"/mujoco-"$MJ_VERSION"-*.whl)
    if (( ${#wheels[@]} == 0 )); then
        log "downloading the mujoco==$MJ_VERSION wheel with pip ..."
        pip_log="$(mktemp)"
        if ! "$PYTHON" -m pip download --quiet --disable-pip-version-check --no-deps \
                --only-binary=:all: "mujoco==$MJ_VERSION" -d "$WHEEL_DIR" >"$pip_log" 2>&1; then
            cat "$pip_log" >&2
            rm -f "$pip_log"
            die "pip could not download mujoco==$MJ_VERSION (needs access to the Python package index; see output above)"
        fi
        rm -f "$pip_log"
        wheels=("$WHEEL_DIR"/mujoco-"$MJ_VERSION"-*.whl)
        (( ${#wheels[@]} > 0 )) || die "pip succeeded but no mujoco-$MJ_VERSION-*.whl in $WHEEL_DIR"
    fi
    # A wheel is a zip; Python's zipfile avoids needing the unzip tool on a fresh machine.
    "$PYTHON" - "${wheels[0]}" "$CACHE_DIR" "$LIB_FILE" "$MJ_VERSION" <<'PY' || die "could not extract mujoco/$LIB_FILE from ${wheels[0]}"
import os, sys, zipfile
wheel, cache, lib, version = sys.argv[1:]
with zipfile.ZipFile(wheel) as z:
    tmp = os.path.join(cache, lib + ".partial")
    with z.open("mujoco/" + lib) as src, open(tmp, "wb") as dst:
        dst.write(src.read())
    os.replace(tmp, os.path.join(cache, lib))  # atomic: a half-written library is never seen
    # The licences travel with the binary.
    lic = os.path.join(cache, "licenses")
    os.makedirs(lic, exist_ok=True)
    for name in z.namelist():
        if name.startswith(f"mujoco-{version}.dist-info/licenses/") and not name.endswith("/"):
            with z.open(name) as src, open(os.path.join(lic, os.path.basename(name)), "wb") as dst:
                dst.write(src.read())
PY
    log "extracted $LIB_FILE into $CACHE_DIR"
fi

# link-time name required by mujoco-rs
if [[ "$(readlink "$CACHE_DIR/libmujoco.so" 2>/dev/null || true)" != "$LIB_FILE" ]]; then
    ln -sfn "$LIB_FILE" "$CACHE_DIR/libmujoco.so"
fi

# <repo>/.mujoco/lib -> cache dir
mkdir -p "$REPO_ROOT/.mujoco"
if [[ -L "$LINK_DIR" ]]; then
    [[ "$(readlink "$LINK_DIR")" == "$CACHE_DIR" ]] || ln -sfn "$CACHE_DIR" "$LINK_DIR"
elif [[ -e "$LINK_DIR" ]]; then
    die "$LINK_DIR exists and is not a symlink; remove it and rerun"
else
    ln -s "$CACHE_DIR" "$LINK_DIR"
fi

[[ -s "$LINK_DIR/libmujoco.so" ]] || die "$LINK_DIR/libmujoco.so is missing after setup"
echo "$LINK_DIR"
