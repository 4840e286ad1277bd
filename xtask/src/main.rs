//! `cargo xtask <command>`: the project's set-up and the README's two commands.
//!
//! - `cargo xtask setup` — fetch native libraries from their PyPI wheels into a cache outside the
//!   clone (`$ACE_CACHE`, default `~/.cache/ace`) and link them under the repo.
//! - `cargo xtask test` — set-up, then every test of the workspace.
//! - `cargo xtask demo [instruction]` — set-up, then the full ACE loop in MuJoCo.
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

/// Native libraries the backends link, each from its PyPI wheel, by a script under tools/.
fn setup() -> Result<(), String> {
    for script in [
        "tools/setup-mujoco.sh",
        "tools/setup-onnxruntime.sh",
        "tools/setup-llama-server.sh",
    ] {
        if root().join(script).exists() {
            run(Command::new("bash").arg(script))?;
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(),
        Some("api") => api::api(&root(), args.get(1).map(String::as_str) == Some("--bless")),
        Some("test") => setup().and_then(|()| {
            run(cargo()
                .args(["test", "--workspace", "--all-features"])
                .args(&args[1..]))
        }),
        Some("demo") => setup().and_then(|()| {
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
