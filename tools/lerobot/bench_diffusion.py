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


def ace_round(ace, dir_, scheduler, steps, iters, warmup, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run([ace, "policy", "bench", dir_, "--scheduler", scheduler.lower(),
                          "--steps", str(steps), "--iters", str(iters), "--warmup", str(warmup),
                          "--json", "-"], env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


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
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    policy, pre, post = load(args.dir, args.scheduler, args.steps)
    params = sum(p.numel() for p in policy.parameters())
    rows = []
    for r in range(args.rounds):
        t_torch = torch_round(policy, pre, post, args.iters, args.warmup)
        a = ace_round(args.ace, args.dir, args.scheduler, args.steps, args.iters, args.warmup,
                      args.threads)
        fresh, first = a["fresh_inference_ms"]["p50"], a["select_action_ms"]["p50"]
        rows.append((fresh, first, t_torch))
        print(f"round {r}: torch {t_torch:.1f} ms | ace fresh {fresh:.1f} ms ({fresh / t_torch:.2f}x) "
              f"first {first:.1f} ms ({first / t_torch:.2f}x) | ace encoder "
              f"{a['encoder_ms']['p50']:.1f} ms, unet call {a['unet_call_ms']['p50']:.2f} ms",
              file=sys.stderr)

    def median(v):
        v = sorted(v)
        return v[len(v) // 2]

    print(json.dumps({"dir": args.dir, "params": params, "scheduler": args.scheduler,
                      "steps": args.steps, "threads": args.threads,
                      "torch_ms": median(t for _, _, t in rows),
                      "ace_fresh_ms": median(f for f, _, _ in rows),
                      "ace_first_ms": median(f for _, f, _ in rows),
                      "ratio_fresh": median(f / t for f, _, t in rows),
                      "ratio_first": median(f / t for _, f, t in rows)}, indent=1))


if __name__ == "__main__":
    main()
