"""A mask-conditioned Diffusion Policy against recorded actions, open loop (teacher-forced).

    .lerobot-venv/bin/python tools/lerobot/open_loop_error.py CHECKPOINT EPISODE.parquet... \
        [--scheduler DDIM --steps 10]

For each episode file of an `ace record` dataset (`data/chunk-000/file-NNN.parquet`), every
`n_action_steps` frames: a fresh LeRobot `select_action` on that frame's recorded observation
(state and the images the checkpoint reads), its whole chunk through LeRobot's postprocessor,
compared with the actions recorded over the same frames. On an expert's demonstrations this
says whether the network learned the expert's mapping; on ACE's closed-loop episodes of the
same checkpoint, whether ACE's engine chose what LeRobot would have (sampling noise apart).
Prints one JSON line per file: mean absolute error per action dimension over all chunks.
"""

import argparse
import json

import numpy as np
import pyarrow.parquet as pq
import torch

import loaded_policy


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("episodes", nargs="+")
    ap.add_argument("--scheduler", choices=["DDIM", "DDPM"], default="DDIM")
    ap.add_argument("--steps", type=int, default=10, help="denoising steps")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    policy, pre, post = loaded_policy.load(a.checkpoint, a.scheduler, a.steps)
    images = [k for k in policy.config.input_features if k.startswith("observation.images.")]
    n_act = policy.config.n_action_steps
    torch.manual_seed(a.seed)
    for path in a.episodes:
        t = pq.read_table(path).to_pydict()
        n = len(t["action"])
        errs = []
        for i in range(0, n, n_act):
            policy.reset()
            obs = {"observation.state": torch.tensor([t["observation.state"][i]], dtype=torch.float32)}
            for k in images:
                obs[k] = loaded_policy.image(t[k][i])
            obs["task"] = [""]
            with torch.no_grad():
                first = policy.select_action(pre(obs))
                chunk = torch.stack([first, *policy._queues["action"]], 0)
                chunk = post(chunk).reshape(len(chunk), -1).numpy()
            recorded = np.asarray(t["action"][i : i + n_act])
            errs.append(np.abs(chunk[: len(recorded)] - recorded).mean(0))
        print(json.dumps({
            "episode": path,
            "chunks": len(errs),
            "mean_abs_error": [round(float(e), 2) for e in np.mean(errs, 0)],
        }), flush=True)


if __name__ == "__main__":
    main()
