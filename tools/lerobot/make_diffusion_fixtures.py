"""Parity fixtures for ACE's candle Diffusion Policy, made with LeRobot itself.

For each variant this builds a LeRobot 0.6 DiffusionPolicy, fills every parameter with a
deterministic rule (below, mirrored by `ace_backends::diffusion::testing::fill`) instead of torch's
random init, saves it exactly as LeRobot does (`save_pretrained` of the policy and of its pre- and
post-processors), then drives `select_action` through 10 control steps with fixed observations and
fixed noise, once with DDIM-10 and once with DDPM-100, and records what came out.

Committed (small): `config.json`, the processor JSON + safetensors, `manifest.json` (every weight's
name, dtype, shape and sum, so the Rust side can regenerate `model.safetensors` and prove it got
the same numbers), and `fixture.safetensors` (observations as uint8 images and raw states, the
noise, the recorded intermediate tensors and actions). Not committed: `model.safetensors`
(~45 MB per ResNet18); the Rust tests write it from the rule.

Regenerate (needs Python 3.12; the venv is ~5 GB and is kept outside the clone):
    python3.12 -m venv ~/.cache/ace/lerobot-venv
    ~/.cache/ace/lerobot-venv/bin/pip install "lerobot==0.6.1" "diffusers>=0.38,<0.40"
    ~/.cache/ace/lerobot-venv/bin/python tools/lerobot/make_diffusion_fixtures.py \
        ace-backends/tests/fixtures/diffusion
Add --keep-model to also keep LeRobot's own model.safetensors (e.g. for `ace policy bench`), and
--variant NAME to make one variant (`real` makes a full-size checkpoint for the benchmark only).
"""

import argparse
import json
import os
import shutil
import sys

import numpy as np
import torch
from safetensors.torch import save_file

import diffusers.schedulers.scheduling_ddpm as ddpm_module
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.policies.factory import make_pre_post_processors

GOLDEN = 0x9E3779B97F4A7C15
MASK64 = (1 << 64) - 1


def fnv1a64(text: str) -> int:
    h = 0xCBF29CE484222325
    for b in text.encode():
        h = ((h ^ b) * 0x100000001B3) & MASK64
    return h


def unit_values(name: str, seed: int, n: int) -> np.ndarray:
    """n values in [-1, 1), exact in f32: splitmix64's finaliser on a per-tensor stream."""
    base = np.uint64((fnv1a64(name) ^ ((seed * GOLDEN) & MASK64)) & MASK64)
    with np.errstate(over="ignore"):
        z = base + (np.arange(1, n + 1, dtype=np.uint64) * np.uint64(GOLDEN))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    u = (z >> np.uint64(40)).astype(np.float64) / float(1 << 24)
    return 2.0 * u - 1.0


def fill_value(name: str, shape: tuple, seed: int) -> np.ndarray | None:
    """The rule; None means: keep LeRobot's value (buffers it computes itself)."""
    if name.endswith("num_batches_tracked") or name.endswith("pos_grid"):
        return None
    n = int(np.prod(shape)) if shape else 1
    v = unit_values(name, seed, n)
    if name.endswith("running_var"):
        x = 1.0 + 0.25 * (v + 1.0)
    elif name.endswith("running_mean"):
        x = 0.1 * v
    elif name.endswith("bias"):
        x = 0.1 * v
    elif len(shape) == 1:  # norm affine weight
        x = 1.0 + 0.1 * v
    else:
        fan_in = int(np.prod(shape[1:]))
        x = v * np.sqrt(3.0 / fan_in)
    return x.astype(np.float32).reshape(shape)


def uint8_values(name: str, seed: int, shape: tuple) -> np.ndarray:
    v = unit_values(name, seed, int(np.prod(shape)))
    return np.floor((v + 1.0) * 128.0).clip(0, 255).astype(np.uint8).reshape(shape)


VARIANTS = {
    # GroupNorm backbone, one mask camera with a centre crop, epsilon prediction.
    "gn1": dict(
        cams={"observation.images.mask": (3, 64, 64)}, state=6, action=6,
        cfg=dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(32, 64),
                 diffusion_step_embed_dim=32, spatial_softmax_num_keypoints=16,
                 use_group_norm=True, crop_shape=(56, 56)),
        mask_images=True),
    # BatchNorm backbone, two cameras with separate encoders, sample prediction, 3 UNet levels.
    "bn2": dict(
        cams={"observation.images.front": (3, 48, 64), "observation.images.wrist": (3, 48, 64)},
        state=6, action=6,
        cfg=dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(16, 32, 64),
                 diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8,
                 use_group_norm=False, prediction_type="sample", kernel_size=3,
                 crop_shape=None)),
    # One encoder shared by two cameras, one observation step, linear betas, no clipping,
    # scale-free FiLM.
    "shared": dict(
        cams={"observation.images.a": (3, 40, 40), "observation.images.b": (3, 40, 40)},
        state=4, action=4,
        cfg=dict(horizon=8, n_obs_steps=1, n_action_steps=4, down_dims=(16, 32),
                 diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8,
                 use_group_norm=True, use_separate_rgb_encoder_per_camera=False,
                 beta_schedule="linear", clip_sample=False, use_film_scale_modulation=False,
                 crop_shape=None)),
    # Resize (torchvision's antialiased bilinear) then a crop from crop_ratio, DDIM-trained.
    "resize": dict(
        cams={"observation.images.front": (3, 48, 64)}, state=6, action=6,
        cfg=dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(16, 32),
                 diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8,
                 use_group_norm=True, resize_shape=(40, 56), crop_ratio=0.9)),
    # Real size (pusht-like, no crop) for the benchmark; never committed.
    "real": dict(
        cams={"observation.images.mask": (3, 96, 96)}, state=6, action=6,
        cfg=dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(512, 1024, 2048),
                 diffusion_step_embed_dim=128, use_group_norm=True, crop_shape=None),
        mask_images=True),
}

SEED = 7
STEPS = 10


def make_config(spec, scheduler, steps):
    inputs = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(spec["state"],))}
    for k, shape in spec["cams"].items():
        inputs[k] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
    outputs = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(spec["action"],))}
    return DiffusionConfig(input_features=inputs, output_features=outputs,
                           pretrained_backbone_weights=None, device="cpu", push_to_hub=False,
                           noise_scheduler_type=scheduler, num_inference_steps=steps,
                           **spec["cfg"])


def stats_for(spec):
    s, a = spec["state"], spec["action"]
    stats = {
        "observation.state": {"min": torch.linspace(-120, -60, s), "max": torch.linspace(60, 150, s)},
        "action": {"min": torch.linspace(-110, -70, a), "max": torch.linspace(70, 140, a)},
    }
    for i, k in enumerate(spec["cams"]):
        stats[k] = {"mean": torch.tensor([0.3, 0.4, 0.5]).view(3, 1, 1) + 0.05 * i,
                    "std": torch.tensor([0.2, 0.25, 0.3]).view(3, 1, 1)}
    # the gripper's range is 0..100 in LeRobot's SO-101 units
    stats["observation.state"]["min"][-1] = 0.0
    stats["observation.state"]["max"][-1] = 100.0
    stats["action"]["min"][-1] = 0.0
    stats["action"]["max"][-1] = 100.0
    return stats


def observations(spec):
    """STEPS raw observations: uint8 HWC images (masks with values 0/127/255 for mask cameras)
    and states in degrees."""
    obs = {}
    for k, (c, h, w) in spec["cams"].items():
        raw = uint8_values(f"obs/{k}", SEED, (STEPS, h, w, c))
        if spec.get("mask_images"):
            levels = np.array([0, 127, 255], dtype=np.uint8)
            plane = levels[raw[..., 0] % 3]
            raw = np.repeat(plane[..., None], c, axis=-1)
        obs[k] = raw
    obs["observation.state"] = (unit_values("obs/state", SEED, STEPS * spec["state"]) * 80.0
                                ).astype(np.float32).reshape(STEPS, spec["state"])
    return obs


def run_steps(spec, policy, pre, post, obs, scheduler, init_noise, step_noise, record):
    policy.reset()
    actions, normalized = [], []
    inference = 0
    draws = iter(())
    used = [0]
    original = ddpm_module.randn_tensor

    def fake_randn(shape, **kw):
        used[0] += 1
        return next(draws).reshape(shape).clone()

    ddpm_module.randn_tensor = fake_randn
    hooks = []
    try:
        for t in range(STEPS):
            batch = {k: torch.from_numpy(obs[k][t]).permute(2, 0, 1).float() / 255.0
                     for k in spec["cams"]}
            batch["observation.state"] = torch.from_numpy(obs["observation.state"][t])
            batch = pre(batch)
            noise = None
            if len(policy._queues["action"]) == 0:
                noise = init_noise[inference].clone()
                if step_noise is not None:
                    draws = iter(step_noise[inference])
                if record is not None and inference == 0:
                    hooks = attach_recorders(policy, record)
                inference += 1
            with torch.no_grad():
                a = policy.select_action(batch, noise=noise)
            for h in hooks:
                h.remove()
            hooks = []
            normalized.append(a.squeeze(0).clone())
            actions.append(post(a).squeeze(0))
    finally:
        ddpm_module.randn_tensor = original
    # every DDPM step with t > 0 drew its variance noise from the recorded stream
    assert used[0] == (99 * inference if step_noise is not None else 0), used[0]
    return torch.stack(actions), torch.stack(normalized)


def attach_recorders(policy, record):
    """Forward hooks that keep the first output of a few modules (the first inference only)."""
    model = policy.diffusion
    hooks = []

    def keep(name):
        def hook(_m, args, out):
            if name not in record:
                record[name] = out.detach().clone()
        return hook

    enc = model.rgb_encoder[0] if isinstance(model.rgb_encoder, torch.nn.ModuleList) else model.rgb_encoder
    hooks.append(enc.backbone.register_forward_hook(keep("enc_backbone_out")))
    hooks.append(enc.pool.register_forward_hook(keep("enc_spatial_softmax_out")))
    hooks.append(enc.register_forward_hook(keep("enc_out")))

    def unet_hook(_m, args, kwargs, out):
        if "unet_first_out" not in record:
            record["unet_first_in"] = args[0].detach().clone()
            record["global_cond"] = kwargs["global_cond"].detach().clone()
            record["unet_first_out"] = out.detach().clone()

    hooks.append(model.unet.register_forward_hook(unet_hook, with_kwargs=True))
    return hooks


def make_variant(name, out_dir, keep_model):
    spec = VARIANTS[name]
    torch.manual_seed(0)
    d = os.path.join(out_dir, name)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)

    base_cfg = make_config(spec, "DDPM", None)
    policy = DiffusionPolicy(base_cfg)
    policy.eval()
    manifest = []
    with torch.no_grad():
        for key, t in policy.state_dict().items():
            full = "diffusion." + key if not key.startswith("diffusion.") else key
            v = fill_value(full, tuple(t.shape), SEED)
            if v is not None:
                t.copy_(torch.from_numpy(v))
            manifest.append({"name": full, "dtype": str(t.dtype).removeprefix("torch."),
                             "shape": list(t.shape), "sum": float(t.double().sum())})
    pre, post = make_pre_post_processors(base_cfg, dataset_stats=stats_for(spec))
    policy.save_pretrained(d)
    pre.save_pretrained(d)
    post.save_pretrained(d)
    with open(os.path.join(d, "manifest.json"), "w") as f:
        json.dump({"seed": SEED, "rule": "tools/lerobot/make_diffusion_fixtures.py:fill_value",
                   "tensors": manifest}, f, indent=0)
    if name == "real":
        return

    obs = observations(spec)
    horizon, a_dim = spec["cfg"]["horizon"], spec["action"]
    n_inf = -(-STEPS // spec["cfg"]["n_action_steps"])
    g = torch.Generator().manual_seed(1234)
    init_noise = torch.randn((n_inf, 1, horizon, a_dim), generator=g)
    step_noise = torch.randn((n_inf, 99, 1, horizon, a_dim), generator=g)
    state = policy.state_dict()
    tensors = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs.items()}
    tensors["init_noise"] = init_noise
    tensors["ddpm_step_noise"] = step_noise
    for sched, steps in (("DDIM", 10), ("DDPM", 100)):
        p = DiffusionPolicy(make_config(spec, sched, steps))
        p.load_state_dict(state)
        p.eval()
        record = {}
        acts, normalized = run_steps(spec, p, pre, post, obs, sched, init_noise,
                                     step_noise if sched == "DDPM" else None, record)
        tag = sched.lower() + str(steps)
        tensors[f"{tag}_actions"] = acts
        tensors[f"{tag}_actions_normalized"] = normalized
        for k, v in record.items():
            tensors[f"{tag}_{k}"] = v
        print(f"{name} {tag}: first action {acts[0].tolist()}", file=sys.stderr)
    save_file({k: v.contiguous() for k, v in tensors.items()}, os.path.join(d, "fixture.safetensors"))
    if not keep_model:
        os.remove(os.path.join(d, "model.safetensors"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir")
    ap.add_argument("--variant", action="append")
    ap.add_argument("--keep-model", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for name in args.variant or ["gn1", "bn2", "shared", "resize"]:
        make_variant(name, args.out_dir, args.keep_model or name == "real")


if __name__ == "__main__":
    main()
