//! Chaos: real MuJoCo episodes killed with SIGKILL at random moments, then `--resume`d until
//! they end. The simulator's ground truth must say the final scene satisfies the task, `ace`
//! must say so too (exit 0, `--json` success), and the journal must replay cleanly.
//!
//! The short version (one kill per task family) runs in the default test command; the long one
//! (`cargo test -p ace-cli --all-features --test chaos -- --ignored`, ≥ 20 kills) is recorded in
//! docs/benchmarks.md.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ace_core::memory::RunDirStore;
use ace_core::{Memory, MemoryStore, TaskId};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A copy of a shipped stack whose run directories go to `runs` (paths made absolute).
fn stack_in(dir: &Path, shipped: &str, runs: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs").join(shipped)).unwrap();
    let scene = root().join("assets/scenes/number_cubes.xml");
    let text = text
        .replace(
            "scene = \"../assets/scenes/number_cubes.xml\"",
            &format!("scene = {:?}", scene.display().to_string()),
        )
        .replace(
            "path = \"../runs\"",
            &format!("path = {:?}", runs.display().to_string()),
        );
    let p = dir.join(shipped);
    std::fs::write(&p, text).unwrap();
    p
}

fn ace(config: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ace"));
    c.current_dir(root())
        .arg("run")
        .arg("--config")
        .arg(config)
        .arg("-q");
    c
}

/// A small seeded generator (the test must replay its own kill times).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One episode: started, then SIGKILLed after each of `kills` in turn (a run that ends first
/// is not killed), resumed until a run ends by itself. Returns that run's `--json` report.
fn episode(
    config: &Path,
    runs: &Path,
    task: &str,
    seed: u64,
    instruction: &str,
    kills: &[Duration],
) -> serde_json::Value {
    let journal = runs.join(task).join("journal.jsonl");
    for attempt in 0.. {
        let json = runs.join(format!("{task}-{attempt}.json"));
        let mut cmd = ace(config);
        if journal.exists() {
            cmd.args(["--resume", task]);
        } else {
            // Never started, or killed before its first record: start it (again).
            cmd.args(["--task", task, "--seed", &seed.to_string(), instruction]);
        }
        cmd.arg("--json").arg(&json);
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let deadline = kills.get(attempt).copied();
        let t = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break Some(status);
            }
            if deadline.is_some_and(|d| t.elapsed() >= d) {
                break None;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let Some(status) = status else {
            child.kill().unwrap(); // SIGKILL: no destructor, no journal close.
            child.wait().unwrap();
            continue;
        };
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        let text = std::fs::read_to_string(&json)
            .unwrap_or_else(|e| panic!("{task}: no report ({e}); exit {status}; {err}"));
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            status.code(),
            Some(if v["success"] == true { 0 } else { 1 }),
            "{task}: the exit code follows `success`; {err}"
        );
        return v;
    }
    unreachable!()
}

fn check_journal(runs: &Path, task: &str) -> Memory {
    let store = RunDirStore::new(runs);
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let records = rt.block_on(store.load(&TaskId::new(task))).unwrap();
    Memory::replay_checked(&records).unwrap_or_else(|e| panic!("{task}: {e}"))
}

const TASKS: [(&str, &str); 2] = [
    ("sim-formula.toml", "make an equation that equals 7"),
    (
        "sim-retrieval.toml",
        "put the cubes smaller than 4 on the left and the others on the right",
    ),
];

fn chaos(episodes_per_task: usize, kills_per_episode: usize, seed: u64) -> (usize, usize) {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    let mut rng = Lcg(seed);
    let (mut kills, mut satisfied) = (0, 0);
    for (shipped, instruction) in TASKS {
        let config = stack_in(dir.path(), shipped, &runs);
        for e in 0..episodes_per_task {
            let task = format!("chaos-{}-{e}", &shipped[4..shipped.len() - 5]);
            // An uninterrupted episode takes 6–9 s in release (longer in debug builds):
            // kill anywhere in its first 8 s.
            let at: Vec<Duration> = (0..kills_per_episode)
                .map(|_| Duration::from_secs_f64(0.3 + 7.7 * rng.next()))
                .collect();
            kills += at.len();
            let v = episode(&config, &runs, &task, e as u64, instruction, &at);
            let mem = check_journal(&runs, &task);
            assert_eq!(mem.live.status, ace_core::TaskStatus::Succeeded, "{task}");
            assert_eq!(v["ground_truth"]["satisfied"], true, "{task}: {v:#}");
            assert_eq!(v["success"], true, "{task}: {v:#}");
            assert_eq!(v["ground_truth"]["agrees"], true, "{task}: {v:#}");
            assert!(v["wall_s"].is_f64(), "seconds are numbers: {v:#}");
            satisfied += 1;
        }
    }
    (kills, satisfied)
}

#[test]
fn killed_episodes_resume_to_a_scene_that_satisfies_the_task() {
    let (kills, ok) = chaos(1, 1, 7);
    assert_eq!((kills, ok), (2, 2));
}

#[test]
#[ignore = "long chaos run (≥ 20 kills, ~5 min in release); its result is in docs/benchmarks.md"]
fn long_chaos_run() {
    let (kills, ok) = chaos(6, 2, 2026);
    eprintln!("chaos: {kills} kills over {ok} episodes, every final scene satisfied the task");
    assert!(kills >= 20);
}
