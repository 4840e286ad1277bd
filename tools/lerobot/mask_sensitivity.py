"""Does a mask-conditioned policy read its mask? The copycat test.

    .lerobot-venv/bin/python tools/lerobot/mask_sensitivity.py CHECKPOINT EPISODE.parquet... \
        [--frames 0,24,48,72] [--scheduler DDIM --steps 10]

A behaviour-cloned policy that sees the arm's state can predict the expert's next actions from
the state alone once the arm is moving along a demonstration: the state says where the motion
is heading. Teacher-forced (open-loop) error then looks good while the network ignores its
image, and closed loop, from the rest pose every episode starts at, it goes wherever the
average demonstration went (the "copycat" problem of behaviour cloning).

For each frame index and each pair of episodes (A, the next one B: different layouts and
targets), with LeRobot's own `select_action` and the same sampling noise:
- `mask`: how far the 8-action chunk moves when A's state is given B's mask;
- `state`: how far it moves when A's mask is given B's state;
- `noise`: how far it moves with other sampling noise (the scale of "no difference").
Each in degrees, mean absolute over the 5 arm joints and the chunk; one JSON line per frame.
A policy that reads its mask moves by about as much as the expert's own chunks differ between
the episodes (`expert`, printed alongside). `features` says where a blind policy goes blind: how
much the image encoder's output changes between A's and B's mask, in % of its size (near 0: the
encoder gives every mask the same features, and no amount of training the rest can help).
"""

import argparse
import json

import numpy as np
import pyarrow.parquet as pq
import torch

import loaded_policy

MASK = "observation.images.mask"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("episodes", nargs="+")
    ap.add_argument("--frames", default="0,24,48,72")
    ap.add_argument("--scheduler", choices=["DDIM", "DDPM"], default="DDIM")
    ap.add_argument("--steps", type=int, default=10)
    a = ap.parse_args()
    if len(a.episodes) < 2:
        ap.error("needs at least two episodes (their masks and states are swapped)")

    policy, pre, post = loaded_policy.load(a.checkpoint, a.scheduler, a.steps)
    if MASK not in policy.config.input_features or len(policy.config.image_features) != 1:
        raise SystemExit(f"error: {a.checkpoint}: expected a mask-only policy (its one image: {MASK})")
    n_act = policy.config.n_action_steps
    eps = [pq.read_table(p, columns=["observation.state", "action", MASK]).to_pydict() for p in a.episodes]

    def chunk(state, image, seed):
        torch.manual_seed(seed)
        policy.reset()
        obs = {"observation.state": torch.tensor([state], dtype=torch.float32), MASK: image, "task": [""]}
        with torch.no_grad():
            batch = pre(obs)
            return np.array([post(policy.select_action(batch))[0].numpy() for _ in range(n_act)])

    encoder = policy.diffusion.rgb_encoder
    if isinstance(encoder, torch.nn.ModuleList):
        encoder = encoder[0]

    def features(state, image):
        with torch.no_grad():
            return encoder(pre({"observation.state": torch.tensor([state], dtype=torch.float32), MASK: image, "task": [""]})[MASK])[0]

    def apart(x, y):
        return float(np.abs(np.asarray(x)[:, :5] - np.asarray(y)[:, :5]).mean())

    for i in (int(f) for f in a.frames.split(",")):
        rows = {"noise": [], "mask": [], "state": [], "expert": [], "features": []}
        for k, A in enumerate(eps):
            B = eps[(k + 1) % len(eps)]
            if i + n_act > min(len(A["action"]), len(B["action"])):
                continue
            # Each episode's state and mask at frame i, decoded once for all the swaps.
            sa, sb = A["observation.state"][i], B["observation.state"][i]
            ma, mb = loaded_policy.image(A[MASK][i]), loaded_policy.image(B[MASK][i])
            base = chunk(sa, ma, 0)
            rows["noise"].append(apart(chunk(sa, ma, 1), base))
            rows["mask"].append(apart(chunk(sa, mb, 0), base))
            rows["state"].append(apart(chunk(sb, ma, 0), base))
            fa, fb = features(sa, ma), features(sa, mb)
            rows["features"].append(100.0 * float((fa - fb).norm() / fa.norm()))
            rows["expert"].append(apart(A["action"][i : i + n_act], B["action"][i : i + n_act]))
        print(json.dumps({"frame": i, "pairs": len(rows["mask"]), **{k: round(float(np.mean(v)), 2) for k, v in rows.items()}}), flush=True)


if __name__ == "__main__":
    main()
