#!/usr/bin/env bash
# Make ONNX Runtime's shared library available for the `onnx` backends (crate ort 2.0.0-rc.15,
# feature load-dynamic: the library is opened at run time, never linked).
#
# We take libonnxruntime.so.1.31.1 from the official PyPI wheel into a per-user cache outside
# the clone keyed by version, add an unversioned `libonnxruntime.so` symlink (the wheel has
# none), and link that cache dir to <repo>/.onnxruntime/lib (gitignored); see
# tools/lib/wheel-library.sh. .cargo/config.toml points ORT_DYLIB_PATH at
# .onnxruntime/lib/libonnxruntime.so, so `cargo test` and `cargo run` find it.
#
# Usage: tools/setup-onnxruntime.sh       (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
#        PYTHON      python interpreter with pip (default: python3)
# Prints the library dir (absolute) on stdout as the last line.
set -euo pipefail

ORT_VERSION="1.31.1"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/wheel-library.sh
source "$REPO_ROOT/tools/lib/wheel-library.sh"
wheel_library setup-onnxruntime onnxruntime "$ORT_VERSION" \
    "onnxruntime/capi/libonnxruntime.so.$ORT_VERSION" libonnxruntime.so \
    "$REPO_ROOT/.onnxruntime/lib" onnxruntime/LICENSE onnxruntime/ThirdPartyNotices.txt
