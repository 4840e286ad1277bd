//! The `ace` binary as a person uses it: checks, errors, and a bench smoke test whose JSON
//! must keep the shape docs/benchmarks.md documents.

mod common;

use common::{ace, fresh, variant};
use std::process::Command;

#[test]
fn check_validates_the_shipped_configs() {
    for cfg in [
        "configs/sim-formula.toml",
        "configs/sim-retrieval.toml",
        "configs/reference.toml",
    ] {
        let out = ace().args(["check", cfg]).output().unwrap();
        assert!(
            out.status.success(),
            "{cfg}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn a_bad_config_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "[planner]\nkind = \"rules\"\n[grounder]\nkind = \"sim-oracle\"\n[tracker]\nkind = \"sim-oracle\"\n[policy]\nkind = \"mask-ik\"\n[arm]\nkind = \"mujoco\"\nscen = \"x\"\n[camera]\nkind = \"mujoco\"\n").unwrap();
    let out = ace().args(["check", p.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("bad.toml") && err.contains("[arm]") && err.contains("scen"),
        "{err}"
    );
}

#[test]
fn an_instruction_outside_the_rules_families_is_refused_with_the_arm_stopped() {
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--task",
            fresh("cli-test-refused").as_str(),
            "bake a cake",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("formula") && stdout.contains("openai"),
        "{stdout}"
    );
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--task",
            fresh("cli-test-12").as_str(),
            "make an equation with the 12",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("not on the table"), "{stdout}");
}

#[test]
fn bench_smoke_two_trials_per_task_and_the_json_shape() {
    for task in ["formula", "retrieval"] {
        let dir = tempfile::tempdir().unwrap();
        let json = dir.path().join("bench.json");
        let out = ace()
            .args([
                "bench",
                "--config",
                &format!("configs/sim-{task}.toml"),
                "--task",
                task,
                "--trials",
                "2",
                "--seed",
                "3",
                "--json",
            ])
            .arg(&json)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{task}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains("| Method |") && stdout.contains("SR (%)"),
            "{stdout}"
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for key in [
            "task",
            "trials",
            "seed",
            "config",
            "approval",
            "noise",
            "aggregate",
            "records",
        ] {
            assert!(v.get(key).is_some(), "{task}: JSON lacks `{key}`");
        }
        let agg = &v["aggregate"];
        for key in [
            "n",
            "success_rate",
            "grounding_accuracy",
            "step_grounding_accuracy",
            "approvals_per_step",
            "replanning_rate",
            "retries_per_episode",
            "wall_s_per_episode",
            "failures",
            "verifier",
        ] {
            assert!(agg.get(key).is_some(), "{task}: aggregate lacks `{key}`");
        }
        // The engine's verdict against the truth: the bar is no false success.
        assert_eq!(agg["verifier"]["false_successes"], 0, "{task}: {agg:#}");
        let records = v["records"].as_array().unwrap();
        assert_eq!(records.len(), 2);
        for r in records {
            for key in [
                "index",
                "task",
                "episode",
                "layout",
                "final_positions",
                "success",
                "status",
                "grounding_ok",
                "attempts",
                "cause",
            ] {
                assert!(r.get(key).is_some(), "{task}: record lacks `{key}`");
            }
            assert!(
                r["episode"]["instruction"]
                    .as_str()
                    .is_some_and(|s| !s.is_empty())
            );
            assert!(r["episode"]["seed"].as_u64().is_some());
            if task == "formula" {
                let total = r["fgs"]["total"].as_u64().unwrap();
                assert!(total <= 20);
            }
        }
    }
}

#[test]
fn ace_run_in_simulation_prints_the_fine_grained_score() {
    let task = fresh("cli-test-score");
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--seed",
            "3",
            "--task",
            task.as_str(),
            "make an equation that equals 7",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("score"))
        .unwrap_or_else(|| panic!("no score line: {stdout}"));
    assert!(line.contains("/ 20") && line.contains("target 7"), "{line}");
    // The run directory is said once, and the journal's side files are relative to it.
    assert!(
        stdout.contains(&format!("run dir    runs/{task} ")),
        "{stdout}"
    );
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../runs");
    let journal = std::fs::read_to_string(format!("{root}/{task}/journal.jsonl")).unwrap();
    assert!(!journal.contains("../"), "paths leave the run directory");
    assert!(
        journal.contains("\"artifact\":\"appearance/"),
        "appearance crops journaled"
    );
}

#[test]
fn check_refuses_what_run_would_refuse() {
    let runs_file = std::env::temp_dir().join(format!("ace-runs-file-{}", std::process::id()));
    std::fs::write(&runs_file, "not a directory").unwrap();
    let runs_path = format!("path = {:?}", runs_file.join("runs").display().to_string());
    let cases: Vec<(&str, &str, String, &str)> = vec![
        (
            "scene",
            "scene = \"../assets/scenes/number_cubes.xml\"",
            "scene = \"../assets/scenes/missing.xml\"".into(),
            "missing.xml",
        ),
        (
            "cube",
            "cubes = [\"1\", \"2\", \"3\", \"4\", \"5\", \"6\", \"+\", \"-\"]",
            "cubes = [\"1\", \"12\"]".into(),
            "unknown cube `12`",
        ),
        (
            "unreachable",
            "cubes = [\"1\", \"2\", \"3\", \"4\", \"5\", \"6\", \"+\", \"-\"]",
            "place = [{ cube = \"7\", xy = [0.1, -0.30] }]".into(),
            "layout.place[0]: cube `7` at [0.100, -0.300] is out of the arm's top-down reach",
        ),
        ("width", "width = 320", "width = 0".into(), "width"),
        (
            "period",
            "control_period_ms = 20.0",
            "control_period_ms = 0.0".into(),
            "control_period_ms",
        ),
        (
            "period-nan",
            "control_period_ms = 20.0",
            "control_period_ms = nan".into(),
            "control_period_ms",
        ),
        (
            "lost",
            "lost_frames = 40",
            "lost_frames = 0".into(),
            "lost_frames",
        ),
        (
            "radius",
            "[arm.layout]",
            "[arm.layout]\nradius = [nan, 0.2]".into(),
            "layout.radius",
        ),
        (
            "timeout",
            "lost_frames = 40",
            "lost_frames = 40\nplanner_timeout_s = 1e300".into(),
            "planner_timeout_s",
        ),
        ("memory", "path = \"../runs\"", runs_path, "not a directory"),
    ];
    for (name, from, to, expect) in cases {
        let p = variant(&format!("check-{name}"), &[(from, &to)]);
        let out = ace().args(["check", p.to_str().unwrap()]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(expect), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
    let _ = std::fs::remove_file(&runs_file);
}

#[test]
fn a_closed_pipe_ends_quietly() {
    let mut child = ace()
        .args(["kinds"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // like `ace kinds | head -0`
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(out.status.code(), Some(101), "{err}");
}

#[test]
fn sigterm_stops_the_arm_journals_an_interruption_and_the_task_resumes() {
    let task = fresh("cli-test-sigterm");
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let journal = root.join("runs").join(&task).join("journal.jsonl");
    let child = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--task",
            task.as_str(),
        ])
        .arg("make an equation that equals 7")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the first step is under way (its mask is journaled), then SIGTERM.
    let t = std::time::Instant::now();
    while !std::fs::read_to_string(&journal).is_ok_and(|j| j.contains("\"mask-set\"")) {
        assert!(t.elapsed().as_secs() < 120, "the run never started a step");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the pid of the child this test spawned.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{err}");
    assert!(err.contains("SIGTERM") && err.contains("--resume"), "{err}");
    let text = std::fs::read_to_string(&journal).unwrap();
    let last = text.lines().last().unwrap();
    assert!(
        last.contains("\"interrupted\"") && last.contains("SIGTERM"),
        "{last}"
    );
    // A second plain run may not take the name; the resume finishes the task.
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--task",
            task.as_str(),
            "x",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("already exists"));
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--resume",
            task.as_str(),
        ])
        .args(["--json", "-"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(out.status.code(), Some(0), "{v:#}");
    assert_eq!(v["success"], true);
    assert_eq!(v["ground_truth"]["satisfied"], true);
    assert_eq!(v["ground_truth"]["score"], 20);
    assert!(
        v["wall_s"].is_f64() && v["stage_time_s"]["execute"].is_f64(),
        "{v:#}"
    );
}

/// The pids of a process's children (every thread's), from /proc.
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
            }
        }
    }
    out
}

#[test]
fn sigterm_to_the_bench_reaches_its_trial_processes() {
    let child = ace()
        .args([
            "bench",
            "--config",
            "configs/sim-formula.toml",
            "--task",
            "formula",
        ])
        .args(["--trials", "6", "--jobs", "2", "--seed", "5"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    let trials = loop {
        let c = children_of(child.id());
        if c.len() >= 2 {
            break c;
        }
        assert!(t.elapsed().as_secs() < 120, "no trial processes started");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    // Let the trials get under way, then stop the bench.
    std::thread::sleep(std::time::Duration::from_secs(2));
    // SAFETY: kill(2) on the pid of the child this test spawned.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{err}");
    assert!(err.contains("interrupted by SIGTERM"), "{err}");
    for pid in trials {
        let alive =
            std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "));
        assert!(!alive, "trial process {pid} outlived the bench");
    }
}

#[test]
fn bench_refuses_no_trials_and_an_approver_that_waits_for_a_person() {
    for (args, says) in [
        (vec!["--trials", "0"], "--trials must be at least 1"),
        (vec!["--approval", "terminal"], "runs unattended"),
    ] {
        let out = ace()
            .args([
                "bench",
                "--config",
                "configs/sim-formula.toml",
                "--task",
                "formula",
            ])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn bench_finds_its_phrasing_bank_from_any_directory() {
    let dir = tempfile::tempdir().unwrap();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim-formula.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_ace"))
        .current_dir(dir.path())
        .args([
            "bench", "--config", config, "--task", "formula", "--trials", "1",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn bench_json_to_stdout_is_json_alone() {
    let out = ace()
        .args([
            "bench",
            "--config",
            "configs/sim-formula.toml",
            "--task",
            "formula",
            "--trials",
            "1",
            "--json",
            "-",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is one JSON document");
    assert_eq!(v["trials"], 1);
    assert!(String::from_utf8_lossy(&out.stderr).contains("| Method |"));
}

#[test]
fn every_shipped_config_that_shows_a_command_shows_its_own_file() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        for line in text.lines().take_while(|l| l.starts_with('#')) {
            if let Some(i) = line.find("--config ") {
                let named = line[i + 9..].split_whitespace().next().unwrap();
                assert_eq!(
                    named,
                    format!("configs/{name}"),
                    "{name}'s header runs another file: {line}"
                );
            }
        }
    }
}

#[test]
fn rust_log_works_and_logs_into_a_pipe_carry_no_colour_codes() {
    let out = ace()
        .env_remove("ACE_LOG")
        .env("RUST_LOG", "ace_core=debug")
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--task",
            fresh("cli-test-log").as_str(),
            "bake a cake",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("DEBUG") && err.contains("TaskStarted"),
        "{err}"
    );
    assert!(!err.contains('\u{1b}'), "escape codes in a pipe: {err:?}");
}

#[test]
fn quiet_is_global_and_the_status_is_a_sentence() {
    let out = ace()
        .args([
            "-q",
            "run",
            "--config",
            "configs/sim-formula.toml",
            "--task",
            fresh("cli-test-quiet").as_str(),
            "bake a cake",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("status     aborted: planning failed"),
        "{stdout}"
    );
    assert!(!stdout.contains("Aborted {"), "Debug output: {stdout}");
    assert!(!stdout.contains("starting task"), "not quiet: {stdout}");
}

#[test]
fn render_writes_the_pictures_and_a_segmentation_legend() {
    let dir = tempfile::tempdir().unwrap();
    let out = ace()
        .args(["render", "--config", "configs/sim-formula.toml", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["rgb.png", "depth.png", "segmentation.png"] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let legend = std::fs::read_to_string(dir.path().join("segmentation-legend.txt")).unwrap();
    assert!(
        legend
            .lines()
            .any(|l| l.starts_with('#') && l.ends_with("cube_plus")),
        "{legend}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("on the table"));
}

#[test]
fn terminal_review_reads_answers_and_keeps_its_pictures_in_the_run_directory() {
    use std::io::Write;
    let task = fresh("cli-test-terminal");
    let mut child = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "--approval",
            "terminal",
            "--task",
            task.as_str(),
            "make an equation that equals 7",
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A typo first (answered with the help), a message to the planner, then three approvals.
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"maybe\nm use minus\np 1\na\na\na\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("is not an answer"), "{stdout}");
    assert!(stdout.contains("sent to the planner"), "{stdout}");
    assert!(
        stdout.contains("user: use minus") && stdout.contains("kept the plan"),
        "the planner heard it after the step and answered: {stdout}"
    );
    // `p 1`: the object numbered 1 on the picture (the 1 cube, which step 1 picks anyway).
    assert!(
        stdout.contains("numbered on the picture: 1 1 cube, 2 2 cube"),
        "{stdout}"
    );
    // Places too, located at the survey: `l <n>` puts the object there.
    assert!(stdout.contains("slot 1"), "{stdout}");
    assert!(stdout.contains("3 approved, 1 corrected"), "{stdout}");
    let review = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../runs"))
        .join(&task)
        .join("review");
    let pictures = std::fs::read_dir(&review)
        .unwrap_or_else(|e| panic!("{}: {e}", review.display()))
        .count();
    assert_eq!(
        pictures,
        4,
        "one picture per review in {}",
        review.display()
    );
}

#[test]
fn bench_report_writes_a_page_with_the_papers_rows_charts_and_each_trials_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let out = ace()
        .args([
            "bench",
            "--config",
            "configs/sim-formula.toml",
            "--task",
            "formula",
            "--trials",
            "1",
            "-q",
            "--report",
        ])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    for want in [
        "paper: ACE (full framework)",
        "paper: ACE w/o human verification",
        "this run",
        "sr.svg",
        "ga.svg",
        "failures-1.svg",
    ] {
        assert!(html.contains(want), "{want}");
    }
    for chart in ["sr.svg", "ga.svg", "failures-1.svg"] {
        let svg = std::fs::read_to_string(report.join(chart)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<rect"), "{chart}");
    }
    // Every overlay the page shows is there.
    let shown: Vec<&str> = html
        .split("<img src=\"")
        .skip(1)
        .filter_map(|s| s.split('"').next())
        .filter(|p| p.starts_with("trials/"))
        .collect();
    assert!(shown.len() >= 6, "{shown:?}");
    for p in shown {
        assert!(report.join(p).is_file(), "{p}");
    }
    // A report never writes into a directory that has something in it.
    let again = ace()
        .args([
            "bench",
            "--config",
            "configs/sim-formula.toml",
            "--task",
            "formula",
            "--trials",
            "1",
            "-q",
            "--report",
        ])
        .arg(&report)
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("not empty"));
    // `ace report` puts two runs on one page: each a row and a bar beside the paper's.
    let compare = dir.path().join("compare");
    let out = ace()
        .args(["report", "--out"])
        .arg(&compare)
        .arg(report.join("bench.json"))
        .arg(report.join("bench.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(compare.join("index.html")).unwrap();
    assert!(html.contains("run 1: configs/sim-formula.toml") && html.contains("run 2:"));
    assert!(compare.join("failures-2.svg").is_file());
    let svg = std::fs::read_to_string(compare.join("sr.svg")).unwrap();
    assert_eq!(
        svg.matches("run 1").count() + svg.matches("run 2").count(),
        2,
        "two run bars labelled"
    );
    // Not a bench file: a clear error.
    let bad = ace()
        .args(["report", "--out"])
        .arg(&compare)
        .arg(report.join("sr.svg"))
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("is not the JSON of `ace bench --json`"));
}
