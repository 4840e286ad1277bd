#!/usr/bin/env python3
"""Trains the tabletop grounder's identity classifier (#15) on crops rendered from the project's
own MuJoCo scenes, calibrates it, and exports it to ONNX for `ace-backends`.

Why PyTorch (CPU): the model is a few convolutions trained for minutes; torch's data loading,
autograd and ONNX exporter are the standard tools for that, and inference never touches Python
(ace runs the ONNX file with ONNX Runtime, like its other ONNX backends).

Data (not committed, ~8 MB, ~7 min on 2 cores; made by the Rust example with the simulator's segmentation as
labels, train/val/test on disjoint scene seeds, `heldout` on a variation setting the training
never saw):
    for s in "train 400 1 train" "val 100 2 train" "test 200 3 train" "heldout 200 4 heldout"; do
      set -- $s
      cargo run --release -p ace-backends --features mujoco,tabletop --example tabletop_dataset -- \
          --out data/tabletop/$1 --scenes $2 --seed $3 --variation $4
    done
Train, calibrate, export (writes assets/models/tabletop/{classifier.onnx,manifest.json}):
    ~/.cache/ace/sam-venv/bin/python tools/perception/train_classifier.py data/tabletop

Calibration: temperature scaling (Guo et al., 2017) fitted on `val` by minimising the negative
log-likelihood; the exported graph outputs softmax(logits / T), so its top probability is the
score ace reports. The manifest records accuracy and expected calibration error (15 equal-width
bins) with the reliability curve on `test` and `heldout`, the data seeds, the command and the
file's sha256.
"""
import hashlib
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn as nn
from PIL import Image

CLASSES = ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "+", "-", "×", "=", "distractor", "none"]
SEED = 20261217
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "assets", "models", "tabletop")


def load(split_dir):
    xs, ys = [], []
    with open(os.path.join(split_dir, "labels.jsonl")) as f:
        for line in f:
            r = json.loads(line)
            img = np.asarray(Image.open(os.path.join(split_dir, r["file"])).convert("RGB"), dtype=np.float32) / 255.0
            xs.append(img.transpose(2, 0, 1))
            ys.append(CLASSES.index(r["label"]))
    return torch.from_numpy(np.stack(xs)), torch.tensor(ys)


class Net(nn.Module):
    """Three conv blocks and two linear layers; ~0.1 M parameters."""

    def __init__(self, n):
        super().__init__()

        def block(i, o):
            return nn.Sequential(nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(), nn.MaxPool2d(2))

        self.features = nn.Sequential(block(3, 24), block(24, 48), block(48, 64))
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(64 * 4 * 4, 96), nn.ReLU(), nn.Dropout(0.2), nn.Linear(96, n))

    def forward(self, x):
        return self.head(self.features(x))


class Calibrated(nn.Module):
    def __init__(self, net, temperature):
        super().__init__()
        self.net = net
        self.register_buffer("t", torch.tensor(float(temperature)))

    def forward(self, crops):
        return torch.softmax(self.net(crops) / self.t, dim=1)


def augment(x):
    # Small shifts and colour gain: the crop's framing and the light vary at run time too.
    shift = torch.randint(-2, 3, (2,))
    x = torch.roll(x, shifts=(int(shift[0]), int(shift[1])), dims=(2, 3))
    gain = 1.0 + 0.15 * (torch.rand(x.shape[0], 3, 1, 1) - 0.5)
    return (x * gain).clamp(0, 1)


def ece(probs, labels, bins=15):
    conf, pred = probs.max(1)
    correct = (pred == labels).float()
    edges = torch.linspace(0, 1, bins + 1)
    total, curve = 0.0, []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (conf > lo) & (conf <= hi)
        if m.sum() == 0:
            continue
        acc, c = correct[m].mean().item(), conf[m].mean().item()
        total += m.float().mean().item() * abs(acc - c)
        curve.append({"bin": [round(lo.item(), 3), round(hi.item(), 3)], "n": int(m.sum()), "confidence": c, "accuracy": acc})
    return total, curve


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else "data/tabletop"
    torch.manual_seed(SEED)
    np.random.seed(SEED)
    torch.set_num_threads(2)
    split = {s: load(os.path.join(data, s)) for s in ("train", "val", "test", "heldout")}
    xtr, ytr = split["train"]
    net = Net(len(CLASSES))
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    epochs = 30
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=epochs * ((len(xtr) + 127) // 128))
    loss_fn = nn.CrossEntropyLoss()
    t0 = time.time()
    for epoch in range(epochs):
        net.train()
        perm = torch.randperm(len(xtr))
        for i in range(0, len(xtr), 128):
            idx = perm[i : i + 128]
            opt.zero_grad()
            loss = loss_fn(net(augment(xtr[idx])), ytr[idx])
            loss.backward()
            opt.step()
            sched.step()
        net.eval()
        with torch.no_grad():
            xv, yv = split["val"]
            acc = (net(xv).argmax(1) == yv).float().mean().item()
        print(f"epoch {epoch + 1}: loss {loss.item():.3f}, val accuracy {acc:.4f}", flush=True)
    # Temperature scaling on val.
    net.eval()
    with torch.no_grad():
        logits_v = net(split["val"][0])
    log_t = torch.zeros(1, requires_grad=True)
    lbfgs = torch.optim.LBFGS([log_t], lr=0.1, max_iter=200)

    def closure():
        lbfgs.zero_grad()
        loss = nn.functional.cross_entropy(logits_v / log_t.exp(), split["val"][1])
        loss.backward()
        return loss

    lbfgs.step(closure)
    temperature = float(log_t.exp())
    model = Calibrated(net, temperature).eval()
    report = {}
    for s in ("val", "test", "heldout"):
        x, y = split[s]
        with torch.no_grad():
            p = model(x)
            raw = torch.softmax(net(x), 1)
        e, curve = ece(p, y)
        e_raw, _ = ece(raw, y)
        report[s] = {
            "n": len(y),
            "accuracy": (p.argmax(1) == y).float().mean().item(),
            "ece": e,
            "ece_before_calibration": e_raw,
            "reliability": curve,
        }
        print(s, {k: v for k, v in report[s].items() if k != "reliability"}, flush=True)
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "classifier.onnx")
    torch.onnx.export(model, (torch.zeros(1, 3, 32, 32),), path, input_names=["crops"], output_names=["probabilities"],
                      dynamic_axes={"crops": {0: "n"}, "probabilities": {0: "n"}}, opset_version=17, dynamo=False)
    sha = hashlib.sha256(open(path, "rb").read()).hexdigest()
    manifest = {
        "classes": CLASSES,
        "input": {"name": "crops", "shape": ["n", 3, 32, 32], "scale": "RGB / 255, channels first"},
        "output": {"name": "probabilities", "meaning": "softmax(logits / temperature)"},
        "temperature": temperature,
        "sha256": sha,
        "bytes": os.path.getsize(path),
        "parameters": sum(p.numel() for p in net.parameters()),
        "training_seed": SEED,
        "data": {"train": "seed 1, 400 scenes, variation train", "val": "seed 2, 100 scenes, variation train",
                 "test": "seed 3, 200 scenes, variation train", "heldout": "seed 4, 200 scenes, variation heldout"},
        "command": "tools/perception/train_classifier.py data/tabletop (data: see the script's docstring)",
        "train_seconds": round(time.time() - t0, 1),
        "versions": {"torch": torch.__version__},
        "report": report,
    }
    with open(os.path.join(OUT, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1, ensure_ascii=False)
        f.write("\n")
    print("wrote", path, manifest["bytes"], "bytes, T =", temperature)


if __name__ == "__main__":
    main()
