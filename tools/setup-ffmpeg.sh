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
bash "$(dirname "$0")/apt-install.sh" setup-ffmpeg ffmpeg
command -v ffmpeg >/dev/null
