"""Where a training step's time goes: LeRobot's loader, the in-memory frames, the model.

    .lerobot-venv/bin/python tools/lerobot/time_data_path.py DATASET [--batches 5] [--rounds 2] [--amp]

Builds the policy `tools/lerobot/train_mask_policy.sh` trains by default (mask-only, one
observation step, 72×96, batch 64) and times, in alternating rounds: one batch from LeRobot's
own `DataLoader` over `LeRobotDataset` (`lerobot-train`'s data path: EpisodeAwareSampler,
num_workers 0), one batch from `train_in_memory.InMemoryFrames`, and one training step of the
model (forward, backward, clip, Adam; with `--amp` the forward pass under bfloat16 autocast, as
`train_in_memory.py` runs it with `--policy.use_amp=true`). Prints one JSON object: medians in seconds.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from train_in_memory import InMemoryFrames  # noqa: E402

from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot.datasets import EpisodeAwareSampler  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.policies import make_pre_post_processors  # noqa: E402
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig  # noqa: E402
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy  # noqa: E402
from lerobot.datasets.factory import resolve_delta_timestamps  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--batches", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--amp", action="store_true")
    a = ap.parse_args()

    probe = LeRobotDataset("ace/demos", root=a.dataset)
    h, w, c = probe.meta.features["observation.images.mask"]["shape"]
    cfg = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (6,)),
            "observation.images.mask": PolicyFeature(FeatureType.VISUAL, (c, h, w)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (6,))},
        horizon=16, n_obs_steps=1, n_action_steps=8, drop_n_last_frames=8,
        pretrained_backbone_weights=None, use_group_norm=True, down_dims=(64, 128, 256),
        resize_shape=(72, 96), device="cpu",
    )
    ds = LeRobotDataset("ace/demos", root=a.dataset, delta_timestamps=resolve_delta_timestamps(cfg, probe.meta))
    policy = DiffusionPolicy(cfg)
    pre, _ = make_pre_post_processors(policy_cfg=cfg, dataset_stats=ds.meta.stats)
    opt = torch.optim.Adam(policy.parameters(), 1e-4)
    sampler = EpisodeAwareSampler(
        ds.meta.episodes["dataset_from_index"], ds.meta.episodes["dataset_to_index"],
        drop_n_last_frames=cfg.drop_n_last_frames, shuffle=True, seed=0,
    )
    loader = iter(torch.utils.data.DataLoader(ds, batch_size=a.batch_size, sampler=sampler, num_workers=0))
    t0 = time.perf_counter()
    frames = InMemoryFrames(ds, [*cfg.input_features, *cfg.output_features])
    decode_s = time.perf_counter() - t0
    order = list(sampler)
    task = ds.meta.tasks.index[0]

    def timed(f):
        t = time.perf_counter()
        out = f()
        return time.perf_counter() - t, out

    lerobot, memory, model = [], [], []
    for r in range(a.rounds):
        for i in range(a.batches):
            idx = order[(r * a.batches + i) * a.batch_size:][: a.batch_size]
            sides = [("lerobot", lambda: next(loader)), ("memory", lambda: frames.batch(idx))]
            if (r + i) % 2:
                sides.reverse()
            for name, f in sides:
                dt, batch = timed(f)
                (lerobot if name == "lerobot" else memory).append(dt)
            batch = pre({**frames.batch(idx), "task": [task] * len(idx)})

            def step():
                with torch.autocast(device_type="cpu", dtype=torch.bfloat16, enabled=a.amp):
                    loss, _ = policy.forward(batch)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
                opt.step()
                opt.zero_grad()

            model.append(timed(step)[0])
    print(json.dumps({
        "batch_size": a.batch_size,
        "autocast": "bf16" if a.amp else None,
        "batches": len(model),
        "threads": torch.get_num_threads(),
        "lerobot_loader_s": round(statistics.median(lerobot), 4),
        "in_memory_batch_s": round(statistics.median(memory), 5),
        "model_step_s": round(statistics.median(model), 4),
        "in_memory_decode_once_s": round(decode_s, 1),
        "frames": ds.num_frames,
    }))


if __name__ == "__main__":
    main()
