//! The `ace` binary as a person uses it: checks, errors, and a bench smoke test whose JSON
//! must keep the shape docs/benchmarks.md documents.

use std::process::Command;

/// A task name no earlier test run used (run directories outlive the tests).
fn fresh(name: &str) -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!("{name}-{}-{t}", std::process::id())
}

fn ace() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ace"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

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
        ] {
            assert!(agg.get(key).is_some(), "{task}: aggregate lacks `{key}`");
        }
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
    let out = ace()
        .args([
            "run",
            "--config",
            "configs/sim-formula.toml",
            "-q",
            "--seed",
            "3",
            "--task",
            fresh("cli-test-score").as_str(),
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
}
