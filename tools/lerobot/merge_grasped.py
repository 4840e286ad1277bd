"""Merge `ace record` datasets into one, keeping the episodes whose object was grasped.

    .lerobot-venv/bin/python tools/lerobot/merge_grasped.py OUT DATASET...

Why: `ace record --action-noise` (DART) keeps failed attempts with `--keep-failed`, because a
cube placed 2 cm off by the perturbation still carries the expert's correct labels; but an
attempt whose grasp the perturbation spoiled goes on carrying nothing, which no policy should
learn. Each dataset's `meta/ace_episodes.jsonl` says which episodes grasped; the others are
dropped with LeRobot's own `delete_episodes`, and the rest merged with its `merge_datasets`
(statistics recomputed over the union), so the result is a dataset LeRobot made.
Prints one JSON line: episodes and frames kept per source and in all.
"""

import json
import shutil
import sys
import tempfile
from pathlib import Path

from lerobot.datasets import LeRobotDataset
from lerobot.datasets.dataset_tools import delete_episodes, merge_datasets


def not_grasped(root: Path) -> list[int]:
    labels = root / "meta" / "ace_episodes.jsonl"
    if not labels.is_file():
        sys.exit(f"error: {labels}: missing (not a dataset `ace record` wrote)")
    out = []
    for line in labels.read_text().splitlines():
        row = json.loads(line)
        if row.get("episode_index") is not None and row.get("grasped") is False:
            out.append(int(row["episode_index"]))
    return sorted(out)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = Path(sys.argv[1])
    if out.exists():
        sys.exit(f"error: {out}: already exists")
    sources = [Path(p) for p in sys.argv[2:]]
    report = {"sources": []}
    with tempfile.TemporaryDirectory() as tmp:
        kept = []
        for i, root in enumerate(sources):
            ds = LeRobotDataset(f"ace/source{i}", root=root)
            drop = not_grasped(root)
            row = {"root": str(root), "dropped": len(drop), "episodes": 0, "frames": 0}
            report["sources"].append(row)
            if len(drop) == ds.meta.total_episodes:
                continue  # LeRobot cannot delete every episode; nothing of it is kept.
            if drop:
                ds = delete_episodes(ds, drop, output_dir=Path(tmp) / f"source{i}", repo_id=f"ace/kept{i}")
            kept.append(ds)
            row.update(episodes=ds.meta.total_episodes, frames=ds.meta.total_frames)
        if not kept:
            sys.exit("error: no episode of any dataset was grasped: nothing to merge")
        merged = merge_datasets(kept, output_repo_id="ace/merged", output_dir=out) if len(kept) > 1 else None
        if merged is None:
            shutil.copytree(kept[0].root, out)
            merged = LeRobotDataset("ace/merged", root=out)
    report.update(episodes=merged.meta.total_episodes, frames=merged.meta.total_frames, out=str(out))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
