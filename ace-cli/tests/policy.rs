//! `ace policy info|bench` on a LeRobot checkpoint (the parity fixture `gn1`).
#![cfg(feature = "candle")]

use std::path::Path;
use std::process::Command;

fn checkpoint() -> tempfile::TempDir {
    let src =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../ace-backends/tests/fixtures/diffusion/gn1");
    let tmp = tempfile::tempdir().unwrap();
    ace_backends::diffusion::fixtures::materialize(&src, tmp.path()).unwrap();
    tmp
}

fn ace(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ace"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn info_prints_features_queues_and_sampler() {
    let dir = checkpoint();
    let out = ace(&["policy", "info", dir.path().to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        "observation.images.mask",
        "Visual [3, 64, 64]",
        "observation.state",
        "n_obs_steps 2, horizon 16, n_action_steps 8",
        "GroupNorm",
        "Ddpm, 100 of 100 steps, SquaredcosCapV2 betas",
    ] {
        assert!(text.contains(want), "`{want}` missing from:\n{text}");
    }
}

#[test]
fn bench_times_the_checkpoint_and_writes_json() {
    let dir = checkpoint();
    let json = dir.path().join("bench.json");
    let out = ace(&[
        "policy",
        "bench",
        dir.path().to_str().unwrap(),
        "--scheduler",
        "ddim",
        "--steps",
        "5",
        "--iters",
        "1",
        "--warmup",
        "0",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["scheduler"], "DDIM");
    assert_eq!(v["steps"], 5);
    for key in [
        "select_action_ms",
        "fresh_inference_ms",
        "act_ms",
        "encoder_ms",
        "unet_call_ms",
    ] {
        assert!(v[key]["p50"].as_f64().unwrap() > 0.0, "{key}: {v}");
    }
}

#[test]
fn a_directory_that_is_not_a_checkpoint_is_a_clear_error() {
    let out = ace(&["policy", "info", "/nonexistent/model"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not a directory"), "{err}");
}
