//! What the `ace` binary's test files share: the repository root, the binary run from it,
//! fresh task names and variants of the shipped formula stack.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// The repository root (the binary's commands and stack files are relative to it).
pub fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The `ace` binary, run from the repository root.
pub fn ace() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ace"));
    c.current_dir(root());
    c
}

/// A task name no earlier test run used (run directories outlive the tests).
pub fn fresh(name: &str) -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!("{name}-{}-{t}", std::process::id())
}

/// A stack like the shipped formula one with each `(from, to)` replaced, written under
/// target/test-configs (its relative paths rewritten to resolve from there like from configs/).
pub fn variant(name: &str, edits: &[(&str, &str)]) -> PathBuf {
    variant_of("configs/sim-formula.toml", name, edits)
}

/// [`variant`] of another shipped stack (a path from the repository root).
pub fn variant_of(base: &str, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join(base)).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{from}");
        text = text.replace(from, to);
    }
    let dir = root().join("target/test-configs");
    std::fs::create_dir_all(&dir).unwrap();
    let text = text.replace("\"../", "\"../../");
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// `ace perception serve --config CONFIG --port 0` as a child process (with a bearer token
/// when given), its URL read from the line it prints; killed when dropped, passed or not (a
/// server left behind would hold the test's output open).
pub struct PerceptionServer {
    /// The process.
    pub child: std::process::Child,
    /// `http://127.0.0.1:PORT`.
    pub url: String,
}

impl PerceptionServer {
    /// Starts it and waits until it listens.
    pub fn start(config: &str, token: Option<&str>) -> PerceptionServer {
        use std::io::BufRead;
        let mut cmd = ace();
        cmd.args(["perception", "serve", "--config", config, "--port", "0"]);
        if let Some(t) = token {
            cmd.env("ACE_TEST_PERCEPTION_TOKEN", t)
                .args(["--token-env", "ACE_TEST_PERCEPTION_TOKEN"]);
        }
        let mut child = cmd
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
        PerceptionServer {
            child,
            url: v["url"].as_str().unwrap().to_string(),
        }
    }

    /// SIGTERM, then its exit status.
    pub fn stop(mut self) -> std::process::ExitStatus {
        // SAFETY: kill(2) on the pid of a child this test started.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let s = self.child.wait().unwrap();
        std::mem::forget(self);
        s
    }
}

impl Drop for PerceptionServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `ace camera record` of `frames` frames of the simulated table (RGB and depth, from the pixel
/// stack's camera) into `dir`: what a real camera would have seen, for replay-camera stacks.
pub fn record_table(dir: &std::path::Path, frames: u32) {
    let out = ace()
        .args([
            "camera",
            "record",
            "-c",
            "configs/sim-formula-pixels.toml",
            "--frames",
        ])
        .arg(frames.to_string())
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], frames);
}

/// Runs `ace` with `args`; asserts it succeeded and returns its one-line JSON summary.
pub fn ace_json(args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let run = ace().args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// `OsStr` arguments from strings and paths alike (for [`ace_json`]; `#[macro_use] mod common;`).
#[allow(unused_macros)]
macro_rules! args {
    ($($a:expr),* $(,)?) => { &[$(std::ffi::OsStr::new(&$a)),*] };
}
