#!/usr/bin/env bash
# The LeRobot venv: LeRobot 0.6.1 with its dataset, training and visualiser extras, for the test
# that LeRobot reads what `ace record` writes (tools/lerobot/check_dataset.py), the training
# recipe (tools/lerobot/train_mask_policy.sh), the Diffusion Policy parity fixtures and their ONNX
# export (tools/lerobot/export_diffusion_onnx.py: onnx to export, onnxruntime to check and time it).
#
# Made once in a per-user cache outside the clone (about 5 GB, most of it torch and its CUDA
# libraries: PyPI's Linux torch wheels carry them) and stamped with the pinned requirements, so
# a change of pin rebuilds it; linked to <repo>/.lerobot-venv (gitignored).
#
# Usage: tools/setup-lerobot.sh       (idempotent; quiet when already done)
# Env:   ACE_CACHE   cache root (default: $HOME/.cache/ace)
# Prints the venv's python (absolute) on stdout as the last line.
set -euo pipefail

SPEC='lerobot[dataset,training,viz]==0.6.1 diffusers>=0.38,<0.40 onnx==1.23.2 onnxruntime==1.31.1'
PY_VERSION="3.12"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CACHE="${ACE_CACHE:-$HOME/.cache/ace}"
VENV="$CACHE/lerobot-venv"
STAMP="$VENV/.ace-spec"

if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$SPEC" ]]; then
    # LeRobot 0.6 needs Python >= 3.12.
    PY=""
    for c in "python$PY_VERSION" python3.13 python3; do
        if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then
            PY="$c"
            break
        fi
    done
    if [[ -z "$PY" ]] && command -v pyenv >/dev/null; then
        v="$(pyenv versions --bare | grep -E "^3\.1[2-9]" | head -1 || true)"
        [[ -n "$v" ]] && PY="$(pyenv root)/versions/$v/bin/python"
    fi
    if [[ -z "$PY" ]]; then
        echo "setup-lerobot: LeRobot 0.6 needs Python >= 3.12 and none was found (python3.12, pyenv)" >&2
        exit 1
    fi
    echo "setup-lerobot: creating $VENV with $PY (about 5 GB, a few minutes the first time)" >&2
    mkdir -p "$CACHE"
    [[ -x "$VENV/bin/python" ]] || "$PY" -m venv "$VENV"
    # shellcheck disable=SC2086
    "$VENV/bin/pip" install --quiet --disable-pip-version-check $SPEC >&2
    "$VENV/bin/python" -c 'import lerobot.datasets.lerobot_dataset, rerun' >&2
    printf '%s' "$SPEC" > "$STAMP"
fi
ln -sfn "$VENV" "$REPO_ROOT/.lerobot-venv"
echo "$VENV/bin/python"
