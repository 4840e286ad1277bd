#!/usr/bin/env python3
"""Reference for ace's SAM preprocessing resize (`ace_backends::onnx::sam_resize`): what
Segment Anything's `ResizeLongestSide.apply_image` does to an image (torchvision's `resize` of a
PIL image = Pillow's antialiased bilinear, rounded to uint8), on synthetic images both sides
compute from the same integer formula, at the sizes that matter: a 320x240 camera frame
upscaled to 1024x768 and a 1920x1080 frame downscaled to 1024x576.

Writes ace-backends/tests/fixtures/onnx/sam_resize.json: per size, every row's and every
column's byte sum (a mismatch says where; 27 kB instead of the 2.3 MB of the images).

    python3 -m venv /tmp/pilvenv && /tmp/pilvenv/bin/pip install numpy pillow
    /tmp/pilvenv/bin/python tools/onnx/make_resize_reference.py
    cargo test -p ace-backends --features onnx --test onnx_parity sam_resize

Pillow 13.0.0 was used (torchvision 0.29.2 calls it with BILINEAR; checked below when
torchvision is installed).
"""
import json
import os

import numpy as np
from PIL import Image

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "ace-backends", "tests", "fixtures", "onnx")


def pattern(width, height):
    """Blocks, stripes and a diagonal: sharp edges at every scale (mirrored in the Rust test)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.int64)
    out = np.zeros((height, width, 3), dtype=np.uint8)
    for c in range(3):
        v = (x // 7) * 37 + (y // 5) * 101 + c * 59 + (x * y) // 97
        v = np.where((x + 2 * y) % 23 < 3, 255 - v % 256, v)
        out[:, :, c] = (v % 256).astype(np.uint8)
    return out


def sam_size(w, h, long_side=1024):
    scale = long_side / max(w, h)
    return int(w * scale + 0.5), int(h * scale + 0.5)


def main():
    cases = []
    for w, h in [(320, 240), (1920, 1080)]:
        nw, nh = sam_size(w, h)
        img = pattern(w, h)
        out = np.asarray(Image.fromarray(img).resize((nw, nh), Image.BILINEAR))
        try:
            from torchvision.transforms.functional import resize, to_pil_image

            tv = np.asarray(resize(to_pil_image(img), [nh, nw]))
            assert (tv == out).all(), "torchvision's resize differs from Pillow's BILINEAR"
        except ImportError:
            pass
        cases.append(
            {
                "input": [w, h],
                "output": [nw, nh],
                "row_sums": out.astype(np.int64).sum(axis=(1, 2)).tolist(),
                "col_sums": out.astype(np.int64).sum(axis=(0, 2)).tolist(),
            }
        )
    with open(os.path.join(OUT, "sam_resize.json"), "w") as f:
        json.dump({"pillow": Image.__version__, "cases": cases}, f)
        f.write("\n")


if __name__ == "__main__":
    main()
