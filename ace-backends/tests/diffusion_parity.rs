//! The candle Diffusion Policy against LeRobot 0.6.1 itself.
//!
//! Fixtures come from `tools/lerobot/make_diffusion_fixtures.py`: three small checkpoints saved
//! by LeRobot (GroupNorm with one mask camera and a crop; BatchNorm with two cameras and sample
//! prediction; one encoder shared by two cameras with linear betas, no clipping and bias-only
//! FiLM; torchvision's antialiased resize followed by a crop from `crop_ratio`), and what LeRobot's `select_action` returned over 10 control steps with fixed noise,
//! for DDIM-10 and DDPM-100. The weights are regenerated from the manifest's rule.
#![cfg(feature = "candle")]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ace_backends::diffusion::{
    DiffusionPolicy, Engine, LoadOptions, Noise, Observation, SchedulerKind, fixtures,
};
use candle_core::{Device, IndexOp, Tensor};

const TOL: f32 = 1e-4;

fn fixture_dir(variant: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/diffusion")
        .join(variant)
}

/// A copy of the committed checkpoint with `model.safetensors` regenerated.
fn checkpoint(variant: &str) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    fixtures::materialize(&fixture_dir(variant), tmp.path()).unwrap();
    tmp
}

fn recorded(dir: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(dir.join("fixture.safetensors"), &Device::Cpu).unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    fixtures::max_abs_diff(a, b).unwrap()
}

/// Observation `t` as a camera would give it: uint8 HWC → CHW in [0, 1].
fn observation(rec: &HashMap<String, Tensor>, policy: &DiffusionPolicy, t: usize) -> Observation {
    let images = policy
        .image_features()
        .iter()
        .map(|(name, _)| {
            let hwc = rec[name].i(t).unwrap();
            let chw = hwc
                .permute((2, 0, 1))
                .unwrap()
                .to_dtype(candle_core::DType::F32)
                .unwrap();
            ((chw / 255.0).unwrap())
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect();
    let state = rec["observation.state"]
        .i(t)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    Observation { images, state }
}

/// Ten control steps through both queues, as LeRobot ran them: noise `k` for the k-th
/// inference, which happens on every `n_action_steps`-th call. Returns the normalised actions
/// (LeRobot's `select_action`) or the raw ones (after its postprocessor).
fn run(
    policy: &mut DiffusionPolicy,
    rec: &HashMap<String, Tensor>,
    ddpm: bool,
    raw: bool,
) -> Tensor {
    let steps = rec["observation.state"].dim(0).unwrap();
    let n_action = policy.config().n_action_steps;
    let mut rows = Vec::new();
    policy.reset();
    for t in 0..steps {
        let obs = observation(rec, policy, t);
        let k = t / n_action;
        let noise = (t % n_action == 0).then(|| Noise {
            init: rec["init_noise"].i(k).unwrap(),
            steps: ddpm.then(|| rec["ddpm_step_noise"].i(k).unwrap()),
        });
        let a = if raw {
            policy.select_action(&obs, noise.as_ref())
        } else {
            policy.select_action_normalized(&obs, noise.as_ref())
        }
        .unwrap();
        rows.push(Tensor::new(a.as_slice(), &Device::Cpu).unwrap());
    }
    Tensor::stack(&rows, 0).unwrap()
}

/// The encoder's input batch as LeRobot hooks saw it: one camera's steps, or with a shared
/// encoder every (step, camera) image.
fn encoder_batch(policy: &DiffusionPolicy) -> Tensor {
    if policy.config().use_separate_rgb_encoder_per_camera {
        return policy.queued_images(0).unwrap();
    }
    let cams: Vec<Tensor> = (0..policy.image_features().len())
        .map(|c| policy.queued_images(c).unwrap())
        .collect();
    let mut rows = Vec::new();
    for s in 0..cams[0].dim(0).unwrap() {
        for cam in &cams {
            rows.push(cam.i(s..s + 1).unwrap());
        }
    }
    Tensor::cat(&rows, 0).unwrap()
}

fn check_variant(variant: &str) {
    let dir = checkpoint(variant);
    check(variant, dir.path(), &Engine::Candle);
}

/// Every recorded intermediate and action of `dir`'s checkpoint run on `engine` (the
/// backbone's and the keypoints' only where candle exposes them).
fn check(variant: &str, dir: &Path, engine: &Engine) {
    let rec = recorded(dir);
    for (tag, kind, steps) in [
        ("ddim10", SchedulerKind::Ddim, 10),
        ("ddpm100", SchedulerKind::Ddpm, 100),
    ] {
        let opts = LoadOptions {
            scheduler: Some(kind),
            inference_steps: Some(steps),
            engine: engine.clone(),
            ..LoadOptions::default()
        };
        let mut policy = DiffusionPolicy::load(dir, &opts).unwrap();

        // intermediates of the first inference
        policy.reset();
        policy
            .push_observation(&observation(&rec, &policy, 0))
            .unwrap();
        let images = encoder_batch(&policy);
        // the encoder's stages, where the engine exposes them (candle)
        let stages = policy.candle_encoder(0).map(|enc| {
            (
                max_abs_diff(
                    &enc.backbone_features(&images).unwrap(),
                    &rec[&format!("{tag}_enc_backbone_out")],
                ),
                max_abs_diff(
                    &enc.keypoints(&images).unwrap(),
                    &rec[&format!("{tag}_enc_spatial_softmax_out")],
                ),
            )
        });
        let d_enc = max_abs_diff(
            &policy.encode(0, &images).unwrap(),
            &rec[&format!("{tag}_enc_out")],
        );
        let cond = policy.global_condition().unwrap();
        let d_cond = max_abs_diff(&cond, &rec[&format!("{tag}_global_cond")]);
        let first_t = if kind == SchedulerKind::Ddim { 90 } else { 99 };
        let unet_in = &rec[&format!("{tag}_unet_first_in")];
        let d_unet = max_abs_diff(
            &policy.denoise(unet_in, first_t, &cond).unwrap(),
            &rec[&format!("{tag}_unet_first_out")],
        );

        let ddpm = kind == SchedulerKind::Ddpm;
        let normalized = run(&mut policy, &rec, ddpm, false);
        let d_norm = max_abs_diff(&normalized, &rec[&format!("{tag}_actions_normalized")]);
        // in degrees through the postprocessor: 1e-4 normalised is up to 1.25e-2 degrees for
        // these ranges (at most 250 degrees wide)
        let raw = run(&mut policy, &rec, ddpm, true);
        let d_raw = max_abs_diff(&raw, &rec[&format!("{tag}_actions")]);
        eprintln!(
            "{variant} {tag} ({}): backbone, keypoints {} encoder {d_enc:.2e} \
             cond {d_cond:.2e} unet {d_unet:.2e} actions {d_norm:.2e} (normalised) {d_raw:.2e} (degrees)",
            engine.name(),
            stages.map_or("n/a".into(), |(b, k)| format!("{b:.2e}, {k:.2e}"))
        );
        let (d_backbone, d_kp) = stages.unwrap_or_default();
        assert!(d_backbone < TOL && d_kp < TOL && d_enc < TOL && d_cond < TOL && d_unet < TOL);
        assert!(
            d_norm <= TOL,
            "{variant} {tag}: the chunk differs by {d_norm}"
        );
        assert!(
            d_raw <= TOL * 125.0,
            "{variant} {tag}: raw actions differ by {d_raw}"
        );
    }
}

#[test]
fn groupnorm_mask_camera_with_crop_matches_lerobot() {
    check_variant("gn1");
}

#[test]
fn batchnorm_two_cameras_sample_prediction_matches_lerobot() {
    check_variant("bn2");
}

#[test]
fn resize_then_crop_ratio_matches_lerobot() {
    check_variant("resize");
}

#[test]
fn shared_encoder_linear_betas_unclipped_matches_lerobot() {
    check_variant("shared");
}

/// The four checkpoints exported by `tools/lerobot/export_diffusion_onnx.py` (in LeRobot's
/// venv, from the regenerated weights) and run by ONNX Runtime: the same encoder features,
/// conditioning, UNet output and actions as LeRobot's torch; and the refusals a lab would hit.
#[cfg(feature = "onnx")]
#[test]
fn onnx_exports_of_every_variant_match_lerobot() {
    use ace_backends::diffusion::OnnxEngine;
    let Some(python) = ace_testkit::lerobot_python() else {
        eprintln!(
            "skipped: no LeRobot venv at .lerobot-venv; `cargo xtask setup` (tools/setup-lerobot.sh) makes it"
        );
        return;
    };
    let variants = ["gn1", "bn2", "shared", "resize"];
    let dirs: Vec<tempfile::TempDir> = variants.iter().map(|v| checkpoint(v)).collect();
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/lerobot/export_diffusion_onnx.py");
    let out = std::process::Command::new(python)
        .arg(script)
        .args(dirs.iter().map(|d| d.path()))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the exporter failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let engine = Engine::Onnx(OnnxEngine {
        threads: 1,
        ..OnnxEngine::default()
    });
    for (variant, dir) in variants.iter().zip(&dirs) {
        check(variant, dir.path(), &engine);
    }

    // No export where the engine looks: the error says how to make one.
    let gn1 = dirs[0].path();
    let elsewhere = Engine::Onnx(OnnxEngine {
        dir: Some(gn1.join("no-such-export")),
        ..OnnxEngine::default()
    });
    let opts = |engine: &Engine| LoadOptions {
        engine: engine.clone(),
        ..LoadOptions::default()
    };
    let e = DiffusionPolicy::load(gn1, &opts(&elsewhere))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no-such-export/export.json") && e.contains("export_diffusion_onnx.py"),
        "{e}"
    );

    // Retrained weights under an old export: refused, not run with the old graphs.
    let weights = gn1.join("model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&weights, bytes).unwrap();
    let e = DiffusionPolicy::load(gn1, &opts(&engine))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("export.json") && e.contains("exported from a model.safetensors"),
        "{e}"
    );
}
