"""ace's ONNX Runtime binding (Rust, ort) against Python onnxruntime on the same models.

Same model file, same constant inputs (0.5), same intra-op threads, same onnxruntime version
(1.31.1: the Rust side loads the library from the same PyPI wheel). Rounds alternate so machine
load hits both; the ratio is Rust / Python per round (median).

    cargo build --release -p ace-backends --features onnx --example onnx_bench
    ~/.cache/ace/lerobot-venv/bin/python tools/onnx/bench_ort.py \
        ace-backends/tests/fixtures/onnx/*.onnx --bin target/release/examples/onnx_bench
"""

import argparse
import json
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort


def python_p50(path, iters, threads, dynamic):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    s = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feeds = {i.name: np.full([d if isinstance(d, int) and d > 0 else dynamic for d in i.shape], 0.5,
                             dtype=np.float32) for i in s.get_inputs()}
    for _ in range(iters // 10 + 1):
        s.run(None, feeds)
    t = []
    for _ in range(iters):
        t0 = time.perf_counter()
        s.run(None, feeds)
        t.append((time.perf_counter() - t0) * 1e6)
    t.sort()
    return t[len(t) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("models", nargs="+")
    ap.add_argument("--bin", default="target/release/examples/onnx_bench")
    ap.add_argument("--iters", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dynamic", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    print(f"onnxruntime {ort.__version__}", file=sys.stderr)
    for m in args.models:
        ratios, rust, py = [], [], []
        for _ in range(args.rounds):
            out = subprocess.run([args.bin, m, "--iters", str(args.iters), "--threads",
                                  str(args.threads), "--dynamic", str(args.dynamic)],
                                 check=True, capture_output=True, text=True)
            r = json.loads(out.stdout)["p50_us"]
            p = python_p50(m, args.iters, args.threads, args.dynamic)
            rust.append(r)
            py.append(p)
            ratios.append(r / p)
        med = lambda v: sorted(v)[len(v) // 2]
        print(f"{m}: rust {med(rust):.1f} us, python {med(py):.1f} us, ratio {med(ratios):.2f}")


if __name__ == "__main__":
    main()
