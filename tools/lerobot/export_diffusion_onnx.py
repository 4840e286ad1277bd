"""Exports a LeRobot Diffusion Policy checkpoint's networks to ONNX, for ACE's
`[policy] kind = "diffusion"` with `engine = "onnx"` (and `ace policy bench --engine onnx`).

Writes, into DIR/onnx (or --out):
  rgb_encoder.<i>.onnx  per camera (one file when the encoder is shared): `images`
                        f32[N,3,H,W] normalised as LeRobot's preprocessor leaves them ->
                        `features` f32[N,2K]; the eval-mode centre crop is inside the graph,
                        the resize is not (ACE resizes first, as its candle engine does:
                        torch's exporter has no antialiased bilinear resize), so with a
                        `resize_shape` the graph takes images of that size
  unet.onnx             `sample` f32[1,horizon,A], `timestep` f32[1], `global_cond` f32[1,D] ->
                        `model_output` f32[1,horizon,A]
  export.json           the format tag, the files, and the size and CRC-32 of the
                        model.safetensors exported (ACE refuses an export of another checkpoint)

Only the networks are exported. Normalisation, the observation and action queues, the noise and
the DDIM/DDPM scheduler stay in ACE's Rust, shared with the candle engine. Before writing
export.json the script runs each graph in ONNX Runtime when it is importable and prints the
largest difference from torch.

    .lerobot-venv/bin/python tools/lerobot/export_diffusion_onnx.py CHECKPOINT_DIR... [--out DIR]

It uses torch's TorchScript-based exporter (`dynamo=False`): torch 2.11 still ships it, and its
graphs are checked here against torch; the newer exporter would add onnxscript to the venv.
"""

import argparse
import json
import os
import sys
import warnings
import zlib

import torch
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

FORMAT = "ace-diffusion-onnx/1"
OPSET = 17


class Unet(torch.nn.Module):
    """LeRobot's UNet with the timestep as a float tensor (its sinusoidal embedding multiplies
    it by floats anyway, so the result is the same as for an integer timestep)."""

    def __init__(self, unet):
        super().__init__()
        self.unet = unet

    def forward(self, sample, timestep, global_cond):
        return self.unet(sample, timestep, global_cond=global_cond)


class StaticCrop(torch.nn.Module):
    """torchvision's CenterCrop with the offsets computed once from the known input size:
    traced, CenterCrop rounds a tensor and fails. Same offsets as torchvision's."""

    def __init__(self, in_hw, crop_hw):
        super().__init__()
        (h, w), (ch, cw) = in_hw, crop_hw
        self.top, self.left = int(round((h - ch) / 2.0)), int(round((w - cw) / 2.0))
        self.ch, self.cw = ch, cw

    def forward(self, x):
        return x[:, :, self.top:self.top + self.ch, self.left:self.left + self.cw]


def stamp(path):
    crc, size = 0, 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            crc = zlib.crc32(block, crc)
            size += len(block)
    return {"bytes": size, "crc32": crc}


def export(module, args, path, inputs, outputs, dynamic):
    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
    torch.onnx.export(module, args, path, input_names=inputs, output_names=outputs,
                      dynamic_axes=dynamic, opset_version=OPSET, dynamo=False,
                      do_constant_folding=True)


def check(path, feeds, want):
    """Largest |ONNX Runtime - torch| over the outputs, or None without onnxruntime."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    s = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    got = s.run(None, {k: v.numpy() for k, v in feeds.items()})
    return max(float((torch.from_numpy(g) - w).abs().max()) for g, w in zip(got, want))


def export_checkpoint(dir_, out):
    os.makedirs(out, exist_ok=True)
    policy = DiffusionPolicy.from_pretrained(dir_)
    policy.eval()
    cfg = policy.config
    model = policy.diffusion
    cams = list(cfg.image_features.items())
    encoders = list(model.rgb_encoder) if cfg.use_separate_rgb_encoder_per_camera \
        else [model.rgb_encoder]
    gen = torch.Generator().manual_seed(0)
    files, diffs = [], {}
    with torch.no_grad():
        for i, enc in enumerate(encoders):
            c, h, w = cams[i][1].shape
            if cfg.resize_shape is not None:
                enc.resize = None
                h, w = cfg.resize_shape
            if enc.do_crop:
                enc.center_crop = StaticCrop((h, w), tuple(cfg.crop_shape))
            x = torch.randn(2, c, h, w, generator=gen)
            name = f"rgb_encoder.{i}.onnx"
            path = os.path.join(out, name)
            export(enc, (x,), path, ["images"], ["features"],
                   {"images": {0: "n"}, "features": {0: "n"}})
            x3 = torch.randn(3, c, h, w, generator=gen)
            diffs[name] = check(path, {"images": x3}, [enc(x3)])
            files.append(name)

        a, t = cfg.action_feature.shape[0], cfg.horizon
        state = cfg.robot_state_feature.shape[0] if cfg.robot_state_feature else 0
        env = cfg.env_state_feature.shape[0] if cfg.env_state_feature else 0
        d = cfg.n_obs_steps * (state + env + len(cams) * encoders[0].feature_dim)
        unet = Unet(model.unet)
        sample = torch.randn(1, t, a, generator=gen)
        cond = torch.randn(1, d, generator=gen)
        path = os.path.join(out, "unet.onnx")
        export(unet, (sample, torch.tensor([50.0]), cond), path,
               ["sample", "timestep", "global_cond"], ["model_output"], None)
        diffs["unet.onnx"] = check(path, {"sample": sample, "timestep": torch.tensor([70.0]),
                                          "global_cond": cond},
                                   [unet(sample, torch.tensor([70.0]), cond)])

    for name, diff in diffs.items():
        print(f"{out}/{name}: " + ("onnxruntime not installed, not checked" if diff is None
                             else f"max |onnxruntime - torch| = {diff:.2e}"), file=sys.stderr)
    manifest = {
        "format": FORMAT,
        "checkpoint": stamp(os.path.join(dir_, "model.safetensors")),
        "encoders": files,
        "unet": "unet.onnx",
        "opset": OPSET,
        "torch": torch.__version__,
    }
    with open(os.path.join(out, "export.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", metavar="DIR", help="LeRobot's pretrained_model directory")
    ap.add_argument("--out", help="where to write (default: DIR/onnx; one DIR only)")
    args = ap.parse_args()
    if args.out and len(args.dirs) > 1:
        ap.error("--out takes one DIR")
    for dir_ in args.dirs:
        print(export_checkpoint(dir_, args.out or os.path.join(dir_, "onnx")))


if __name__ == "__main__":
    main()
