#!/usr/bin/env python3
"""Fixtures for `onnx-sam` on Segment Anything's own decoder architecture and ONNX export.

What it builds (torch, CPU):
* SAM's prompt encoder and mask decoder exactly as `build_sam` makes them for every SAM size
  (embed dim 256, 64x64 embeddings, TwoWayTransformer depth 2, mlp 2048, 8 heads, 3 + 1 mask
  tokens, IoU head depth 3), with a stand-in image encoder of SAM's interface
  (`[1,3,1024,1024] -> [1,256,64,64]`: one 16x16 patch convolution; a ViT-B would be 360 MB).
* Every parameter and buffer filled by a deterministic rule (`fill`, mirrored in
  `ace-backends/tests/sam_official.rs`) instead of torch's random init, so the repository
  holds only the graphs (~0.3 MB) and the test writes the weights (~16 MB) itself.
* Decoders exported with `segment_anything.utils.onnx.SamOnnxModel` (the module Segment
  Anything's `scripts/export_onnx_model.py` exports) and that script's settings: opset 17,
  `point_coords`/`point_labels` dynamic in the number of points, constant folding on, and
  torch's TorchScript exporter (`dynamo=False`; torch >= 2.9 defaults to the dynamo exporter,
  which this graph does not survive). Two variants: `decoder_multimask.onnx` (K = 4 masks)
  and `decoder_single.onnx` (`return_single_mask=True`).
* segment-anything 1.0 (the PyPI release) bakes the dummy input's crop into the graph
  (`int(prepadded_size[0])` in `mask_postprocessing`, facebookresearch/segment-anything#56):
  its decoder is right only for frames of the dummy's 2:3 shape. `decoder_pypi10.onnx` is that
  export as it is, kept to prove ace refuses it; the two good decoders use `FixedSamOnnxModel`,
  which slices with the tensors (what SAM's main branch does).
* The encoder exported the same way (`encoder.onnx`).

References, per frame (the committed 320x240 `ace render` frame, and a 1920x1080 synthetic
frame both sides compute) and per prompt (one click; two clicks on one object):
* torch `SamPredictor` (`set_image` + `predict`, multimask and single): masks, IoU predictions;
* Python onnxruntime on the exported graphs, fed exactly as ace feeds them (SAM's preprocessing:
  Pillow resize, normalise, pad; points scaled + the padding point): masks thresholded at 0,
  IoU predictions.
Masks: area and FNV-1a hash of the 0/1 bytes (ace must equal onnxruntime exactly), and for
torch the masks themselves as 1-bit PNGs (ace is compared pixel by pixel).

Regenerate (the venv is ~5.6 GB, kept outside the clone):
    python3.11 -m venv ~/.cache/ace/sam-venv
    ~/.cache/ace/sam-venv/bin/pip install torch torchvision segment-anything==1.0 onnx \
        onnxruntime==1.31.1 numpy pillow
    ~/.cache/ace/sam-venv/bin/python tools/onnx/make_sam_official.py
    cargo test -p ace-backends --features onnx --test sam_official
Used: torch 2.15.0, torchvision 0.29.2, segment-anything 1.0, onnx 1.23.2, onnxruntime 1.31.1,
Pillow 13.0.0, numpy 2.4.6.
"""
import json
import os
import shutil
import tempfile
import warnings

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn.functional as F
from onnx import external_data_helper
from PIL import Image
from segment_anything import SamPredictor
from segment_anything.modeling import MaskDecoder, PromptEncoder, Sam, TwoWayTransformer
from segment_anything.utils.onnx import SamOnnxModel

from make_resize_reference import pattern  # the synthetic frame both references use

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "..", "ace-backends", "tests", "fixtures", "sam-official")
OPSET = 17
M64 = np.uint64(0xFFFFFFFFFFFFFFFF)


def rule_values(seed, n, scale, offset):
    """n float32 values: offset + scale * (2u - 1), u from splitmix64 of (seed << 32 | i)."""
    with np.errstate(over="ignore"):
        x = (np.uint64(seed) << np.uint64(32)) | np.arange(n, dtype=np.uint64)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    u = (x >> np.uint64(40)).astype(np.float32) / np.float32(1 << 24)
    return (np.float32(2.0) * u - np.float32(1.0)) * np.float32(scale) + np.float32(offset)


def rule_for(name, shape):
    """(scale, offset) of a tensor, by its role: norms near 1, biases small, weights ~1/sqrt(fan-in)."""
    if name.endswith("bias"):
        return 0.02, 0.0
    if len(shape) == 1:  # LayerNorm / LayerNorm2d weights
        return 0.1, 1.0
    fan_in = int(np.prod(shape[1:])) if len(shape) > 1 else int(shape[0])
    if "positional_encoding_gaussian_matrix" in name:
        return 1.0, 0.0
    if name.endswith("weight") and "embed" in name:  # point / mask-token embeddings
        return 1.0, 0.0
    return float(np.float32(1.0 / np.sqrt(fan_in))), 0.0


class PatchEncoder(torch.nn.Module):
    """SAM's image-encoder interface with one 16x16 patch convolution (3 -> 256 channels)."""

    img_size = 1024

    def __init__(self):
        super().__init__()
        self.patch = torch.nn.Conv2d(3, 256, kernel_size=16, stride=16)

    def forward(self, x):
        return self.patch(x)


class FixedSamOnnxModel(SamOnnxModel):
    """SamOnnxModel with the crop computed from `orig_im_size` at run time (not baked)."""

    def mask_postprocessing(self, masks, orig_im_size):
        masks = F.interpolate(masks, size=(self.img_size, self.img_size), mode="bilinear", align_corners=False)
        prepadded = self.resize_longest_image_size(orig_im_size, self.img_size).to(torch.int64)
        masks = masks[..., : prepadded[0], : prepadded[1]]
        size = orig_im_size.to(torch.int64)
        return F.interpolate(masks, size=(size[0], size[1]), mode="bilinear", align_corners=False)


def build():
    sam = Sam(
        image_encoder=PatchEncoder(),
        prompt_encoder=PromptEncoder(
            embed_dim=256, image_embedding_size=(64, 64), input_image_size=(1024, 1024), mask_in_chans=16
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=2, embedding_dim=256, mlp_dim=2048, num_heads=8),
            transformer_dim=256,
            iou_head_depth=3,
            iou_head_hidden_dim=256,
        ),
        pixel_mean=[123.675, 116.28, 103.53],
        pixel_std=[58.395, 57.12, 57.375],
    )
    sam.eval()
    tensors = []
    state = sam.state_dict()
    for seed, (name, t) in enumerate(state.items(), start=1):
        if name in ("pixel_mean", "pixel_std"):
            continue
        scale, offset = rule_for(name, tuple(t.shape))
        values = rule_values(seed, t.numel(), scale, offset).reshape(tuple(t.shape))
        state[name] = torch.from_numpy(values.copy())
        tensors.append({"name": name, "dims": list(t.shape), "seed": seed, "scale": scale, "offset": offset})
    sam.load_state_dict(state)
    return sam, tensors


def export(module, args, path, input_names, output_names, dynamic_axes):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            path,
            export_params=True,
            verbose=False,
            opset_version=OPSET,
            do_constant_folding=True,
            input_names=input_names,
            output_names=output_names,
            dynamic_axes=dynamic_axes,
            dynamo=False,
        )


def externalise(path, rule_tensors, data_name):
    """Moves every initializer that is a rule tensor to `data_name` (which is then deleted:
    the test writes it from the rule) and records where each sits; the rest stays inline."""
    model = onnx.load(path)
    by_values = {}
    for t in rule_tensors:
        v = rule_values(t["seed"], int(np.prod(t["dims"])) if t["dims"] else 1, t["scale"], t["offset"])
        v = v.reshape(t["dims"])
        by_values.setdefault((tuple(t["dims"]), v.tobytes()), (t, False))
        if v.ndim == 2:  # constant folding transposes Linear weights for MatMul
            by_values.setdefault((v.shape[::-1], np.ascontiguousarray(v.T).tobytes()), (t, True))
    placed, offset = [], 0
    for init in model.graph.initializer:
        arr = onnx.numpy_helper.to_array(init)
        if arr.dtype != np.float32 or arr.size < 1024:
            continue
        found = by_values.get((tuple(arr.shape), arr.tobytes()))
        if found is None:
            # A constant the exporter folded (e.g. an embedding broadcast): small, stays inline.
            if arr.size > 16384:
                raise SystemExit(f"{path}: initializer {init.name} {arr.shape} is not a rule tensor")
            continue
        t, transposed = found
        length = arr.size * 4
        external_data_helper.set_external_data(init, location=data_name, offset=offset, length=length)
        placed.append({"initializer": init.name, "tensor": t["name"], "transposed": transposed,
                       "offset": offset, "length": length})
        offset += length
        init.ClearField("raw_data")
        init.ClearField("float_data")
        init.data_location = onnx.TensorProto.EXTERNAL
    onnx.save(model, path)
    return placed, offset


def write_data(dir_, graph, placed, rule_by_name, data_name):
    with open(os.path.join(dir_, data_name), "wb") as f:
        for p in placed:
            t = rule_by_name[p["tensor"]]
            v = rule_values(t["seed"], int(np.prod(t["dims"])), t["scale"], t["offset"]).reshape(t["dims"])
            if p["transposed"]:
                v = np.ascontiguousarray(v.T)
            f.seek(p["offset"])
            f.write(v.tobytes())


def fnv64(mask):
    """FNV-1a over the mask's row-major 0/1 bytes, as hex (mirrored in the Rust test)."""
    h = 0xCBF29CE484222325
    for b in mask.reshape(-1).astype(np.uint8).tobytes():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def mask_ref(mask):
    return {"area": int(mask.sum()), "fnv64": fnv64(mask)}


def save_png(mask, name):
    Image.fromarray((mask * 255).astype(np.uint8)).convert("1").save(os.path.join(OUT, name), optimize=True)
    return name


def sam_input(rgb):
    """ace's SAM preprocessing (= SamPredictor.set_image's): [1,3,1024,1024] float32."""
    h, w, _ = rgb.shape
    scale = 1024 / max(w, h)
    nw, nh = int(w * scale + 0.5), int(h * scale + 0.5)
    resized = np.asarray(Image.fromarray(rgb).resize((nw, nh), Image.BILINEAR)).astype(np.float32)
    mean = np.array([123.675, 116.28, 103.53], dtype=np.float32)
    std = np.array([58.395, 57.12, 57.375], dtype=np.float32)
    out = np.zeros((1, 3, 1024, 1024), dtype=np.float32)
    out[0, :, :nh, :nw] = ((resized - mean) / std).transpose(2, 0, 1)
    return out, (nw, nh)


def main():
    os.makedirs(OUT, exist_ok=True)
    torch.manual_seed(0)
    sam, tensors = build()
    rule_by_name = {t["name"]: t for t in tensors}
    manifest = {"tensors": tensors, "models": {}, "frames": {}}
    work = tempfile.mkdtemp()
    # Exports.
    emb = torch.zeros(1, 256, 64, 64)
    dummy = {
        "image_embeddings": emb,
        "point_coords": torch.randint(0, 1024, (1, 5, 2), dtype=torch.float),
        "point_labels": torch.randint(0, 4, (1, 5), dtype=torch.float),
        "mask_input": torch.zeros(1, 1, 256, 256),
        "has_mask_input": torch.tensor([1], dtype=torch.float),
        "orig_im_size": torch.tensor([1500, 2250], dtype=torch.float),
    }
    dyn = {"point_coords": {1: "num_points"}, "point_labels": {1: "num_points"}}
    outputs = ["masks", "iou_predictions", "low_res_masks"]
    models = {
        "decoder_multimask": FixedSamOnnxModel(sam, return_single_mask=False),
        "decoder_single": FixedSamOnnxModel(sam, return_single_mask=True),
        "decoder_pypi10": SamOnnxModel(sam, return_single_mask=False),
    }
    for name, m in models.items():
        path = os.path.join(OUT, f"{name}.onnx")
        export(m, tuple(dummy.values()), path, list(dummy.keys()), outputs, dyn)
    export(sam.image_encoder, (torch.zeros(1, 3, 1024, 1024),), os.path.join(OUT, "encoder.onnx"),
           ["image"], ["image_embeddings"], None)
    for name in list(models) + ["encoder"]:
        path = os.path.join(OUT, f"{name}.onnx")
        placed, size = externalise(path, tensors, f"{name}.weights")
        manifest["models"][name] = {"data": f"{name}.weights", "bytes": size, "placed": placed}
        shutil.copy(path, work)
        write_data(work, path, placed, rule_by_name, f"{name}.weights")
        onnx.checker.check_model(os.path.join(work, f"{name}.onnx"))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = {n: ort.InferenceSession(os.path.join(work, f"{n}.onnx"), opts, providers=["CPUExecutionProvider"])
            for n in manifest["models"]}
    predictor = SamPredictor(sam)
    frames = {
        "render_320x240": np.asarray(Image.open(os.path.join(OUT, "frame_320x240.png")).convert("RGB")),
        "pattern_1920x1080": pattern(1920, 1080),
    }
    prompts = {
        "render_320x240": {"one": [[136.0, 178.0]], "two": [[133.0, 176.0], [139.0, 182.0]]},
        "pattern_1920x1080": {"one": [[700.0, 400.0]], "two": [[700.0, 400.0], [760.0, 430.0]]},
    }
    for fname, rgb in frames.items():
        h, w, _ = rgb.shape
        image, (nw, nh) = sam_input(rgb)
        embeddings = sess["encoder"].run(None, {"image": image})[0]
        predictor.set_image(rgb)
        torch_emb = predictor.features.numpy()
        entry = {"size": [w, h], "resized": [nw, nh], "embeddings_max_abs_diff_vs_torch": float(np.abs(torch_emb - embeddings).max()), "prompts": {}}
        for pname, pts in prompts[fname].items():
            pts = np.array(pts, dtype=np.float32)
            # ace's point transform: x * resized_w / w (f64, then f32), and the padding point.
            coords = np.array([[float(x) * nw / w, float(y) * nh / h] for x, y in pts] + [[0.0, 0.0]], dtype=np.float32)[None]
            labels = np.array([[1.0] * len(pts) + [-1.0]], dtype=np.float32)
            feed = {
                "image_embeddings": embeddings,
                "point_coords": coords,
                "point_labels": labels,
                "mask_input": np.zeros((1, 1, 256, 256), np.float32),
                "has_mask_input": np.zeros(1, np.float32),
                "orig_im_size": np.array([h, w], dtype=np.float32),
            }
            p = {"points": pts.tolist()}
            for dname in ("decoder_multimask", "decoder_single", "decoder_pypi10"):
                masks, iou, _ = sess[dname].run(None, feed)
                p[dname] = {"iou": iou[0].tolist(), "masks": [mask_ref(m > 0) for m in masks[0]]}
            # torch SamPredictor, SAM's own pipeline from the uint8 frame; masks as 1-bit PNGs
            # (at 1920x1080 only the single-mask answer, ~90 kB each with random weights).
            for mode, multi in (("torch_multimask", True), ("torch_single", False)):
                tm, tiou, _ = predictor.predict(point_coords=pts, point_labels=np.ones(len(pts)), multimask_output=multi)
                refs = []
                for i, m in enumerate(tm):
                    r = mask_ref(m)
                    if w * h <= 320 * 240 or not multi:
                        r["png"] = save_png(m, f"{fname}_{pname}_{mode}_{i}.png")
                    refs.append(r)
                p[mode] = {"iou": tiou.tolist(), "masks": refs}
            entry["prompts"][pname] = p
        manifest["frames"][fname] = entry
        print(fname, "embeddings vs torch", entry["embeddings_max_abs_diff_vs_torch"])
    versions = {"torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": ort.__version__,
                "pillow": Image.__version__, "numpy": np.__version__}
    manifest["versions"] = versions
    with open(os.path.join(OUT, "manifest.json"), "w") as f:
        json.dump(manifest, f)
        f.write("\n")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
