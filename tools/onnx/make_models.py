#!/usr/bin/env python3
"""Tiny ONNX models and reference outputs for the `onnx` backends' parity tests.

Regenerate (needs onnx, onnxruntime, numpy and Pillow; onnx 1.23.2, onnxruntime 1.31.1 and Pillow 13.0.0 were used):

    python3 -m venv /tmp/onnxvenv && /tmp/onnxvenv/bin/pip install onnx==1.23.2 onnxruntime==1.31.1 numpy pillow
    /tmp/onnxvenv/bin/python tools/onnx/make_models.py          # writes ace-backends/tests/fixtures/onnx/
    cargo test -p ace-backends --features onnx --test onnx_parity

Everything is seeded, so a rerun writes the same files (up to onnxruntime's kernels).

What it writes (all tensors raw little-endian f32, `.u8` files raw bytes; shapes and the
reference answers are in manifest.json):

* policy.onnx: `mask f32[1,3,32,32]`, `state f32[1,6]` -> `actions f32[1,8,6]`
  (Conv, Relu, GlobalAveragePool, Flatten, Concat, Gemm, Tanh, Reshape, Add). The actions are
  the state plus a bounded offset, in LeRobot units (degrees, gripper 0..100). The fixture's
  mask is what ace's `policy_io::mask_image` makes of a 64x48 goal mask (nearest resize), the
  state what `policy_io::state_vector` makes of exactly representable joint radians.
* sam_encoder.onnx: `image f32[1,3,64,64]` -> `image_embeddings f32[1,16,8,8]` (3 strided Convs).
* sam_decoder.onnx: SAM's decoder interface: `image_embeddings`, `point_coords f32[1,N,2]`,
  `point_labels f32[1,N]` (N symbolic), `mask_input f32[1,1,32,32]`, `has_mask_input f32[1]`,
  `orig_im_size f32[2]` -> `masks f32[1,3,64,64]` (logits), `iou_predictions f32[1,3]`. The
  masks are Gaussian bumps of three radii around the foreground points (so a click moves
  them) plus an image term (ConvTranspose + Resize of the embeddings); they cover the encoder
  input (64x64), not the frame, so ace must crop the padding and resize them.
* The SAM pipeline on an 80x60 frame as ace runs it: resize the longest side to 64 as SAM does
  (Pillow's bilinear on the uint8 image, what torchvision's `resize` of a PIL image runs), normalise with SAM's pixel mean/std, pad
  to 64x64; points scaled into the resized image plus SAM's padding point (0,0)/-1; masks
  thresholded at 0 after a nearest resize back to the frame, candidates kept when they contain
  the click and sorted by predicted IoU.

ONNX: opset 17, ir_version 8. At opset 17 ReduceMean/ReduceMax take `axes` as an attribute
(the opset-18 input form fails check_model here).
"""
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
from PIL import Image
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
IR_VERSION = 8
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "ace-backends", "tests", "fixtures", "onnx")

# SAM's pixel statistics (0..255 scale).
PIXEL_MEAN = np.array([123.675, 116.28, 103.53], dtype=np.float32)
PIXEL_STD = np.array([58.395, 57.12, 57.375], dtype=np.float32)


def f32(a):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32))


def init(name, array):
    return numpy_helper.from_array(np.asarray(array), name)


def save_model(graph, name):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="ace-make-models")
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model, full_check=True)
    path = os.path.join(OUT, name)
    onnx.save(model, path)
    return path


def session(path):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])


# ---------------------------------------------------------------------------------------------
# Models


def policy_model(rng):
    w_conv = f32(rng.normal(0, 0.5, (4, 3, 3, 3)))
    b_conv = f32(rng.normal(0, 0.1, (4,)))
    w1 = f32(rng.normal(0, 0.5, (10, 32)))
    b1 = f32(rng.normal(0, 0.1, (32,)))
    w2 = f32(rng.normal(0, 0.3, (32, 48)))
    b2 = f32(rng.normal(0, 0.1, (48,)))
    nodes = [
        helper.make_node("Conv", ["mask", "w_conv", "b_conv"], ["c1"], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("GlobalAveragePool", ["r1"], ["p1"]),
        helper.make_node("Flatten", ["p1"], ["f1"], axis=1),
        helper.make_node("Mul", ["state", "state_scale"], ["s1"]),
        helper.make_node("Concat", ["f1", "s1"], ["x"], axis=1),
        helper.make_node("Gemm", ["x", "w1", "b1"], ["h1"]),
        helper.make_node("Tanh", ["h1"], ["t1"]),
        helper.make_node("Gemm", ["t1", "w2", "b2"], ["h2"]),
        helper.make_node("Tanh", ["h2"], ["t2"]),
        helper.make_node("Mul", ["t2", "offset_scale"], ["o1"]),
        helper.make_node("Reshape", ["o1", "chunk_shape"], ["o2"]),
        helper.make_node("Unsqueeze", ["state", "axis1"], ["s2"]),
        helper.make_node("Add", ["o2", "s2"], ["actions"]),
    ]
    graph = helper.make_graph(
        nodes,
        "ace_tiny_policy",
        [
            helper.make_tensor_value_info("mask", TensorProto.FLOAT, [1, 3, 32, 32]),
            helper.make_tensor_value_info("state", TensorProto.FLOAT, [1, 6]),
        ],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 8, 6])],
        [
            init("w_conv", w_conv), init("b_conv", b_conv),
            init("w1", w1), init("b1", b1), init("w2", w2), init("b2", b2),
            init("state_scale", f32([0.01])), init("offset_scale", f32([30.0])),
            init("chunk_shape", np.array([1, 8, 6], dtype=np.int64)),
            init("axis1", np.array([1], dtype=np.int64)),
        ],
    )
    return save_model(graph, "policy.onnx")


def encoder_model(rng):
    w1 = f32(rng.normal(0, 0.3, (8, 3, 3, 3)))
    b1 = f32(rng.normal(0, 0.1, (8,)))
    w2 = f32(rng.normal(0, 0.2, (16, 8, 3, 3)))
    b2 = f32(rng.normal(0, 0.1, (16,)))
    w3 = f32(rng.normal(0, 0.15, (16, 16, 3, 3)))
    b3 = f32(rng.normal(0, 0.1, (16,)))
    conv = dict(kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
    nodes = [
        helper.make_node("Conv", ["image", "w1", "b1"], ["c1"], **conv),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], **conv),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("Conv", ["r2", "w3", "b3"], ["image_embeddings"], **conv),
    ]
    graph = helper.make_graph(
        nodes,
        "ace_tiny_sam_encoder",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 64, 64])],
        [helper.make_tensor_value_info("image_embeddings", TensorProto.FLOAT, [1, 16, 8, 8])],
        [init("w1", w1), init("b1", b1), init("w2", w2), init("b2", b2), init("w3", w3), init("b3", b3)],
    )
    return save_model(graph, "sam_encoder.onnx")


def decoder_model(rng):
    size = 64
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float32)
    grid = f32(np.stack([xs.ravel(), ys.ravel()], axis=-1)[None, None])  # [1,1,4096,2] (x, y)
    sigma = 6.0
    w_e = f32(rng.normal(0, 0.4, (3, 16, 1, 1)))
    b_e = f32(rng.normal(0, 0.1, (3,)))
    w_t = f32(rng.normal(0, 0.5, (3, 3, 2, 2)))
    b_t = f32(rng.normal(0, 0.1, (3,)))
    w_iou = f32(rng.normal(0, 1.0, (4, 3)))
    b_iou = f32(rng.normal(0, 0.5, (3,)))
    nodes = [
        # Gaussian bumps around the foreground points, in encoder-input pixels.
        helper.make_node("Unsqueeze", ["point_coords", "axis2"], ["pc"]),            # [1,N,1,2]
        helper.make_node("Sub", ["pc", "grid"], ["diff"]),                            # [1,N,P,2]
        helper.make_node("Mul", ["diff", "diff"], ["sq"]),
        helper.make_node("ReduceMean", ["sq"], ["half_d2"], axes=[3], keepdims=0),    # [1,N,P] = d^2/2
        helper.make_node("Mul", ["half_d2", "neg_inv_sigma2"], ["arg"]),
        helper.make_node("Exp", ["arg"], ["bump"]),
        helper.make_node("Relu", ["point_labels"], ["fg"]),                           # 1 fg, 0 bg/pad
        helper.make_node("Unsqueeze", ["fg", "axis2"], ["fg3"]),                      # [1,N,1]
        helper.make_node("Mul", ["bump", "fg3"], ["bump_fg"]),
        helper.make_node("ReduceMax", ["bump_fg"], ["heat_flat"], axes=[1], keepdims=1),  # [1,1,P]
        helper.make_node("Reshape", ["heat_flat", "heat_shape"], ["heat"]),          # [1,1,64,64]
        # The image term.
        helper.make_node("Conv", ["image_embeddings", "w_e", "b_e"], ["e1"], kernel_shape=[1, 1]),
        helper.make_node("ConvTranspose", ["e1", "w_t", "b_t"], ["e2"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Tanh", ["e2"], ["e3"]),                                     # [1,3,16,16]
        helper.make_node("Resize", ["e3", "", "scales"], ["e4"], mode="linear"),      # [1,3,64,64]
        # A previous-mask prior as SAM has (zero when has_mask_input = 0), and orig_im_size
        # (used by SAM to size its output; here it only enters with weight 0).
        helper.make_node("ReduceMean", ["mask_input"], ["m_mean"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Reshape", ["has_mask_input", "one4"], ["has4"]),
        helper.make_node("Mul", ["m_mean", "has4"], ["prior"]),
        helper.make_node("ReduceMean", ["orig_im_size"], ["size_mean"], axes=[0], keepdims=1),
        helper.make_node("Mul", ["size_mean", "zero"], ["size_zero"]),
        helper.make_node("Reshape", ["size_zero", "one4"], ["size4"]),
        helper.make_node("Sub", ["heat", "thresholds"], ["h1"]),                      # [1,3,64,64]
        helper.make_node("Mul", ["h1", "gains"], ["h2"]),
        helper.make_node("Mul", ["e4", "image_gain"], ["e5"]),
        helper.make_node("Add", ["h2", "e5"], ["l1"]),
        helper.make_node("Add", ["l1", "prior"], ["l2"]),
        helper.make_node("Add", ["l2", "size4"], ["masks"]),
        # Predicted IoU from the image term and the bump's mean.
        helper.make_node("GlobalAveragePool", ["e4"], ["g1"]),
        helper.make_node("Flatten", ["g1"], ["g2"], axis=1),                          # [1,3]
        helper.make_node("ReduceMean", ["heat"], ["heat_mean"], axes=[2, 3], keepdims=0),  # [1,1]
        helper.make_node("Mul", ["heat_mean", "heat_gain"], ["heat_scaled"]),
        helper.make_node("Concat", ["g2", "heat_scaled"], ["iou_x"], axis=1),         # [1,4]
        helper.make_node("Gemm", ["iou_x", "w_iou", "b_iou"], ["iou_l"]),
        helper.make_node("Sigmoid", ["iou_l"], ["iou_predictions"]),
    ]
    graph = helper.make_graph(
        nodes,
        "ace_tiny_sam_decoder",
        [
            helper.make_tensor_value_info("image_embeddings", TensorProto.FLOAT, [1, 16, 8, 8]),
            helper.make_tensor_value_info("point_coords", TensorProto.FLOAT, [1, "num_points", 2]),
            helper.make_tensor_value_info("point_labels", TensorProto.FLOAT, [1, "num_points"]),
            helper.make_tensor_value_info("mask_input", TensorProto.FLOAT, [1, 1, 32, 32]),
            helper.make_tensor_value_info("has_mask_input", TensorProto.FLOAT, [1]),
            helper.make_tensor_value_info("orig_im_size", TensorProto.FLOAT, [2]),
        ],
        [
            helper.make_tensor_value_info("masks", TensorProto.FLOAT, [1, 3, size, size]),
            helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, [1, 3]),
        ],
        [
            init("grid", grid),
            init("axis2", np.array([2], dtype=np.int64)),
            init("neg_inv_sigma2", f32([-1.0 / (sigma * sigma)])),
            init("heat_shape", np.array([1, 1, size, size], dtype=np.int64)),
            init("w_e", w_e), init("b_e", b_e), init("w_t", w_t), init("b_t", b_t),
            init("scales", f32([1, 1, 4, 4])),
            init("one4", np.array([1, 1, 1, 1], dtype=np.int64)),
            init("zero", f32([0.0])),
            init("thresholds", f32([0.25, 0.5, 0.75]).reshape(1, 3, 1, 1)),
            init("gains", f32([20.0, 24.0, 28.0]).reshape(1, 3, 1, 1)),
            init("image_gain", f32([2.0])),
            init("heat_gain", f32([40.0])),
            init("w_iou", w_iou), init("b_iou", b_iou),
        ],
    )
    return save_model(graph, "sam_decoder.onnx")


# ---------------------------------------------------------------------------------------------
# ace's pre- and post-processing, mirrored in numpy (float32, the same operation order)


def goal_mask_image(gray, channels, height, width):
    """policy_io::mask_image: nearest resize of the 0/127/255 mask, / 255, repeated."""
    mh, mw = gray.shape
    out = np.zeros((height, width), dtype=np.float32)
    for y in range(height):
        sy = min(y * mh // height, mh - 1)
        for x in range(width):
            sx = min(x * mw // width, mw - 1)
            out[y, x] = np.float32(gray[sy, sx]) / np.float32(255.0)
    return np.repeat(out[None], channels, axis=0)


def sam_geometry(fw, fh, size):
    """SAM's ResizeLongestSide: the resized image's (width, height) inside size x size."""
    scale = size / max(fw, fh)
    return int(fw * scale + 0.5), int(fh * scale + 0.5)


def sam_image(rgb, size):
    fh, fw, _ = rgb.shape
    nw, nh = sam_geometry(fw, fh, size)
    # SAM's ResizeLongestSide.apply_image: torchvision's resize of a PIL image, i.e. Pillow's
    # antialiased bilinear, rounded to uint8; then SAM's preprocess normalises in float32.
    resized = np.asarray(Image.fromarray(rgb).resize((nw, nh), Image.BILINEAR)).astype(np.float32)
    out = np.zeros((3, size, size), dtype=np.float32)
    for c in range(3):
        out[c, :nh, :nw] = (resized[:, :, c] - PIXEL_MEAN[c]) / PIXEL_STD[c]
    return out[None]


def frame_masks(logits, fw, fh, size):
    """Nearest resize of masks covering the encoder input back to the frame (padding cropped)."""
    k, mh, mw = logits.shape
    nw, nh = sam_geometry(fw, fh, size)
    out = np.zeros((k, fh, fw), dtype=bool)
    for y in range(fh):
        sy = min(y * mh * nh // (fh * size), mh - 1)
        for x in range(fw):
            sx = min(x * mw * nw // (fw * size), mw - 1)
            out[:, y, x] = logits[:, sy, sx] > 0
    return out


# ---------------------------------------------------------------------------------------------


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(20240817)
    manifest = {"generator": "tools/onnx/make_models.py", "onnx": onnx.__version__, "onnxruntime": ort.__version__, "tensors": {}}

    def put(name, array):
        array = np.ascontiguousarray(array)
        ext = "u8" if array.dtype == np.uint8 else "f32"
        if ext == "f32":
            array = array.astype("<f4")
        fname = f"{name}.{ext}"
        array.tofile(os.path.join(OUT, fname))
        manifest["tensors"][name] = {"file": fname, "shape": list(array.shape)}

    # --- policy
    pol = session(policy_model(rng))
    gray = np.zeros((48, 64), dtype=np.uint8)
    gray[10:22, 8:20] = 255        # pick
    gray[30:42, 40:56] = 127       # place
    mask = goal_mask_image(gray, 3, 32, 32)[None]
    joints = np.array([0.5, -0.25, 1.125, -1.5, 0.75], dtype=np.float64)  # radians, exact in binary
    gripper = 0.375
    state = f32(np.concatenate([joints * (180.0 / np.pi), [gripper * 100.0]]))[None]
    (actions,) = pol.run(["actions"], {"mask": mask, "state": state})
    put("policy_mask_gray", gray)
    put("policy_mask", mask)
    put("policy_state", state)
    put("policy_actions", actions)
    manifest["policy"] = {"joints_rad": joints.tolist(), "gripper": gripper, "mask_size": [64, 48]}

    # --- SAM
    size = 64
    enc = session(encoder_model(rng))
    dec = session(decoder_model(rng))
    fw, fh = 80, 60
    ys, xs = np.mgrid[0:fh, 0:fw]
    rgb = np.stack([(xs * 3) % 256, (ys * 4) % 256, ((xs + ys) * 2) % 256], axis=-1).astype(np.uint8)
    rgb[12:36, 14:38] = [200, 40, 40]   # a red block
    rgb[30:54, 50:74] = [40, 60, 210]   # a blue block
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-8, 9, rgb.shape), 0, 255).astype(np.uint8)
    image = sam_image(rgb, size)
    (emb,) = enc.run(["image_embeddings"], {"image": image})
    put("sam_frame_rgb", rgb)
    put("sam_image", image)
    put("sam_embeddings", emb)
    nw, nh = sam_geometry(fw, fh, size)
    clicks = {"a": (26.0, 24.0), "b": (62.0, 42.0)}
    manifest["sam"] = {"frame_size": [fw, fh], "resized": [nw, nh], "clicks": {}}
    for key, (cx, cy) in clicks.items():
        coords = f32([[[cx * nw / fw, cy * nh / fh], [0.0, 0.0]]])
        labels = f32([[1.0, -1.0]])
        feeds = {
            "image_embeddings": emb,
            "point_coords": coords,
            "point_labels": labels,
            "mask_input": np.zeros((1, 1, 4 * emb.shape[2], 4 * emb.shape[3]), dtype=np.float32),
            "has_mask_input": f32([0.0]),
            "orig_im_size": f32([fh, fw]),
        }
        masks, iou = dec.run(["masks", "iou_predictions"], feeds)
        put(f"sam_{key}_point_coords", coords)
        put(f"sam_{key}_point_labels", labels)
        put(f"sam_{key}_masks", masks)
        put(f"sam_{key}_iou", iou)
        fm = frame_masks(masks[0], fw, fh, size)
        px, py = int(cx), int(cy)
        keep = [k for k in range(fm.shape[0]) if fm[k].any() and fm[k, py, px]]
        keep.sort(key=lambda k: -float(iou[0, k]))   # stable, as Rust's sort_by
        assert keep, f"click {key}: no mask contains the click"
        for rank, k in enumerate(keep):
            put(f"sam_{key}_frame_mask_{rank}", fm[k].astype(np.uint8))
        manifest["sam"]["clicks"][key] = {
            "point": [cx, cy],
            "order": keep,
            "scores": [float(iou[0, k]) for k in keep],
            "areas": [int(fm[k].sum()) for k in keep],
        }

    with open(os.path.join(OUT, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1, sort_keys=True)
        f.write("\n")
    total = sum(os.path.getsize(os.path.join(OUT, n)) for n in os.listdir(OUT))
    print(f"wrote {len(os.listdir(OUT))} files, {total} bytes, into {os.path.normpath(OUT)}", file=sys.stderr)
    print(json.dumps(manifest["sam"]["clicks"], indent=1), file=sys.stderr)


if __name__ == "__main__":
    main()
