#!/usr/bin/env python3
"""Headless offscreen rendering benchmark of the number_cubes scene (MuJoCo Python wheel).

    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==3.17.0 numpy pillow
    MUJOCO_GL=egl /tmp/mjvenv/bin/python tools/sim/render_bench.py [--out /tmp] [--frames 10]

Times RGB, depth and segmentation (ms/frame = update_scene + render, mean over --frames
after one warm-up frame) from camera `front` at 320x240 and 640x480, and writes
<out>/ace_front_rgb.png and <out>/ace_front_seg.png (segmentation coloured per geom).
"""
import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCENE = os.path.join(REPO, "assets", "scenes", "number_cubes.xml")


def render(r, d, mode, camera="front"):
    """One image of `mode` ("rgb", "depth" or "seg"/"segmentation"): update_scene + render."""
    r.disable_depth_rendering()
    r.disable_segmentation_rendering()
    if mode == "depth":
        r.enable_depth_rendering()
    elif mode in ("seg", "segmentation"):
        r.enable_segmentation_rendering()
    r.update_scene(d, camera=camera)
    return r.render()


def bench(r, d, frames, mode):
    out = render(r, d, mode)  # warm-up
    t0 = time.perf_counter()
    for _ in range(frames):
        out = render(r, d, mode)
    return (time.perf_counter() - t0) / frames * 1000, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp")
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    m = mujoco.MjModel.from_xml_path(SCENE)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    print(f"MUJOCO_GL={os.environ['MUJOCO_GL']} ngeom={m.ngeom}")
    for w, h in ((320, 240), (640, 480)):
        t0 = time.perf_counter()
        r = mujoco.Renderer(m, h, w)
        init = (time.perf_counter() - t0) * 1000
        res = {}
        for mode in ("rgb", "depth", "seg"):
            res[mode] = bench(r, d, args.frames, mode)
        print(f"{w}x{h}: init {init:.0f} ms; " +
              "; ".join(f"{k} {v[0]:.1f} ms/frame" for k, v in res.items()))
        if w == 640:
            from PIL import Image
            Image.fromarray(res["rgb"][1]).save(os.path.join(args.out, "ace_front_rgb.png"))
            seg = res["seg"][1]  # (h, w, 2): object id, object type; -1 = background
            rng = np.random.default_rng(0)
            pal = rng.integers(40, 256, size=(m.ngeom + 1, 3), dtype=np.uint8)
            pal[0] = 0
            ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0] + 1, 0)
            Image.fromarray(pal[ids]).save(os.path.join(args.out, "ace_front_seg.png"))
            names = {m.geom(i).name: int((ids == i + 1).sum()) for i in range(m.ngeom)}
            print("seg pixels:", {k: v for k, v in names.items() if v and k.startswith("cube_")})
        r.close()


if __name__ == "__main__":
    main()
