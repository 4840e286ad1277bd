//! The ONNX Runtime backends against Python onnxruntime's answers on the tiny models that
//! tools/onnx/make_models.py builds (fixtures under tests/fixtures/onnx/), and their errors.
//!
//! Needs libonnxruntime: `bash tools/setup-onnxruntime.sh` (or `cargo xtask setup`); the
//! workspace's .cargo/config.toml sets ORT_DYLIB_PATH for `cargo test`.
#![cfg(feature = "onnx")]

use std::path::{Path, PathBuf};
use std::time::Duration;

use ace_backends::onnx::model::{OnnxModel, TensorData};
use ace_backends::onnx::sam_geometry::{Placement, Resize};
use ace_backends::onnx::{
    MaskSelection, OnnxPolicy, OnnxPolicyConfig, OnnxSamConfig, OnnxSamGrounder, SAM_PIXEL_MEAN,
    SAM_PIXEL_STD, runtime,
};
use ace_core::{
    ArmInfo, BuildContext, Camera, ErrorKind, Frame, GoalMask, GroundQuery, Grounder, JointState,
    PixelPoint, PolicyInput, Registry, Slot, SlotConfig, VaPolicy,
};
use ace_testkit::{FakeCamera, FakeWorld, behavior};

const TOL: f32 = 1e-5;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx")
}

fn manifest() -> serde_json::Value {
    let text = std::fs::read_to_string(dir().join("manifest.json")).expect("manifest.json");
    serde_json::from_str(&text).expect("manifest.json is JSON")
}

/// A fixture tensor: its shape and raw little-endian bytes.
fn raw(name: &str) -> (Vec<usize>, Vec<u8>) {
    let m = manifest();
    let t = &m["tensors"][name];
    let file = t["file"]
        .as_str()
        .unwrap_or_else(|| panic!("no tensor {name} in the manifest"));
    let shape = t["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap() as usize)
        .collect();
    (shape, std::fs::read(dir().join(file)).unwrap())
}

fn f32s(name: &str) -> TensorData {
    let (shape, bytes) = raw(name);
    let data: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>(), "{name}");
    TensorData::new(shape, data)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn assert_close(what: &str, got: &TensorData, want: &TensorData) {
    assert_eq!(got.shape, want.shape, "{what}: shape");
    let d = max_abs_diff(&got.data, &want.data);
    println!("{what}: max abs diff {d:e} over {} values", got.data.len());
    assert!(d <= TOL, "{what}: max abs diff {d} > {TOL}");
}

fn model(file: &str) -> OnnxModel {
    let rt = runtime::runtime(None).expect("ONNX Runtime (run tools/setup-onnxruntime.sh)");
    OnnxModel::load(&rt, &dir().join(file), 1, "test model").expect("load")
}

/// The fixture's 80x60 frame as a camera frame.
async fn sam_frame(sequence: u64) -> Frame {
    let (shape, bytes) = raw("sam_frame_rgb");
    assert_eq!(shape, [60, 80, 3]);
    let mut frame = FakeCamera::new(FakeWorld::new(80, 60))
        .capture()
        .await
        .unwrap();
    let pixels: &mut [u8] = frame.rgb.as_mut().unwrap();
    pixels.copy_from_slice(&bytes);
    frame.sequence = sequence;
    frame
}

/// The SO-101's joint layout (5 joints + gripper), from the test kit's recording arm.
fn so101() -> ArmInfo {
    ace_core::Arm::info(&ace_testkit::RecordingArm::new(None))
}

fn policy_mask() -> GoalMask {
    let (shape, gray) = raw("policy_mask_gray");
    GoalMask::from_gray(shape[1] as u32, shape[0] as u32, gray).unwrap()
}

fn policy_joints() -> JointState {
    let m = manifest();
    JointState {
        positions: m["policy"]["joints_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect(),
        gripper: m["policy"]["gripper"].as_f64(),
        velocities: None,
        timestamp: Duration::ZERO,
    }
}

fn ctx() -> BuildContext {
    BuildContext::new(dir(), 0)
}

fn slot(slot: Slot, kind: &str, toml_text: &str) -> SlotConfig {
    SlotConfig::new(slot, kind, toml::from_str(toml_text).unwrap())
}

fn registry() -> Registry {
    let mut r = Registry::new();
    ace_backends::onnx::register(&mut r);
    r
}

// ---------------------------------------------------------------------------------------------
// Parity of the raw models

#[test]
fn policy_model_matches_python_onnxruntime() {
    let mut m = model("policy.onnx");
    let out = m
        .run(
            vec![
                ("mask", f32s("policy_mask")),
                ("state", f32s("policy_state")),
            ],
            &["actions"],
        )
        .unwrap();
    assert_close("policy actions", &out[0], &f32s("policy_actions"));
}

#[test]
fn sam_models_match_python_onnxruntime() {
    let mut enc = model("sam_encoder.onnx");
    let emb = enc
        .run(vec![("image", f32s("sam_image"))], &["image_embeddings"])
        .unwrap()
        .remove(0);
    assert_close("sam image_embeddings", &emb, &f32s("sam_embeddings"));
    let mut dec = model("sam_decoder.onnx");
    for click in ["a", "b"] {
        let out = dec
            .run(
                vec![
                    ("image_embeddings", f32s("sam_embeddings")),
                    ("point_coords", f32s(&format!("sam_{click}_point_coords"))),
                    ("point_labels", f32s(&format!("sam_{click}_point_labels"))),
                    (
                        "mask_input",
                        TensorData::new([1, 1, 32, 32], vec![0.0; 1024]),
                    ),
                    ("has_mask_input", TensorData::new([1], vec![0.0])),
                    ("orig_im_size", TensorData::new([2], vec![60.0, 80.0])),
                ],
                &["masks", "iou_predictions"],
            )
            .unwrap();
        assert_close(
            &format!("sam masks ({click})"),
            &out[0],
            &f32s(&format!("sam_{click}_masks")),
        );
        assert_close(
            &format!("sam iou ({click})"),
            &out[1],
            &f32s(&format!("sam_{click}_iou")),
        );
    }
}

#[tokio::test]
async fn sam_preprocessing_matches_python() {
    let frame = sam_frame(1).await;
    let p = Placement::new((80, 60), (64, 64), Resize::LongestSide);
    assert_eq!(p.resized, (64, 48));
    let image = TensorData::new(
        [1, 3, 64, 64],
        p.image(frame.colour().unwrap(), SAM_PIXEL_MEAN, SAM_PIXEL_STD),
    );
    assert_close("sam encoder input", &image, &f32s("sam_image"));
}

#[test]
fn the_models_signatures_are_read() {
    let m = model("sam_decoder.onnx");
    let coords = m.input("point_coords").unwrap();
    assert_eq!(coords.shape, [1, -1, 2]);
    assert_eq!(coords.to_string(), "point_coords f32[1,?,2]");
    assert!(coords.is_f32() && coords.static_shape().is_none());
    assert_eq!(
        m.output("masks").unwrap().static_shape(),
        Some(vec![1, 3, 64, 64])
    );
}

// ---------------------------------------------------------------------------------------------
// The backends through their traits

#[tokio::test]
async fn onnx_policy_acts_like_python_in_radians() {
    let mut policy = registry()
        .build_policy(
            &slot(
                Slot::Policy,
                "onnx",
                "model = \"policy.onnx\"\nn_action_steps = 5\nmax_steps = 12",
            ),
            &ctx(),
        )
        .unwrap();
    assert_eq!(policy.info().kind, "onnx");
    let frame = sam_frame(1).await;
    let (joints, mask, arm) = (policy_joints(), policy_mask(), so101());
    let input = PolicyInput::new(&frame, &joints, &mask, &arm);
    let chunks = behavior::policy(policy.as_mut(), &input, 10).await;
    // 12 steps in chunks of 5: 5, 5, 2 and done.
    let lens: Vec<usize> = chunks.iter().map(|c| c.actions.len()).collect();
    assert_eq!(lens, [5, 5, 2]);
    assert!(chunks[2].done_hint && !chunks[0].done_hint);
    assert_eq!(chunks[0].dt, Duration::from_millis(33));
    // The model's chunk is in degrees and gripper 0..100; the commands are radians and 0..1.
    let want = f32s("policy_actions");
    let mut worst = 0f64;
    for (t, cmd) in chunks[0].actions.iter().enumerate() {
        let row = &want.data[t * 6..t * 6 + 6];
        for (j, q) in cmd.positions.iter().enumerate() {
            worst = worst.max((q - f64::from(row[j]).to_radians()).abs());
        }
        let g = (f64::from(row[5]) / 100.0).clamp(0.0, 1.0);
        worst = worst.max((cmd.gripper.unwrap() - g).abs());
    }
    println!("policy commands vs python (converted): max abs diff {worst:e}");
    assert!(worst < 1e-6, "max abs diff {worst}");
}

#[tokio::test]
async fn onnx_sam_click_matches_the_python_decoder_thresholded() {
    let mut cfg = OnnxSamConfig::new(
        dir().join("sam_encoder.onnx"),
        dir().join("sam_decoder.onnx"),
    );
    cfg.threads = 1;
    // The Python reference keeps the masks holding the click (the fixture's decoder has
    // three tokens, not SAM's four; SAM's own rule is tested on the official export).
    cfg.mask_selection = MaskSelection::MostClicks;
    let sam = OnnxSamGrounder::new(cfg).unwrap();
    assert!(sam.info().has(ace_core::Capability::PointPrompts));
    let frame = sam_frame(7).await;
    let m = manifest();
    let mut tops = Vec::new();
    for click in ["a", "b"] {
        let c = &m["sam"]["clicks"][click];
        let point = c["point"].as_array().unwrap();
        let query = GroundQuery::new("the red block", ace_core::TargetKind::Object)
            .with_points(vec![PixelPoint::new(
                point[0].as_f64().unwrap() as f32,
                point[1].as_f64().unwrap() as f32,
            )])
            .with_object_id("block");
        let cands = sam.segment(&frame, &query).await.unwrap();
        let scores = c["scores"].as_array().unwrap();
        assert_eq!(cands.len(), scores.len(), "click {click}: candidates");
        for (rank, cand) in cands.iter().enumerate() {
            assert_eq!(cand.mask.size(), frame.size(), "frame-sized mask");
            assert_eq!(cand.object_id.as_deref(), Some("block"));
            let want_score = scores[rank].as_f64().unwrap() as f32;
            assert!(
                (cand.score - want_score).abs() <= TOL,
                "click {click} rank {rank}: score {} vs {want_score}",
                cand.score
            );
            let (_, want) = raw(&format!("sam_{click}_frame_mask_{rank}"));
            let got: Vec<u8> = cand
                .mask
                .as_bytes()
                .iter()
                .map(|&b| u8::from(b != 0))
                .collect();
            let differ = got.iter().zip(&want).filter(|(a, b)| a != b).count();
            println!(
                "click {click} rank {rank}: area {} px, {differ} px differ from python",
                cand.mask.area()
            );
            assert_eq!(
                differ, 0,
                "click {click} rank {rank}: mask differs from python's"
            );
        }
        assert!(cands.windows(2).all(|w| w[0].score >= w[1].score));
        tops.push(cands[0].mask.clone());
    }
    assert_ne!(tops[0], tops[1], "the mask must follow the click");
    assert!(tops[0].iou(&tops[1]).unwrap() < 0.1);
    assert_eq!(
        sam.encoder_runs(),
        1,
        "two clicks on one frame encode it once"
    );
    // The embedding belongs to the image, not to the camera's numbering: the same pixels
    // under a new sequence number reuse it, other pixels under the same number do not.
    let renumbered = sam_frame(8).await;
    let q = GroundQuery::new("", ace_core::TargetKind::Object)
        .with_points(vec![PixelPoint::new(26.0, 24.0)]);
    let again = sam.segment(&renumbered, &q).await.unwrap();
    assert_eq!(sam.encoder_runs(), 1, "the same image is not encoded again");
    assert_eq!(again[0].mask, tops[0], "same image, same click, same mask");
    let mut other = sam_frame(7).await;
    for p in other.rgb.as_mut().unwrap().pixels_mut() {
        p.0 = [255 - p.0[0], p.0[2], p.0[1]];
    }
    let moved = sam.segment(&other, &q).await.unwrap();
    assert_eq!(
        sam.encoder_runs(),
        2,
        "a different image under the same camera and sequence is encoded"
    );
    let mut fresh_cfg = OnnxSamConfig::new(
        dir().join("sam_encoder.onnx"),
        dir().join("sam_decoder.onnx"),
    );
    fresh_cfg.threads = 1;
    fresh_cfg.mask_selection = MaskSelection::MostClicks;
    let fresh = OnnxSamGrounder::new(fresh_cfg).unwrap();
    let want = fresh.segment(&other, &q).await.unwrap();
    let masks = |c: &[ace_core::Candidate]| c.iter().map(|c| c.mask.clone()).collect::<Vec<_>>();
    assert_eq!(
        masks(&moved),
        masks(&want),
        "what a grounder without a cache answers"
    );
}

// ---------------------------------------------------------------------------------------------
// Bad input

#[tokio::test]
async fn a_missing_model_file_is_named() {
    let mut p = OnnxPolicy::new(OnnxPolicyConfig::new(dir().join("no-such-policy.onnx"))).unwrap();
    let e = p.load().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    assert!(e.to_string().contains("no-such-policy.onnx"), "{e}");
    // The same through act.
    let frame = sam_frame(1).await;
    let (joints, mask, arm) = (policy_joints(), policy_mask(), so101());
    let e = p
        .act(&PolicyInput::new(&frame, &joints, &mask, &arm))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("no-such-policy.onnx"), "{e}");
    let sam = OnnxSamGrounder::new(OnnxSamConfig::new(
        dir().join("sam_encoder.onnx"),
        "missing-decoder.onnx",
    ))
    .unwrap();
    let e = sam.load().await.unwrap_err();
    assert!(e.to_string().contains("missing-decoder.onnx"), "{e}");
    // The engine's call, before anything moves.
    let e = sam.connect().await.unwrap_err();
    assert!(e.to_string().contains("missing-decoder.onnx"), "{e}");
}

#[test]
fn a_configured_name_the_model_lacks_lists_its_inputs_and_outputs() {
    let mut cfg = OnnxPolicyConfig::new(dir().join("policy.onnx"));
    cfg.mask_input = "goal_mask".into();
    let e = OnnxPolicy::new(cfg)
        .unwrap()
        .load()
        .unwrap_err()
        .to_string();
    assert!(e.contains("no input `goal_mask` (mask_input)"), "{e}");
    assert!(e.contains("mask f32[1,3,32,32], state f32[1,6]"), "{e}");
    let mut cfg = OnnxPolicyConfig::new(dir().join("policy.onnx"));
    cfg.actions_output = "action".into();
    let e = OnnxPolicy::new(cfg)
        .unwrap()
        .load()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no output `action`") && e.contains("actions f32[1,8,6]"),
        "{e}"
    );
    // A size the model fixes differently.
    let mut cfg = OnnxPolicyConfig::new(dir().join("policy.onnx"));
    cfg.mask_height = Some(24);
    let e = OnnxPolicy::new(cfg)
        .unwrap()
        .load()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`mask_height` = 24 but the model's input `mask f32[1,3,32,32]` has 32"),
        "{e}"
    );
    // A model input the backend would not feed.
    let mut cfg = OnnxPolicyConfig::new(dir().join("policy.onnx"));
    cfg.state_input = None;
    let e = OnnxPolicy::new(cfg)
        .unwrap()
        .load()
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not feed: state f32[1,6]"), "{e}");
    // A model whose output is not an action chunk.
    let mut cfg = OnnxPolicyConfig::new(dir().join("sam_encoder.onnx"));
    cfg.mask_input = "image".into();
    cfg.state_input = None;
    cfg.actions_output = "image_embeddings".into();
    let e = OnnxPolicy::new(cfg)
        .unwrap()
        .load()
        .unwrap_err()
        .to_string();
    assert!(e.contains("must be [1, steps, action]"), "{e}");
    // SAM: the decoder given as the encoder.
    let mut cfg = OnnxSamConfig::new(
        dir().join("sam_decoder.onnx"),
        dir().join("sam_decoder.onnx"),
    );
    cfg.threads = 1;
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let e = rt
        .block_on(OnnxSamGrounder::new(cfg).unwrap().load())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no input `image` (encoder_input)") && e.contains("point_coords f32[1,?,2]"),
        "{e}"
    );
}

#[tokio::test]
async fn a_wrong_state_or_a_nan_is_a_clear_error() {
    let mut p = OnnxPolicy::new(OnnxPolicyConfig::new(dir().join("policy.onnx"))).unwrap();
    let frame = sam_frame(1).await;
    let (mask, arm) = (policy_mask(), so101());
    let mut joints = policy_joints();
    joints.gripper = None;
    let e = p
        .act(&PolicyInput::new(&frame, &joints, &mask, &arm))
        .await
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("takes a state of 6 values; this arm gives 5"),
        "{e}"
    );
    let mut joints = policy_joints();
    joints.positions[0] = f64::NAN;
    let e = p
        .act(&PolicyInput::new(&frame, &joints, &mask, &arm))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    assert!(e.to_string().contains("policy.onnx"), "{e}");
}

#[tokio::test]
async fn onnx_sam_without_points_is_unsupported() {
    let g = registry()
        .build_grounder(
            &slot(
                Slot::Grounder,
                "onnx-sam",
                "encoder = \"sam_encoder.onnx\"\ndecoder = \"sam_decoder.onnx\"",
            ),
            &ctx(),
        )
        .unwrap();
    let frame = sam_frame(1).await;
    let e = g
        .segment(
            &frame,
            &GroundQuery::new("the red block", ace_core::TargetKind::Object),
        )
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.to_string().contains("point prompts"), "{e}");
}

#[tokio::test]
async fn a_missing_runtime_library_is_an_error_not_a_panic() {
    let missing = "/nonexistent/onnxruntime/libonnxruntime.so.1.31.1";
    let mut p = registry()
        .build_policy(
            &slot(
                Slot::Policy,
                "onnx",
                &format!("model = \"policy.onnx\"\nruntime_library = \"{missing}\""),
            ),
            &ctx(),
        )
        .unwrap();
    let frame = sam_frame(1).await;
    let (joints, mask, arm) = (policy_joints(), policy_mask(), so101());
    let e = p
        .act(&PolicyInput::new(&frame, &joints, &mask, &arm))
        .await
        .unwrap_err();
    let s = e.to_string();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid, "{s}");
    assert!(
        s.contains(missing) && s.contains("cargo xtask setup"),
        "{s}"
    );
    let g = registry()
        .build_grounder(
            &slot(
                Slot::Grounder,
                "onnx-sam",
                &format!("encoder = \"sam_encoder.onnx\"\ndecoder = \"sam_decoder.onnx\"\nruntime_library = \"{missing}\""),
            ),
            &ctx(),
        )
        .unwrap();
    let q = GroundQuery::new("", ace_core::TargetKind::Object)
        .with_points(vec![PixelPoint::new(1.0, 1.0)]);
    let e = g.segment(&frame, &q).await.unwrap_err();
    assert!(e.to_string().contains(missing), "{e}");
}

#[test]
fn unknown_keys_are_config_errors() {
    let Err(e) = registry().build_policy(
        &slot(Slot::Policy, "onnx", "model = \"policy.onnx\"\nchunk = 3"),
        &ctx(),
    ) else {
        panic!("an unknown key must be refused");
    };
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    assert!(e.to_string().contains("chunk"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// SAM's resize, against Pillow's

#[path = "support/pattern.rs"]
mod pattern;
use pattern::resize_pattern;

#[test]
fn sam_resize_gives_pillows_bytes_up_and_down() {
    let text = std::fs::read_to_string(dir().join("sam_resize.json")).unwrap();
    let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
    for case in reference["cases"].as_array().unwrap() {
        let size = |k: &str| {
            let v = case[k].as_array().unwrap();
            (v[0].as_u64().unwrap() as u32, v[1].as_u64().unwrap() as u32)
        };
        let ((w, h), (nw, nh)) = (size("input"), size("output"));
        let p = Placement::new((w as usize, h as usize), (1024, 1024), Resize::LongestSide);
        assert_eq!(p.resized, (nw as usize, nh as usize), "SAM's target size");
        let out = ace_backends::onnx::sam_resize::resize_bilinear(
            &resize_pattern(w, h),
            nw as usize,
            nh as usize,
        );
        let sums = |k: &str| -> Vec<u64> {
            case[k]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect()
        };
        let (nw, nh) = (nw as usize, nh as usize);
        let rows: Vec<u64> = (0..nh)
            .map(|y| {
                out[y * nw * 3..(y + 1) * nw * 3]
                    .iter()
                    .map(|&b| u64::from(b))
                    .sum()
            })
            .collect();
        let cols: Vec<u64> = (0..nw)
            .map(|x| {
                (0..nh)
                    .map(|y| {
                        (0..3)
                            .map(|c| u64::from(out[(y * nw + x) * 3 + c]))
                            .sum::<u64>()
                    })
                    .sum()
            })
            .collect();
        let bad_rows: Vec<usize> = (0..nh)
            .filter(|&y| rows[y] != sums("row_sums")[y])
            .collect();
        let bad_cols: Vec<usize> = (0..nw)
            .filter(|&x| cols[x] != sums("col_sums")[x])
            .collect();
        println!(
            "{w}x{h} -> {nw}x{nh}: {} rows, {} columns differ from Pillow",
            bad_rows.len(),
            bad_cols.len()
        );
        assert!(
            bad_rows.is_empty() && bad_cols.is_empty(),
            "{w}x{h} -> {nw}x{nh}: rows {:?}… and columns {:?}… differ from Pillow",
            &bad_rows[..bad_rows.len().min(5)],
            &bad_cols[..bad_cols.len().min(5)]
        );
    }
}
