#!/usr/bin/env python3
"""Times a SAM vit_b image encoder (random weights: the architecture sets the cost, not the
weights) with onnxruntime on this machine, for docs/benchmarks.md. Exports it as docs/onnx.md's
recipe does (TorchScript exporter, opset 17) into a temporary directory; nothing is kept.

    ~/.cache/ace/sam-venv/bin/python tools/onnx/time_sam_vit_b.py [threads]
"""
import os
import sys
import tempfile
import time
import warnings

import numpy as np
import onnxruntime as ort
import torch
from segment_anything import sam_model_registry


def main():
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    torch.manual_seed(0)
    sam = sam_model_registry["vit_b"]().eval()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "encoder.onnx")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(sam.image_encoder, (torch.randn(1, 3, 1024, 1024),), path,
                              input_names=["image"], output_names=["image_embeddings"],
                              opset_version=17, dynamo=False)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        t0 = time.perf_counter()
        s = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        load = time.perf_counter() - t0
        x = np.random.default_rng(0).standard_normal((1, 3, 1024, 1024), dtype=np.float32)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            s.run(None, {"image": x})
            times.append(time.perf_counter() - t0)
        print(f"vit_b encoder, onnxruntime {ort.__version__}, {threads} thread(s): load {load:.1f} s, "
              f"run {min(times):.2f} s best / {np.median(times):.2f} s median of 3, file {os.path.getsize(path) / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
