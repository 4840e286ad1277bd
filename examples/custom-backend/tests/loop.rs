//! The lab's binary runs the whole ACE loop in MuJoCo with this package's grounder and policy.
#![cfg(feature = "cli")]

use std::process::Command;

#[test]
fn the_loop_runs_with_the_custom_backends() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_custom-ace"))
        .args(["run", "--config"])
        .arg(dir.join("configs/fast.toml"))
        .arg("put the cubes smaller than 4 on the left and the others on the right")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "custom-ace run failed\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("--- summary"), "{stdout}");
}
