//! `[policy] kind = "diffusion"` through ACE's `VaPolicy` contract, and the errors a bad
//! checkpoint gives. Checkpoints are the parity fixtures (tests/fixtures/diffusion).
#![cfg(feature = "candle")]

use std::path::{Path, PathBuf};
use std::time::Duration;

use ace_backends::diffusion::{DiffusionPolicy, LoadOptions, Observation, SchedulerKind, fixtures};
use ace_backends::policy_io::{self, Units};
use ace_core::{
    ArmInfo, BinaryMask, BuildContext, Camera, ErrorKind, GoalMask, JointState, PolicyInput,
    Registry, Slot, SlotConfig,
};
use ace_testkit::{FakeCamera, FakeWorld, behavior};

fn checkpoint(variant: &str) -> tempfile::TempDir {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/diffusion")
        .join(variant);
    let tmp = tempfile::tempdir().unwrap();
    fixtures::materialize(&src, tmp.path()).unwrap();
    tmp
}

/// The SO-101's joint layout (5 joints + gripper), from the test kit's recording arm.
fn so101() -> ArmInfo {
    ace_core::Arm::info(&ace_testkit::RecordingArm::new(None))
}

fn joints() -> JointState {
    JointState {
        positions: vec![0.1, -0.4, 0.7, 0.2, -0.1],
        gripper: Some(0.6),
        velocities: None,
        timestamp: Duration::ZERO,
    }
}

fn mask() -> GoalMask {
    let pick = BinaryMask::from_fn(80, 60, |x, y| {
        (10..20).contains(&x) && (30..40).contains(&y)
    });
    let place = BinaryMask::from_fn(80, 60, |x, y| {
        (50..70).contains(&x) && (10..25).contains(&y)
    });
    GoalMask::from_regions(&pick, &place).unwrap()
}

fn build(dir: &Path, extra: &str) -> ace_core::Result<Box<dyn ace_core::VaPolicy>> {
    let mut r = Registry::new();
    ace_backends::diffusion::register(&mut r);
    let text = format!("checkpoint = {:?}\n{extra}", dir.display().to_string());
    let cfg = SlotConfig::new(Slot::Policy, "diffusion", toml::from_str(&text).unwrap());
    r.build_policy(&cfg, &BuildContext::new(PathBuf::from("."), 3))
}

fn build_err(dir: &Path, extra: &str) -> String {
    match build(dir, extra) {
        Ok(_) => panic!("`{extra}` was accepted"),
        Err(e) => e.to_string(),
    }
}

fn load_err(dir: &Path) -> String {
    let e = DiffusionPolicy::load(dir, &LoadOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid, "{e}");
    e.to_string()
}

#[tokio::test]
async fn the_mask_policy_keeps_the_va_policy_contract_in_radians() {
    let dir = checkpoint("gn1");
    let mut policy = build(
        dir.path(),
        "scheduler = \"DDIM\"\ninference_steps = 10\nmax_actions = 20\ndt_ms = 50",
    )
    .unwrap();
    assert_eq!(policy.info().kind, "diffusion");
    let frame = FakeCamera::new(FakeWorld::new(80, 60))
        .capture()
        .await
        .unwrap();
    let (joints, mask, arm) = (joints(), mask(), so101());
    let input = PolicyInput::new(&frame, &joints, &mask, &arm);
    let chunks = behavior::policy(policy.as_mut(), &input, 10).await;
    // n_action_steps = 8; 20 executed actions: 8, 8, 4 and done
    let lens: Vec<usize> = chunks.iter().map(|c| c.actions.len()).collect();
    assert_eq!(lens, [8, 8, 4]);
    assert!(chunks[2].done_hint && !chunks[1].done_hint);
    assert_eq!(chunks[0].dt, Duration::from_millis(50));

    // The same observation straight into the model, in LeRobot's units, with the same seed:
    // the adapter's first chunk is that chunk in radians and a 0..1 gripper.
    let opts = LoadOptions {
        scheduler: Some(SchedulerKind::Ddim),
        inference_steps: Some(10),
        seed: 3,
        ..LoadOptions::default()
    };
    let mut direct = DiffusionPolicy::load(dir.path(), &opts).unwrap();
    let obs = Observation {
        images: vec![policy_io::mask_image(&mask, 3, 64, 64)],
        state: policy_io::state_vector(&joints, Units::Lerobot),
    };
    assert!(
        (obs.state[0] - 0.1f32.to_degrees()).abs() < 1e-4 && (obs.state[5] - 60.0).abs() < 1e-4
    );
    let rows = direct.predict_chunk(&obs, None).unwrap();
    for (cmd, row) in chunks[0].actions.iter().zip(&rows) {
        for (q, deg) in cmd.positions.iter().zip(row) {
            assert!(
                (q - f64::from(*deg).to_radians()).abs() < 1e-5,
                "{q} vs {deg}°"
            );
        }
        let g = (f64::from(row[5]) / 100.0).clamp(0.0, 1.0);
        assert!((cmd.gripper.unwrap() - g).abs() < 1e-6);
    }
}

#[test]
fn a_missing_weight_is_named() {
    let dir = checkpoint("gn1");
    let file = dir.path().join("model.safetensors");
    let mut t = candle_core::safetensors::load(&file, &candle_core::Device::Cpu).unwrap();
    t.remove("diffusion.unet.mid_modules.1.conv2.block.1.weight")
        .unwrap();
    candle_core::safetensors::save(&t, &file).unwrap();
    let e = load_err(dir.path());
    assert!(
        e.contains("model.safetensors")
            && e.contains("key `diffusion.unet.mid_modules.1.conv2.block.1.weight` is missing"),
        "{e}"
    );
}

fn edit_config(dir: &Path, from: &str, to: &str) {
    let p = dir.join("config.json");
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains(from), "{from} not in config.json");
    std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn a_weight_of_the_wrong_shape_names_both_shapes() {
    let dir = checkpoint("gn1");
    edit_config(
        dir.path(),
        "\"spatial_softmax_num_keypoints\": 16",
        "\"spatial_softmax_num_keypoints\": 8",
    );
    let e = load_err(dir.path());
    assert!(
        e.contains("key `diffusion.rgb_encoder.0.pool.nets.weight` has shape [16, 512, 1, 1]; the config needs [8, 512, 1, 1]"),
        "{e}"
    );
}

#[test]
fn unsupported_options_are_named() {
    let dir = checkpoint("gn1");
    edit_config(
        dir.path(),
        "\"vision_backbone\": \"resnet18\"",
        "\"vision_backbone\": \"resnet34\"",
    );
    let e = load_err(dir.path());
    assert!(
        e.contains("config.json")
            && e.contains("key `vision_backbone`: `resnet34` is not supported"),
        "{e}"
    );

    let dir = checkpoint("gn1");
    edit_config(dir.path(), "\"crop_ratio\": 1.0", "\"crop_ratio\": 1.5");
    let e = load_err(dir.path());
    assert!(e.contains("key `crop_ratio`: 1.5 is not in (0, 1]"), "{e}");

    let dir = checkpoint("gn1");
    edit_config(
        dir.path(),
        "\"noise_scheduler_type\": \"DDPM\"",
        "\"noise_scheduler_type\": \"PNDM\"",
    );
    let e = load_err(dir.path());
    assert!(
        e.contains("key `noise_scheduler_type`") && e.contains("PNDM"),
        "{e}"
    );

    let dir = checkpoint("gn1");
    edit_config(dir.path(), "\"type\": \"diffusion\"", "\"type\": \"act\"");
    assert!(load_err(dir.path()).contains("this is a `act` policy"));
}

#[test]
fn a_missing_processor_file_is_named() {
    let dir = checkpoint("bn2");
    std::fs::remove_file(
        dir.path()
            .join("policy_postprocessor_step_0_unnormalizer_processor.safetensors"),
    )
    .unwrap();
    let e = load_err(dir.path());
    assert!(
        e.contains("missing processor file")
            && e.contains("policy_postprocessor_step_0_unnormalizer_processor.safetensors"),
        "{e}"
    );

    let dir = checkpoint("bn2");
    std::fs::remove_file(dir.path().join("policy_preprocessor.json")).unwrap();
    let e = load_err(dir.path());
    assert!(
        e.contains("missing processor file") && e.contains("policy_preprocessor.json"),
        "{e}"
    );
}

#[test]
fn a_statistic_of_the_wrong_size_is_named() {
    let dir = checkpoint("gn1");
    let file = dir
        .path()
        .join("policy_preprocessor_step_3_normalizer_processor.safetensors");
    let mut t = candle_core::safetensors::load(&file, &candle_core::Device::Cpu).unwrap();
    t.insert(
        "observation.state.min".into(),
        candle_core::Tensor::zeros(4, candle_core::DType::F32, &candle_core::Device::Cpu).unwrap(),
    );
    candle_core::safetensors::save(&t, &file).unwrap();
    let e = load_err(dir.path());
    assert!(
        e.contains("key `observation.state.min` has shape [4]; expected 6 values"),
        "{e}"
    );
}

#[test]
fn config_keys_and_devices_are_checked() {
    let dir = checkpoint("gn1");
    let e = build_err(dir.path(), "steps = 10");
    assert!(e.contains("steps"), "{e}");
    let e = build_err(dir.path(), "device = \"tpu\"");
    assert!(e.contains("key `device`: `tpu`"), "{e}");
    // this build of candle has no CUDA: a clear error, not a crash
    let e = build_err(dir.path(), "device = \"cuda:0\"");
    assert!(e.contains("not available in this build"), "{e}");
    let e = build_err(dir.path(), "inference_steps = 500");
    assert!(e.contains("inference_steps = 500"), "{e}");
    let e = build_err(Path::new("/nonexistent/ckpt"), "");
    assert!(e.contains("is not a directory"), "{e}");
    // the ONNX engine's keys belong to it, and without an export it says how to make one
    let e = build_err(dir.path(), "threads = 2");
    assert!(e.contains("are for engine = \"onnx\""), "{e}");
    let e = build_err(dir.path(), "engine = \"tract\"");
    assert!(e.contains("engine"), "{e}");
    let e = build_err(dir.path(), "engine = \"onnx\"");
    if cfg!(feature = "onnx") {
        assert!(
            e.contains("onnx/export.json") && e.contains("export_diffusion_onnx.py"),
            "{e}"
        );
    } else {
        assert!(e.contains("the `onnx` feature"), "{e}");
    }
    let e = build_err(dir.path(), "engine = \"onnx\"\ndevice = \"metal\"");
    assert!(e.contains("device"), "{e}");
}

#[test]
fn a_wrong_observation_is_named() {
    let dir = checkpoint("gn1");
    let mut p = DiffusionPolicy::load(dir.path(), &LoadOptions::default()).unwrap();
    let e = p
        .push_observation(&Observation {
            images: vec![vec![0.0; 3 * 64 * 64]],
            state: vec![0.0; 5],
        })
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("has 5 values; the checkpoint expects 6"),
        "{e}"
    );
    let e = p
        .push_observation(&Observation {
            images: vec![vec![0.0; 10]],
            state: vec![0.0; 6],
        })
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("`observation.images.mask` has 10 values"),
        "{e}"
    );
}
