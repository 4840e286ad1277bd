"""LeRobot's training step on a LeRobot image dataset decoded once into memory.

Takes exactly `lerobot-train`'s arguments (`tools/lerobot/train_mask_policy.sh` passes them) and
runs LeRobot 0.6.1's own pieces: the config and its validation, `make_policy`,
`make_pre_post_processors` with the dataset's statistics, `make_optimizer_and_scheduler`, the
`EpisodeAwareSampler` (with `drop_n_last_frames`), gradient clipping, and `save_checkpoint` (the
same `checkpoints/NNNNNN/pretrained_model` layout, `last` link included). Only the data path
differs.

Why: for a dataset whose images are stored as images (not video), `LeRobotDataset.__getitem__`
decodes the PNGs of every column of every row it queries, and a Diffusion Policy sample queries
`horizon` rows for its actions: with horizon 16 and two cameras that is 38 PNG decodes and
tensor conversions per sample, 1.47 s a batch of 64 on this 2-core machine against 1.08 s of
model step (tools/lerobot/time_data_path.py; docs/datasets.md). Here each image the policy reads is decoded once,
kept as uint8, and a batch is a few tensor gathers with LeRobot's query and padding rule
(indices clamped into the episode, `<key>_is_pad` where they fell outside).

Writes OUT/train_log.jsonl: one line per logged step (step, loss, grad_norm, lr, seconds).
With ACE_STATE_NOISE=S (the state's units: degrees on the joints, 0-100 on the gripper) every
batch's `observation.state` gets Gaussian noise of standard deviation S before it is normalised,
and the actions stay the expert's. LeRobot has no option for it. Why: a policy that sees the exact
joint angles can predict an approach from them alone and ignore its mask (the copycat shortcut,
docs/benchmarks.md), and from a perturbed state the expert's own next targets lead back to its
path. OUT/ace_training.json records the value.
With `--policy.use_amp=true` (LeRobot's own flag) the forward pass runs under torch's autocast
in the device's default type, as `lerobot-train` does it: bfloat16 on a CPU (no loss scaling),
float16 with a gradient scaler on CUDA; the weights, gradients, optimiser and checkpoint stay
float32. Why: on a CPU with AVX-512 BF16 the convolutions run faster in it, so an hour of
training buys more steps (docs/benchmarks.md measures the step and the loss against float32).
With ACE_CHECK_FRAMES=N it first compares N samples (episode starts and ends among them, where
the padding rule matters) with `LeRobotDataset.__getitem__`, and stops on any difference.
"""

import io
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from PIL import Image

from lerobot.common.train_utils import (
    get_step_checkpoint_dir,
    save_checkpoint,
    should_save_checkpoint,
    update_last_checkpoint,
)
from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig
from lerobot.datasets import EpisodeAwareSampler
from lerobot.datasets.factory import make_dataset
from lerobot.optim.factory import make_optimizer_and_scheduler
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.random_utils import set_seed


class InMemoryFrames:
    """The frames of a LeRobot dataset that a policy reads, decoded once."""

    def __init__(self, dataset, keys):
        self.delta = {k: torch.tensor(v) for k, v in dataset.reader.delta_indices.items() if k in keys}
        self.images = [k for k in keys if dataset.meta.features[k]["dtype"] == "image"]
        files = sorted((Path(dataset.meta.root) / "data").glob("chunk-*/file-*.parquet"))
        columns = {k: [] for k in keys}
        index = []
        for f in files:
            table = pq.read_table(f, columns=[*keys, "index"])
            index.append(table.column("index").to_numpy())
            for k in keys:
                col = table.column(k).to_pylist()
                if k in self.images:
                    col = [np.asarray(Image.open(io.BytesIO(c["bytes"])).convert("RGB")) for c in col]
                    columns[k].append(torch.from_numpy(np.stack(col)).permute(0, 3, 1, 2).contiguous())
                else:
                    columns[k].append(torch.tensor(np.asarray(col, dtype=np.float32)))
        order = torch.from_numpy(np.argsort(np.concatenate(index)))
        self.columns = {k: torch.cat(v)[order] for k, v in columns.items()}
        n = len(order)
        ep_from = np.asarray(dataset.meta.episodes["dataset_from_index"])
        ep_to = np.asarray(dataset.meta.episodes["dataset_to_index"])
        self.start = torch.empty(n, dtype=torch.long)
        self.end = torch.empty(n, dtype=torch.long)
        for a, b in zip(ep_from, ep_to):
            self.start[a:b] = int(a)
            self.end[a:b] = int(b)

    def batch(self, idx):
        idx = torch.as_tensor(idx, dtype=torch.long)
        out = {}
        for k, col in self.columns.items():
            if k in self.delta:
                q = idx[:, None] + self.delta[k][None, :]
                lo, hi = self.start[idx][:, None], self.end[idx][:, None]
                out[f"{k}_is_pad"] = (q < lo) | (q >= hi)
                v = col[torch.minimum(torch.maximum(q, lo), hi - 1)]
            else:
                v = col[idx]
            out[k] = v.float() / 255.0 if k in self.images else v
        return out


def check_against_lerobot(frames, dataset, n):
    """Every key of `n` samples equals LeRobot's own item, padding flags included."""
    ends = np.asarray(dataset.meta.episodes["dataset_to_index"]) - 1
    starts = np.asarray(dataset.meta.episodes["dataset_from_index"])
    rng = np.random.default_rng(0)
    idx = np.unique(np.concatenate([starts[:2], ends[:2], ends[:2] - 3, rng.integers(0, dataset.num_frames, n)]))[:n]
    ours = frames.batch(idx)
    for j, i in enumerate(idx):
        item = dataset[int(i)]
        for k, v in ours.items():
            theirs = item[k]
            if k in frames.images and k not in frames.delta:
                theirs = theirs.squeeze(0)
            if not torch.equal(v[j], theirs.to(v.dtype).reshape(v[j].shape)):
                raise SystemExit(f"error: sample {i}, key {k}: the in-memory frames differ from LeRobotDataset's")
    logging.info("checked %d samples against LeRobotDataset: identical", len(idx))
    print(json.dumps({"checked_samples": int(len(idx)), "keys": sorted(ours)}), flush=True)


def state_noise_std():
    """ACE_STATE_NOISE as a non-negative number (0 when unset)."""
    raw = os.environ.get("ACE_STATE_NOISE", "0")
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not value >= 0.0 or value == float("inf"):
        raise SystemExit(f"error: ACE_STATE_NOISE={raw!r}: expected a standard deviation >= 0, in the state's units")
    return value


@parser.wrap()
def train(cfg: TrainPipelineConfig):
    state_noise = state_noise_std()
    cfg.validate()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if cfg.seed is not None:
        set_seed(cfg.seed)
    dataset = make_dataset(cfg)
    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta)
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg.policy, pretrained_path=None, dataset_stats=dataset.meta.stats
    )
    optimizer, lr_scheduler = make_optimizer_and_scheduler(cfg, policy)
    keys = [*policy.config.input_features, *policy.config.output_features]
    t0 = time.perf_counter()
    frames = InMemoryFrames(dataset, keys)
    logging.info(
        "decoded %d frames of %s in %.1f s", dataset.num_frames, ", ".join(keys), time.perf_counter() - t0
    )
    if int(os.environ.get("ACE_CHECK_FRAMES", "0")) > 0:
        check_against_lerobot(frames, dataset, int(os.environ["ACE_CHECK_FRAMES"]))
    sampler = EpisodeAwareSampler(
        dataset.meta.episodes["dataset_from_index"],
        dataset.meta.episodes["dataset_to_index"],
        episode_indices_to_use=dataset.episodes,
        drop_n_last_frames=getattr(cfg.policy, "drop_n_last_frames", 0),
        shuffle=True,
        seed=cfg.seed if cfg.seed is not None else 0,
        absolute_to_relative_idx=dataset.absolute_to_relative_idx,
    )

    def batches():
        # Each pass over the sampler is the next epoch's permutation (LeRobot's `cycle`);
        # the last partial batch is dropped (LeRobot's DataLoader keeps it: one
        # smaller batch per epoch).
        while True:
            order = list(sampler)
            for i in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size):
                yield order[i : i + cfg.batch_size]

    amp = bool(cfg.policy.use_amp)
    device_type = torch.device(cfg.policy.device).type
    amp_dtype = torch.get_autocast_dtype(device_type)
    scaler = torch.amp.GradScaler(device_type, enabled=amp and amp_dtype == torch.float16)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = open(out / "train_log.jsonl", "a")
    (out / "ace_training.json").write_text(
        json.dumps({"trainer": "memory", "state_noise": state_noise, "autocast": str(amp_dtype) if amp else None}) + "\n"
    )
    # Its own generator: the noise does not shift the draws of the sampler or the policy.
    noise = torch.Generator().manual_seed(cfg.seed if cfg.seed is not None else 0)
    task = dataset.meta.tasks.index[0] if len(dataset.meta.tasks) else ""
    policy.train()
    start = time.perf_counter()
    it = batches()
    for step in range(1, cfg.steps + 1):
        idx = next(it)
        batch = frames.batch(idx)
        if state_noise > 0:
            state = batch["observation.state"]
            batch["observation.state"] = state + state_noise * torch.randn(state.shape, generator=noise)
        batch["task"] = [task] * len(idx)
        batch = preprocessor(batch)
        with torch.autocast(device_type=device_type, dtype=amp_dtype, enabled=amp):
            loss, _ = policy.forward(batch)
        scaler.scale(loss).backward()
        scaler.unscale_(optimizer)
        grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer.grad_clip_norm)
        scaler.step(optimizer)
        scaler.update()
        optimizer.zero_grad()
        if lr_scheduler is not None:
            lr_scheduler.step()
        if step % cfg.log_freq == 0 or step == 1:
            row = {
                "step": step,
                "loss": round(loss.item(), 5),
                "grad_norm": round(float(grad_norm), 4),
                "lr": optimizer.param_groups[0]["lr"],
                "seconds": round(time.perf_counter() - start, 1),
                "epoch": round(step * cfg.batch_size / dataset.num_frames, 3),
            }
            log.write(json.dumps(row) + "\n")
            log.flush()
            logging.info("%s", row)
        if cfg.save_checkpoint and should_save_checkpoint(step, cfg.save_freq, cfg.steps):
            checkpoint_dir = get_step_checkpoint_dir(cfg.output_dir, cfg.steps, step)
            save_checkpoint(
                checkpoint_dir, step, cfg, policy, optimizer, lr_scheduler, preprocessor, postprocessor
            )
            update_last_checkpoint(checkpoint_dir)
            logging.info("checkpoint %s", checkpoint_dir)


if __name__ == "__main__":
    train()
