"""Writes a small LeRobot v3.0 dataset whose camera is stored as video (LeRobot's default,
`use_videos=True`), with LeRobot itself, for ace's reader test: frame `i` of episode `e` is a
solid colour `colour(e, i)`, so a decoder's output can be checked despite lossy coding.

Usage: python make_video_dataset.py OUT_DIR   (OUT_DIR must not exist)
Prints one JSON line: {"fps": …, "episodes": [lengths], "key": …, "size": [w, h]}.
"""

import json
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

KEY = "observation.images.front"
W, H, FPS = 64, 48, 30
LENGTHS = [12, 20]


def colour(e: int, i: int) -> tuple[int, int, int]:
    return (20 + 9 * i, 200 - 7 * i, 60 + 80 * e)


def main() -> None:
    out = sys.argv[1]
    features = {
        KEY: {"dtype": "video", "shape": (H, W, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
    }
    ds = LeRobotDataset.create(
        repo_id="ace/video-test", fps=FPS, features=features, root=out, use_videos=True
    )
    for e, n in enumerate(LENGTHS):
        for i in range(n):
            img = np.empty((H, W, 3), dtype=np.uint8)
            img[:, :] = colour(e, i)
            ds.add_frame(
                {KEY: img, "observation.state": np.array([e, i], dtype=np.float32), "task": "t"}
            )
        ds.save_episode()
    ds.finalize()
    print(json.dumps({"fps": FPS, "episodes": LENGTHS, "key": KEY, "size": [W, H]}))


if __name__ == "__main__":
    main()
