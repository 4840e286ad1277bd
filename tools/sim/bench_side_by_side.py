#!/usr/bin/env python3
"""ace's MuJoCo world beside MuJoCo's official Python bindings, on the same MJCF, in one run.

    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==3.17.0 numpy
    cargo build --release -p ace-backends --features mujoco --example mujoco_bench
    MUJOCO_GL=egl /tmp/mjvenv/bin/python tools/sim/bench_side_by_side.py \
        --bin target/release/examples/mujoco_bench --rounds 5 [--cubes 12] [--json]

ace exports the episode's MJCF (the scene with its cubes laid out for the seed, and their
textures); the Python side loads that file, starts from the pose ace starts from (rest pose,
gripper open, 100 settling steps) and times:

- physics: one control period = set the servo targets, then control_period / timestep
  `mj_step`s (ace: one `Arm::send`, which also clamps, checks and journals nothing);
- rendering, at each size: `Renderer.update_scene` + `render` per image. Python's renderer
  gives one image per render, so "rgb+depth" there is two renders and "rgb+depth+segmentation"
  three; ace reads RGB and depth from one render and segmentation (with depth, for a camera
  that renders segmentation) from a second, and "depth+segmentation" (the oracle stack's
  execution frame, no colour) is one render for ace and two for Python.

Rounds alternate which side goes first so machine load hits both; each row reports the
median over rounds of each side's median, and the ratio ace / Python (< 1: ace is faster).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import render_bench  # noqa: E402  (its render(): one image of a mode, as timed there)

SIZES = ((320, 240), (640, 480))
ROWS = ("rgb", "rgb+depth", "rgb+segmentation", "rgb+depth+segmentation", "depth+segmentation")


def python_side(state, frames, sends):
    m = mujoco.MjModel.from_xml_path(state["mjcf"])
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(n).id] for n in state["joints"]]
    act = [m.actuator(n).id for n in state["joints"]]
    grip_q = m.jnt_qposadr[m.joint("gripper").id]
    grip_a = m.actuator("gripper").id
    for a, q, v in zip(qadr, act, state["rest_pose"]):
        d.qpos[a] = v
        d.ctrl[q] = v
    d.qpos[grip_q] = state["gripper_ctrl"]
    d.ctrl[grip_a] = state["gripper_ctrl"]
    mujoco.mj_forward(m, d)
    for _ in range(state["settle_steps"]):
        mujoco.mj_step(m, d)
    substeps = max(1, round(state["control_period_ms"] / 1000.0 / m.opt.timestep))
    times = []
    for i in range(sends + 10):
        t = time.perf_counter()
        for q, v in zip(act, state["rest_pose"]):
            d.ctrl[q] = v
        d.ctrl[grip_a] = state["gripper_ctrl"]
        for _ in range(substeps):
            mujoco.mj_step(m, d)
        if i >= 10:
            times.append((time.perf_counter() - t) * 1e3)
    out = {"send_ms": statistics.median(times)}
    for w, h in SIZES:
        r = mujoco.Renderer(m, h, w)

        def one(mode):
            return render_bench.render(r, d, mode)

        for row in ROWS:
            modes = row.split("+")
            for mode in modes:
                one(mode)  # warm-up
            times = []
            for _ in range(frames):
                t = time.perf_counter()
                for mode in modes:
                    one(mode)
                times.append((time.perf_counter() - t) * 1e3)
            out[f"{w}x{h} {row}"] = statistics.median(times)
        r.close()
    return out


def ace_side(binary, args):
    out = {}
    for w, h in SIZES:
        cmd = [binary, "run", "--cubes", str(args.cubes), "--seed", str(args.seed),
               "--width", str(w), "--height", str(h), "--frames", str(args.frames),
               "--sends", str(args.sends if (w, h) == SIZES[0] else 10)]
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        if (w, h) == SIZES[0]:
            out["send_ms"] = res["send_ms"]
        for row in ROWS:
            out[f"{w}x{h} {row}"] = res[f"{row}_ms"]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="target/release/examples/mujoco_bench")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sends", type=int, default=300)
    ap.add_argument("--cubes", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="ace-mjcf-") as tmp:
        state = json.loads(subprocess.run(
            [args.bin, "export", tmp, "--cubes", str(args.cubes), "--seed", str(args.seed)],
            check=True, capture_output=True, text=True).stdout)
        rounds = {"python": [], "ace": []}
        for i in range(args.rounds):
            order = ("python", "ace") if i % 2 == 0 else ("ace", "python")
            for side in order:
                r = (python_side(state, args.frames, args.sends) if side == "python"
                     else ace_side(args.bin, args))
                rounds[side].append(r)
            print(f"round {i + 1}/{args.rounds} done", file=sys.stderr)
    keys = list(rounds["python"][0].keys())
    table = []
    for k in keys:
        py = statistics.median(r[k] for r in rounds["python"])
        ace = statistics.median(r[k] for r in rounds["ace"])
        row = {"row": k, "python_ms": round(py, 3), "ace_ms": round(ace, 3),
               "ratio": round(ace / py, 3)}
        if k == "send_ms":
            period = state["control_period_ms"]
            row["python_x_real_time"] = round(period / py, 1)
            row["ace_x_real_time"] = round(period / ace, 1)
        table.append(row)
    if args.json:
        print(json.dumps({"mujoco": mujoco.__version__, "cubes": args.cubes,
                          "rounds": args.rounds, "rows": table}))
        return
    print(f"MuJoCo {mujoco.__version__}, {args.cubes} cubes, {args.rounds} rounds "
          f"(medians of per-round medians)")
    print("| row | ace | Python | ratio |")
    print("|---|---:|---:|---:|")
    for r in table:
        name = "one control period (physics)" if r["row"] == "send_ms" else r["row"]
        extra = (f" ({r['ace_x_real_time']}× / {r['python_x_real_time']}× real time)"
                 if "ace_x_real_time" in r else "")
        print(f"| {name}{extra} | {r['ace_ms']:.2f} ms | {r['python_ms']:.2f} ms | "
              f"{r['ratio']:.2f}× |")


if __name__ == "__main__":
    main()
