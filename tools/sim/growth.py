#!/usr/bin/env python3
"""How an episode's wall time grows with the scene and the plan (`ace run`, MuJoCo).

    cargo build --release -p ace-cli
    python3 tools/sim/growth.py --ace target/release/ace [--seeds 3,4,5] [--json]

Two series, each from the shipped stack file with only the layout changed (written to a
temporary stack file beside the shipped ones, so relative paths resolve the same):

- objects: the formula task ("make an equation that equals 7", a 3-step plan) on configs/
  sim-formula.toml with 5, 10 and 12 cubes (the catalogue holds 12), and 12 cubes plus 2
  distractors (`[arm.variation] distractors`: cylinders and spheres) = 14 objects, all at
  `min_spacing = 0.03` (12 cubes do not fit at the shipped spacing, and the arm's reachable
  table holds no more objects than 14 at this spacing: 20 cannot be laid out);
- steps: the retrieval task ("put the cubes smaller than 4 on the left and the others on the
  right": one step per cube) on configs/sim-retrieval.toml with 2, 4 and 6 cubes.

Each point runs every seed once, one process at a time; it reports the median wall time, the
median per step and the control ticks, and whether every run's success agreed with the
simulator's truth.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FORMULA = "make an equation that equals 7"
RETRIEVAL = "put the cubes smaller than 4 on the left and the others on the right"

CUBES = [
    (5, ["1", "6", "+", "2", "3"], 0),
    (10, ["0", "1", "2", "3", "4", "5", "6", "7", "+", "-"], 0),
    (12, ["0", "1", "2", "3", "4", "5", "6", "7", "+", "-", "×", "="], 0),
    (14, ["0", "1", "2", "3", "4", "5", "6", "7", "+", "-", "×", "="], 2),
]
# Twelve cubes and more fit within the arm's reach only closer together than the shipped
# configs place them (as in the criterion sim bench); every point of the series uses it.
SPACING = 0.03

STEPS = [
    (2, ["1", "5"]),
    (4, ["1", "2", "5", "6"]),
    (6, ["1", "2", "3", "5", "6", "7"]),
]


def stack(base, cubes, distractors, spacing=None):
    """The shipped stack file with `[arm.layout] cubes` (and distractors, spacing) replaced."""
    out, in_layout = [], False
    for line in open(os.path.join(REPO, "configs", base)).read().splitlines():
        if line.strip().startswith("["):
            in_layout = line.strip() == "[arm.layout]"
        if in_layout and line.strip().startswith("cubes"):
            line = "cubes = [" + ", ".join(json.dumps(c, ensure_ascii=False) for c in cubes) + "]"
            if spacing:
                line += f"\nmin_spacing = {spacing}"
        out.append(line)
    if distractors:
        out += ["", "[arm.variation]", f"distractors = {distractors}"]
    return "\n".join(out) + "\n"


def run(ace, text, instruction, seed):
    with tempfile.NamedTemporaryFile("w", suffix=".toml", dir=os.path.join(REPO, "configs"),
                                     prefix=".growth-", delete=False) as f:
        f.write(text)
        path = f.name
    try:
        p = subprocess.run([ace, "run", "--config", path, "--seed", str(seed), "-q",
                            "--json", "-", instruction],
                           capture_output=True, text=True, cwd=REPO)
    finally:
        os.unlink(path)
    if not p.stdout.strip():
        sys.exit(f"ace run failed ({p.returncode}): {p.stderr[-2000:]}")
    return json.loads(p.stdout)


def point(ace, text, instruction, seeds):
    runs = [run(ace, text, instruction, s) for s in seeds]
    walls = [r["wall_s"] for r in runs]
    steps = [max(1, r["steps_done"]) for r in runs]
    truthful = all((r.get("ground_truth") or {}).get("agrees") is True for r in runs)
    return {
        "wall_s": round(statistics.median(walls), 2),
        "wall_per_step_s": round(statistics.median(w / s for w, s in zip(walls, steps)), 2),
        "steps": statistics.median(r["steps_done"] for r in runs),
        "ticks": statistics.median(r["ticks"] for r in runs),
        "successes": sum(r["success"] for r in runs),
        "runs": len(runs),
        "truth_agrees": truthful,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ace", required=True)
    ap.add_argument("--seeds", default="3,4,5")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    for n, cubes, distractors in CUBES:
        r = point(args.ace, stack("sim-formula.toml", cubes, distractors, SPACING), FORMULA,
                  seeds)
        rows.append({"series": "objects", "n": n, **r})
        print(f"objects {n}: {r}", file=sys.stderr)
    for n, cubes in STEPS:
        r = point(args.ace, stack("sim-retrieval.toml", cubes, 0), RETRIEVAL, seeds)
        rows.append({"series": "steps", "n": n, **r})
        print(f"steps {n}: {r}", file=sys.stderr)
    if args.json:
        print(json.dumps({"seeds": seeds, "rows": rows}))
        return
    print("| series | n | wall (median) | per step | steps | ticks | successes | truth agrees |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['series']} | {r['n']} | {r['wall_s']:.2f} s | {r['wall_per_step_s']:.2f} s | "
              f"{r['steps']:g} | {r['ticks']:g} | {r['successes']}/{r['runs']} | "
              f"{'yes' if r['truth_agrees'] else 'NO'} |")


if __name__ == "__main__":
    main()
