//! `cargo xtask <command>`: the project's set-up and the README's two commands.
//!
//! - `cargo xtask setup` — fetch native libraries from their PyPI wheels into a cache outside the
//!   clone (`$ACE_CACHE`, default `~/.cache/ace`) and link them under the repo, and build the
//!   llama-server the `openai` planner's tests talk to (cached the same way).
//! - `cargo xtask test` — all of set-up, then every test of the workspace.
//! - `cargo xtask demo [instruction]` — only what the default stack needs (MuJoCo), then the full
//!   ACE loop in MuJoCo.
//! - `cargo xtask api [--bless]` — compare ace-core's public API with its committed listing.

mod api;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

fn run(cmd: &mut Command) -> Result<(), String> {
    eprintln!("xtask: {cmd:?}");
    let status = cmd
        .current_dir(root())
        .status()
        .map_err(|e| format!("cannot start {cmd:?}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{cmd:?} failed with {status}"))
    }
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// One set-up step: a script under tools/, what it sets up, and how long it takes the first
/// time on a fresh machine (afterwards it finds its cache and returns at once).
struct Step {
    script: &'static str,
    what: &'static str,
    first_time: &'static str,
}

/// MuJoCo: the simulator every sim stack links (the demo needs only this).
const MUJOCO: Step = Step {
    script: "tools/setup-mujoco.sh",
    what: "MuJoCo's library, from its PyPI wheel",
    first_time: "about a minute",
};

/// ONNX Runtime: the `onnx` and `tabletop` backends.
const ONNXRUNTIME: Step = Step {
    script: "tools/setup-onnxruntime.sh",
    what: "ONNX Runtime's library, from its PyPI wheel",
    first_time: "about a minute",
};

/// llama-server: only the `openai` planner's tests against a real model server use it.
const LLAMA_SERVER: Step = Step {
    script: "tools/setup-llama-server.sh",
    what: "llama-server, built from source for the `openai` planner's tests",
    first_time: "about 7 minutes on 2 cores",
};

/// LeRobot 0.6.1 in a venv: the test that LeRobot reads what `ace record` writes, and the
/// training recipe.
const LEROBOT: Step = Step {
    script: "tools/setup-lerobot.sh",
    what: "LeRobot 0.6.1 in a venv (about 5 GB, mostly torch), for the dataset test",
    first_time: "about 4 minutes",
};

/// Chromium and chromedriver: the console's browser tests (Debian packages).
const CHROMIUM: Step = Step {
    script: "tools/setup-chromium.sh",
    what: "headless Chromium and chromedriver (apt), for the console's browser tests",
    first_time: "about a minute",
};

/// ffmpeg: the decoder for LeRobot datasets whose cameras are stored as video (Debian
/// package).
const FFMPEG: Step = Step {
    script: "tools/setup-ffmpeg.sh",
    what: "ffmpeg (apt), to replay LeRobot datasets stored as video",
    first_time: "under a minute",
};

/// Runs the set-up steps, saying what each sets up and how long it may take.
fn setup(steps: &[Step]) -> Result<(), String> {
    for step in steps {
        if root().join(step.script).exists() {
            eprintln!(
                "xtask: set-up: {} (the first time: {}; cached in $ACE_CACHE, default ~/.cache/ace)",
                step.what, step.first_time
            );
            run(Command::new("bash").arg(step.script))?;
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(&[MUJOCO, ONNXRUNTIME, LLAMA_SERVER, CHROMIUM, FFMPEG, LEROBOT]),
        Some("api") => api::api(&root(), args.get(1).map(String::as_str) == Some("--bless")),
        Some("test") => setup(&[MUJOCO, ONNXRUNTIME, LLAMA_SERVER, CHROMIUM, FFMPEG, LEROBOT]).and_then(|()| {
            run(cargo()
                .args(["test", "--workspace", "--all-features"])
                .args(&args[1..]))
        }),
        Some("demo") => setup(&[MUJOCO]).and_then(|()| {
            let instruction = args
                .get(1)
                .cloned()
                .unwrap_or_else(|| "make an equation that equals 7".into());
            run(cargo()
                .args([
                    "run",
                    "--release",
                    "-p",
                    "ace-cli",
                    "--features",
                    "sim",
                    "--",
                    "run",
                    "--config",
                    "configs/sim-formula.toml",
                ])
                .arg(instruction))
        }),
        _ => Err("usage: cargo xtask <setup | test [cargo test args] | demo [instruction] | api [--bless]>".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
