#!/usr/bin/env bash
# ffmpeg, Debian's package, installed only when missing: the decoder ace uses to replay LeRobot
# datasets whose cameras are stored as video (MP4, AV1 by LeRobot's default; decoded through
# the `ffmpeg` program by ace-backends' `lerobot_dataset::video`).
#
# Usage: tools/setup-ffmpeg.sh   (idempotent; quiet when it is there)
set -euo pipefail

if command -v ffmpeg >/dev/null; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then
        SUDO="sudo"
    else
        echo "setup-ffmpeg: ffmpeg is missing and installing it needs root: apt-get install ffmpeg" >&2
        exit 1
    fi
fi
echo "setup-ffmpeg: installing ffmpeg (apt)" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get install -y --no-install-recommends ffmpeg >/dev/null \
    || { $SUDO apt-get update >/dev/null && $SUDO apt-get install -y --no-install-recommends ffmpeg >/dev/null; }
command -v ffmpeg >/dev/null
