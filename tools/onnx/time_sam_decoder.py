#!/usr/bin/env python3
"""Times the official-architecture SAM decoders of tests/fixtures/sam-official (weights written
from make_sam_official.py's rule into a temporary directory) with onnxruntime, one thread, on a
320x240 and a 1920x1080 frame size, for docs/benchmarks.md. ace runs the same library.

    ~/.cache/ace/sam-venv/bin/python tools/onnx/time_sam_decoder.py
"""
import sys, os, json, tempfile, time, shutil
import numpy as np, onnxruntime as ort
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_sam_official as m
man = json.load(open(os.path.join(m.OUT, "manifest.json")))
rule = {t["name"]: t for t in man["tensors"]}
d = tempfile.mkdtemp()
for name in ("decoder_multimask", "decoder_single"):
    info = man["models"][name]
    shutil.copy(os.path.join(m.OUT, name + ".onnx"), d)
    m.write_data(d, None, info["placed"], rule, info["data"])
    o = ort.SessionOptions(); o.intra_op_num_threads = 1
    s = ort.InferenceSession(os.path.join(d, name + ".onnx"), o, providers=["CPUExecutionProvider"])
    for (h, w) in ((240, 320), (1080, 1920)):
        feed = {"image_embeddings": np.random.default_rng(0).standard_normal((1, 256, 64, 64), dtype=np.float32),
                "point_coords": np.array([[[400.0, 500.0], [0.0, 0.0]]], np.float32),
                "point_labels": np.array([[1.0, -1.0]], np.float32),
                "mask_input": np.zeros((1, 1, 256, 256), np.float32), "has_mask_input": np.zeros(1, np.float32),
                "orig_im_size": np.array([h, w], np.float32)}
        s.run(None, feed)
        ts = []
        for _ in range(10):
            t0 = time.perf_counter(); s.run(None, feed); ts.append(time.perf_counter() - t0)
        print(f"{name} {w}x{h}: {np.median(ts)*1e3:.1f} ms median of 10")
shutil.rmtree(d)
