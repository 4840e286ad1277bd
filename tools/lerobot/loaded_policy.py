"""A LeRobot Diffusion Policy checkpoint loaded as ACE runs it, for the checks in this folder.

`open_loop_error.py` and `mask_sensitivity.py` import it (they run as scripts, so this folder is
on their path).
"""

import contextlib
import io
import sys

import numpy as np
import torch
from PIL import Image

from lerobot.policies import make_pre_post_processors
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy


def load(checkpoint, scheduler="DDIM", steps=10):
    """The policy in eval mode with the sampler `[policy] scheduler` / `inference_steps` choose
    in ACE, and LeRobot's pre- and postprocessor for it: `(policy, pre, post)`."""
    # LeRobot prints while it loads; the scripts' stdout carries only their JSON lines.
    with contextlib.redirect_stdout(sys.stderr):
        policy = DiffusionPolicy.from_pretrained(checkpoint)
    policy.eval()
    # LeRobot builds its scheduler once, from the config, so swap it on the loaded model.
    from diffusers import DDIMScheduler, DDPMScheduler

    kind = DDIMScheduler if scheduler == "DDIM" else DDPMScheduler
    policy.diffusion.noise_scheduler = kind.from_config(policy.diffusion.noise_scheduler.config)
    policy.diffusion.num_inference_steps = steps
    pre, post = make_pre_post_processors(policy.config, pretrained_path=checkpoint)
    return policy, pre, post


def image(cell):
    """A dataset's stored image cell (PNG bytes) as the policy's input: 1×3×H×W in [0, 1]."""
    rgb = np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB")).copy()
    return torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0
