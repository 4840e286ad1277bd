#!/usr/bin/env bash
# Make ONNX Runtime's shared library available for the `onnx` backends (crate ort 2.0.0-rc.15,
# feature load-dynamic: the library is opened at run time, never linked).
#
# We take libonnxruntime.so.1.31.1 from the official PyPI wheel (a wheel is a zip, so no venv is
# needed), keep it in a per-user cache outside the clone keyed by version, add an unversioned
# `libonnxruntime.so` symlink (the wheel has none), and link that cache dir to
# <repo>/.onnxruntime/lib (gitignored). .cargo/config.toml points ORT_DYLIB_PATH at
# .onnxruntime/lib/libonnxruntime.so, so `cargo test` and `cargo run` find it.
#
# Usage: tools/setup-onnxruntime.sh       (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
#        PYTHON      python interpreter with pip (default: python3)
# Prints the library dir (absolute) on stdout as the last line.
set -euo pipefail

ORT_VERSION="1.31.1"
PYTHON="${PYTHON:-python3}"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CACHE_ROOT="${ACE_CACHE:-$HOME/.cache/ace}"
CACHE_DIR="$CACHE_ROOT/onnxruntime-$ORT_VERSION"
LIB_FILE="libonnxruntime.so.$ORT_VERSION"
LINK_DIR="$REPO_ROOT/.onnxruntime/lib"

die() { echo "setup-onnxruntime: error: $*" >&2; exit 1; }
log() { echo "setup-onnxruntime: $*" >&2; }

mkdir -p "$CACHE_DIR"

if [[ ! -s "$CACHE_DIR/$LIB_FILE" ]]; then
    "$PYTHON" -m pip --version >/dev/null 2>&1 || die "'$PYTHON -m pip' is not available"
    WHEEL_DIR="$CACHE_DIR/wheel"
    mkdir -p "$WHEEL_DIR"
    shopt -s nullglob
    wheels=("$WHEEL_DIR"/onnxruntime-"$ORT_VERSION"-*.whl)
    if (( ${#wheels[@]} == 0 )); then
        log "downloading the onnxruntime==$ORT_VERSION wheel with pip ..."
        pip_log="$(mktemp)"
        if ! "$PYTHON" -m pip download --quiet --disable-pip-version-check --no-deps \
                --only-binary=:all: "onnxruntime==$ORT_VERSION" -d "$WHEEL_DIR" >"$pip_log" 2>&1; then
            cat "$pip_log" >&2
            rm -f "$pip_log"
            die "pip could not download onnxruntime==$ORT_VERSION (needs access to the Python package index; see output above)"
        fi
        rm -f "$pip_log"
        wheels=("$WHEEL_DIR"/onnxruntime-"$ORT_VERSION"-*.whl)
        (( ${#wheels[@]} > 0 )) || die "pip succeeded but no onnxruntime-$ORT_VERSION-*.whl in $WHEEL_DIR"
    fi
    # A wheel is a zip; Python's zipfile avoids needing the unzip tool on a fresh machine.
    "$PYTHON" - "${wheels[0]}" "$CACHE_DIR" "$LIB_FILE" "$ORT_VERSION" <<'PY' || die "could not extract onnxruntime/capi/$LIB_FILE from ${wheels[0]}"
import os, shutil, sys, zipfile
wheel, cache, lib, version = sys.argv[1:]
with zipfile.ZipFile(wheel) as z:
    tmp = os.path.join(cache, lib + ".partial")
    with z.open("onnxruntime/capi/" + lib) as src, open(tmp, "wb") as dst:
        shutil.copyfileobj(src, dst)
    os.replace(tmp, os.path.join(cache, lib))  # atomic: a half-written library is never seen
    # The licences travel with the binary.
    lic = os.path.join(cache, "licenses")
    os.makedirs(lic, exist_ok=True)
    for name in ("onnxruntime/LICENSE", "onnxruntime/ThirdPartyNotices.txt"):
        if name in z.namelist():
            with z.open(name) as src, open(os.path.join(lic, os.path.basename(name)), "wb") as dst:
                shutil.copyfileobj(src, dst)
PY
    log "extracted $LIB_FILE into $CACHE_DIR"
fi

# The unversioned name ORT_DYLIB_PATH points at.
if [[ "$(readlink "$CACHE_DIR/libonnxruntime.so" 2>/dev/null || true)" != "$LIB_FILE" ]]; then
    ln -sfn "$LIB_FILE" "$CACHE_DIR/libonnxruntime.so"
fi

# <repo>/.onnxruntime/lib -> cache dir
mkdir -p "$REPO_ROOT/.onnxruntime"
if [[ -L "$LINK_DIR" ]]; then
    [[ "$(readlink "$LINK_DIR")" == "$CACHE_DIR" ]] || ln -sfn "$CACHE_DIR" "$LINK_DIR"
elif [[ -e "$LINK_DIR" ]]; then
    die "$LINK_DIR exists and is not a symlink; remove it and rerun"
else
    ln -s "$CACHE_DIR" "$LINK_DIR"
fi

[[ -s "$LINK_DIR/libonnxruntime.so" ]] || die "$LINK_DIR/libonnxruntime.so is missing after setup"
echo "$LINK_DIR"
