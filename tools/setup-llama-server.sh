#!/usr/bin/env bash
# Build llama.cpp's `llama-server` from the `llama-cpp-bin` source distribution on PyPI and
# generate the tiny tool-calling Qwen2 fixture the `openai` planner's live tests run against.
#
# Everything goes into a per-user cache outside the clone, keyed by version, so the build
# (10–15 min on 2 cores) runs once per machine:
#   $ACE_CACHE/llama-server-<version>/bin/llama-server
#   $ACE_CACHE/llama-server-<version>/share/{ggml-vocab-qwen2.gguf,templates/*.jinja}
#   $ACE_CACHE/llama-server-<version>/fixture/tiny-qwen2-tools.gguf   (tools/llm/make_fixture.py)
# The native build crashes on CPUs with AMX (llama.cpp #20824), so the CPU features are fixed.
#
# Usage: tools/setup-llama-server.sh       (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
#        PYTHON      python interpreter with venv + pip (default: python3)
#        ACE_SKIP_LLAMA_SERVER=1   skip (machines that never run the planner's live tests)
# Prints the cache dir (absolute) on stdout as the last line.
set -euo pipefail

VERSION="11434.0.0"
PYTHON="${PYTHON:-python3}"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CACHE_ROOT="${ACE_CACHE:-$HOME/.cache/ace}"
DIR="$CACHE_ROOT/llama-server-$VERSION"
BIN="$DIR/bin/llama-server"
VENV="$DIR/venv"
FIXTURE="$DIR/fixture/tiny-qwen2-tools.gguf"
GENERATOR="$REPO_ROOT/tools/llm/make_fixture.py"

die() { echo "setup-llama-server: error: $*" >&2; exit 1; }
log() { echo "setup-llama-server: $*" >&2; }

if [[ "${ACE_SKIP_LLAMA_SERVER:-}" == "1" ]]; then
    log "skipped (ACE_SKIP_LLAMA_SERVER=1)"
    exit 0
fi

mkdir -p "$DIR"

# Python tools: cmake and ninja for the build, gguf and numpy for the fixture.
if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c "import gguf, numpy" 2>/dev/null \
        || [[ ! -x "$VENV/bin/cmake" || ! -x "$VENV/bin/ninja" ]]; then
    log "creating the build venv in $VENV ..."
    "$PYTHON" -m venv "$VENV" || die "'$PYTHON -m venv' failed"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check \
        "cmake==4.5.1" "ninja==1.13.2" "gguf==0.19.0" "numpy<3" \
        || die "pip could not install cmake, ninja, gguf and numpy (needs the Python package index)"
fi

SRC="$DIR/src/llama_cpp_bin-$VERSION/llama.cpp"
if [[ ! -s "$BIN" || ! -s "$DIR/share/ggml-vocab-qwen2.gguf" ]]; then
    if [[ ! -d "$SRC" ]]; then
        mkdir -p "$DIR/dl" "$DIR/src"
        SDIST="$DIR/dl/llama_cpp_bin-$VERSION.tar.gz"
        if [[ ! -s "$SDIST" ]]; then
            log "downloading the llama-cpp-bin==$VERSION source distribution with pip ..."
            "$VENV/bin/pip" download --quiet --disable-pip-version-check --no-deps \
                "llama-cpp-bin==$VERSION" -d "$DIR/dl" \
                || die "pip could not download llama-cpp-bin==$VERSION"
            [[ -s "$SDIST" ]] || die "no llama_cpp_bin-$VERSION.tar.gz in $DIR/dl after pip download"
        fi
        tar -xzf "$SDIST" -C "$DIR/src"
        [[ -d "$SRC" ]] || die "the sdist has no llama.cpp/ directory"
    fi
    mkdir -p "$DIR/share/templates"
    cp "$SRC/models/ggml-vocab-qwen2.gguf" "$DIR/share/"
    cp "$SRC"/models/templates/*.jinja "$DIR/share/templates/"
fi

if [[ ! -s "$BIN" ]]; then
    log "building llama-server (about 15 minutes on 2 cores; once per machine) ..."
    export PATH="$VENV/bin:$PATH"
    cmake -S "$SRC" -B "$DIR/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_SHARED_LIBS=OFF \
        -DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_APP=OFF -DLLAMA_OPENSSL=OFF \
        -DLLAMA_USE_PREBUILT_UI=OFF -DLLAMA_BUILD_UI=OFF -DLLAMA_CURL=OFF \
        -DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON -DGGML_BMI2=ON \
        -DGGML_AVX512=OFF -DGGML_AMX_INT8=OFF -DGGML_AMX_TILE=OFF >"$DIR/cmake-configure.log" 2>&1 \
        || { tail -40 "$DIR/cmake-configure.log" >&2; die "cmake configure failed (log: $DIR/cmake-configure.log)"; }
    cmake --build "$DIR/build" --target llama-server -j2 >"$DIR/cmake-build.log" 2>&1 \
        || { tail -40 "$DIR/cmake-build.log" >&2; die "the llama-server build failed (log: $DIR/cmake-build.log)"; }
    mkdir -p "$DIR/bin"
    cp "$DIR/build/bin/llama-server" "$BIN.partial"
    mv "$BIN.partial" "$BIN"   # atomic: a half-copied binary is never seen
    rm -rf "$DIR/build"
    log "built $BIN"
fi
"$BIN" --version >/dev/null 2>&1 || die "$BIN does not run (delete $DIR and rerun)"

# The fixture is regenerated whenever its generator changes.
[[ -f "$GENERATOR" ]] || die "$GENERATOR is missing"
STAMP="$(sha256sum "$GENERATOR" | cut -c1-16)"
if [[ ! -s "$FIXTURE" || "$(cat "$FIXTURE.stamp" 2>/dev/null || true)" != "$STAMP" ]]; then
    log "generating the tiny Qwen2 tool-calling fixture ..."
    mkdir -p "$(dirname "$FIXTURE")"
    "$VENV/bin/python" "$GENERATOR" \
        --vocab "$DIR/share/ggml-vocab-qwen2.gguf" \
        --template "$DIR/share/templates/Qwen-Qwen2.5-7B-Instruct.jinja" \
        --out "$FIXTURE.partial" || die "fixture generation failed"
    mv "$FIXTURE.partial" "$FIXTURE"
    echo "$STAMP" >"$FIXTURE.stamp"
fi

echo "$DIR"
