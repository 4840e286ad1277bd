"""ACE's candle Diffusion Policy against LeRobot's torch `select_action`, side by side.

Both run the same checkpoint directory (e.g. one written by make_diffusion_fixtures.py
--keep-model), on the same synthetic observation (mid-grey images, zero state), with an empty
action queue so every call is a full inference, the same sampler and step count, and the same
number of threads. Rounds alternate between the two so machine load hits both alike.

torch: `select_action` after `reset()` (LeRobot encodes all n_obs_steps queued images on every
inference, so this is also its steady-state cost). ace: the same call ("first"), which encodes
the repeated first observation once, and an inference on n_obs_steps observations none of which
was encoded before ("fresh"): the same work as torch's, the like-for-like ratio.

    ~/.cache/ace/lerobot-venv/bin/python tools/lerobot/bench_diffusion.py DIR \
        --ace target/release/ace --scheduler DDIM --steps 10 --threads 2 --rounds 3 --iters 5

With --onnx (DIR/onnx made by export_diffusion_onnx.py; ace built with the `candle` and `onnx`
features) two more rows join the same rounds: ace with `--engine onnx` (ONNX Runtime from Rust)
and Python onnxruntime running the same graphs the same way (encode n_obs_steps observations,
then the sampler's UNet calls, diffusers' scheduler between them): the like-for-like work in
each, so a lab can pick a backend.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import torch
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.policies.factory import make_pre_post_processors


def load(dir_, scheduler, steps):
    policy = DiffusionPolicy.from_pretrained(dir_)
    policy.eval()
    cfg = policy.config
    cls = DDIMScheduler if scheduler == "DDIM" else DDPMScheduler
    policy.diffusion.noise_scheduler = cls(
        num_train_timesteps=cfg.num_train_timesteps, beta_start=cfg.beta_start,
        beta_end=cfg.beta_end, beta_schedule=cfg.beta_schedule, clip_sample=cfg.clip_sample,
        clip_sample_range=cfg.clip_sample_range, prediction_type=cfg.prediction_type)
    policy.diffusion.num_inference_steps = steps
    pre, post = make_pre_post_processors(cfg, pretrained_path=dir_)
    return policy, pre, post


def torch_round(policy, pre, post, iters, warmup):
    cfg = policy.config
    obs = {k: torch.full(tuple(f.shape), 0.5) for k, f in cfg.image_features.items()}
    obs["observation.state"] = torch.zeros(cfg.robot_state_feature.shape)
    times = []
    for i in range(warmup + iters):
        policy.reset()
        t = time.perf_counter()
        with torch.no_grad():
            post(policy.select_action(pre(dict(obs))))
        if i >= warmup:
            times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2]


def ace_round(ace, dir_, scheduler, steps, iters, warmup, threads, engine="candle"):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    extra = ["--engine", "onnx", "--threads", str(threads)] if engine == "onnx" else []
    out = subprocess.run([ace, "policy", "bench", dir_, "--scheduler", scheduler.lower(),
                          "--steps", str(steps), "--iters", str(iters), "--warmup", str(warmup),
                          "--json", "-", *extra], env=env, check=True, capture_output=True,
                         text=True)
    return json.loads(out.stdout)


class OrtPolicy:
    """The exported graphs in Python onnxruntime, run as LeRobot runs the networks."""

    def __init__(self, dir_, policy, threads):
        import onnxruntime as ort
        with open(os.path.join(dir_, "onnx", "export.json")) as f:
            manifest = json.load(f)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1

        def session(name):
            return ort.InferenceSession(os.path.join(dir_, "onnx", name), opts,
                                        providers=["CPUExecutionProvider"])
        self.encoders = [session(n) for n in manifest["encoders"]]
        self.unet = session(manifest["unet"])
        self.cfg = policy.config
        self.scheduler = policy.diffusion.noise_scheduler
        self.steps = policy.diffusion.num_inference_steps

    def infer(self, images, state, noise):
        """images: per camera (n_obs, 3, H, W) normalised; state (n_obs, S)."""
        import numpy as np
        feats = [self.encoders[min(i, len(self.encoders) - 1)].run(None, {"images": x})[0]
                 for i, x in enumerate(images)]
        cond = np.concatenate([state, *feats], axis=1).reshape(1, -1).astype(np.float32)
        self.scheduler.set_timesteps(self.steps)
        sample = torch.from_numpy(noise)
        for t in self.scheduler.timesteps:
            out = self.unet.run(None, {"sample": sample.numpy(),
                                       "timestep": np.array([float(t)], dtype=np.float32),
                                       "global_cond": cond})[0]
            sample = self.scheduler.step(torch.from_numpy(out), t, sample).prev_sample
        return sample


def ort_round(op, iters, warmup):
    import numpy as np
    cfg = op.cfg
    n = cfg.n_obs_steps
    images = [np.full((n, *f.shape), 0.5, dtype=np.float32) for f in cfg.image_features.values()]
    state = np.zeros((n, cfg.robot_state_feature.shape[0]), dtype=np.float32)
    noise = np.zeros((1, cfg.horizon, cfg.action_feature.shape[0]), dtype=np.float32)
    times = []
    for i in range(warmup + iters):
        t = time.perf_counter()
        op.infer(images, state, noise)
        if i >= warmup:
            times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--ace", default="target/release/ace")
    ap.add_argument("--scheduler", default="DDIM", choices=["DDIM", "DDPM"])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--onnx", action="store_true",
                    help="also ace --engine onnx and Python onnxruntime on DIR/onnx")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    policy, pre, post = load(args.dir, args.scheduler, args.steps)
    params = sum(p.numel() for p in policy.parameters())
    op = OrtPolicy(args.dir, policy, args.threads) if args.onnx else None
    rows = []
    for r in range(args.rounds):
        row = {"torch": torch_round(policy, pre, post, args.iters, args.warmup)}
        a = ace_round(args.ace, args.dir, args.scheduler, args.steps, args.iters, args.warmup,
                      args.threads)
        row["ace_fresh"], row["ace_first"] = a["fresh_inference_ms"]["p50"], \
            a["select_action_ms"]["p50"]
        line = (f"round {r}: torch {row['torch']:.1f} ms | ace fresh {row['ace_fresh']:.1f} ms "
                f"first {row['ace_first']:.1f} ms (encoder {a['encoder_ms']['p50']:.1f} ms, "
                f"unet call {a['unet_call_ms']['p50']:.2f} ms)")
        if op is not None:
            o = ace_round(args.ace, args.dir, args.scheduler, args.steps, args.iters,
                          args.warmup, args.threads, engine="onnx")
            row["ace_ort_fresh"], row["ace_ort_first"] = o["fresh_inference_ms"]["p50"], \
                o["select_action_ms"]["p50"]
            row["python_ort"] = ort_round(op, args.iters, args.warmup)
            line += (f" | ace ort fresh {row['ace_ort_fresh']:.1f} ms (encoder "
                     f"{o['encoder_ms']['p50']:.1f} ms, unet call {o['unet_call_ms']['p50']:.2f}"
                     f" ms) | python ort {row['python_ort']:.1f} ms")
        rows.append(row)
        print(line, file=sys.stderr)

    def median(v):
        v = sorted(v)
        return v[len(v) // 2]

    def ratio(a, b):
        return median(r[a] / r[b] for r in rows)

    result = {"dir": args.dir, "params": params, "scheduler": args.scheduler,
              "steps": args.steps, "threads": args.threads, "rounds": args.rounds,
              "ms": {k: median(r[k] for r in rows) for k in rows[0]},
              "ratio_fresh": ratio("ace_fresh", "torch"),
              "ratio_first": ratio("ace_first", "torch")}
    if op is not None:
        result["ratio_ace_ort_vs_torch"] = ratio("ace_ort_fresh", "torch")
        result["ratio_python_ort_vs_torch"] = ratio("python_ort", "torch")
        result["ratio_ace_ort_vs_python_ort"] = ratio("ace_ort_fresh", "python_ort")
        result["ratio_ace_candle_vs_ace_ort"] = ratio("ace_fresh", "ace_ort_fresh")
    print(json.dumps(result, indent=1))

if __name__ == "__main__":
    main()
