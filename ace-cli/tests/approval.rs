//! Calibrated auto-approval from the command line: `ace approval fit` on journals, and the
//! approval-efficiency curve of `ace bench --sweep` on the noisy-grounder stack in MuJoCo.

#[macro_use]
mod common;

use ace_core::approve::{ApprovalFit, ReviewEvidence};
use ace_core::memory::RunDirStore;
use ace_core::{MemoryStore, Outcome, Record, StepReport, TaskId};
use common::{ace, ace_json};

/// Journals of `tasks` tasks with one review each: contested groundings (two candidates)
/// fail unless `i % 5 == 0`, the others succeed.
async fn journals(root: &std::path::Path, tasks: usize) {
    let store = RunDirStore::new(root);
    for i in 0..tasks {
        let task = TaskId::new(format!("t{i}"));
        let contested = i % 3 == 0;
        let evidence: ReviewEvidence = serde_json::from_value(serde_json::json!({
            "grounding_score": 0.9,
            "candidates": if contested { 2 } else { 1 },
            "runner_up_score": if contested { Some(0.95) } else { None },
            "class": "6 cube",
            "attempt": 1,
            "round": 1,
        }))
        .unwrap();
        let success = !contested || i % 5 == 0;
        store
            .append(
                &task,
                &Record::Reviewed {
                    step_id: "s1".into(),
                    attempt: 1,
                    round: 1,
                    verdict: "approve".into(),
                    evidence,
                    audit: None,
                },
            )
            .await
            .unwrap();
        let outcome = if success {
            Outcome::Succeeded { iou: 0.9 }
        } else {
            Outcome::Dropped
        };
        store
            .append(
                &task,
                &Record::StepReported {
                    report: StepReport {
                        step_id: "s1".into(),
                        description: "the 6 cube to slot 1".into(),
                        outcome,
                        attempt: 1,
                        ticks: 10,
                        grounding_score: 0.9,
                    },
                },
            )
            .await
            .unwrap();
    }
}

#[tokio::test]
async fn approval_fit_learns_from_journals_and_refuses_too_few() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    journals(&runs, 240).await;
    let fit = dir.path().join("fit.json");
    let v = ace_json(args![
        "approval",
        "fit",
        "--target-risk",
        "0.1",
        "--json",
        "--out",
        fit,
        runs
    ]);
    assert_eq!(v["journals"], 240);
    assert_eq!(v["samples"], 240);
    let t = v["threshold"].as_f64().expect("a threshold meets 10 %");
    let f = ApprovalFit::load(&fit).unwrap();
    assert_eq!(f.threshold, Some(t));
    let calm: ReviewEvidence = serde_json::from_value(serde_json::json!({
        "grounding_score": 0.9, "candidates": 1, "class": "6 cube"
    }))
    .unwrap();
    let contested: ReviewEvidence = serde_json::from_value(serde_json::json!({
        "grounding_score": 0.9, "candidates": 2, "runner_up_score": 0.95, "class": "6 cube"
    }))
    .unwrap();
    assert!(f.estimate(&calm).unwrap() >= t);
    assert!(f.estimate(&contested).unwrap() < t);

    // Too few reviews: a clear error, and no file.
    let few = dir.path().join("few");
    journals(&few, 4).await;
    let none = dir.path().join("none.json");
    let out = ace()
        .args(["approval", "fit", "--out"])
        .arg(&none)
        .arg(&few)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("too few"), "{err}");
    assert!(!none.exists());
    // A directory with no journal says what to give.
    let empty = tempfile::tempdir().unwrap();
    let out = ace()
        .args(["approval", "fit", "--out"])
        .arg(&none)
        .arg(empty.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no journal.jsonl"), "{err}");
}

#[test]
fn the_sweep_runs_never_calibrated_and_always_on_the_same_trials() {
    let out = ace()
        .args([
            "bench",
            "--config",
            "configs/sim-formula-noisy.toml",
            "--task",
            "formula",
            "--trials",
            "1",
            "--seed",
            "3",
            "--sweep",
            "auto,0.5,oracle",
            "--json",
            "-",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("| point | asked"), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 3);
    let asked = |i: usize| {
        points[i]["aggregate"]["asked_fraction"][0]
            .as_f64()
            .unwrap()
    };
    let reviews = |i: usize| points[i]["aggregate"]["reviews"].as_u64().unwrap();
    assert_eq!(points[0]["approval"], "auto");
    assert_eq!(points[1]["approval"], "calibrated");
    assert_eq!(points[1]["threshold"], 0.5);
    assert_eq!(points[2]["approval"], "oracle");
    assert!(reviews(0) > 0 && reviews(1) > 0 && reviews(2) > 0);
    // Never asked, always asked, and between: without a fit the first grounding of each
    // class is asked about, the rest go by the grounder's score (0.9 ≥ 0.5).
    assert_eq!(asked(0), 0.0);
    assert_eq!(asked(2), 1.0);
    let a = asked(1);
    assert!(a > 0.0 && a <= 1.0, "{a}");
    for p in points {
        let sr = p["aggregate"]["success_rate"][0].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&sr));
    }
}

#[test]
fn bench_calibrated_flags_are_checked() {
    for (args, says) in [
        (
            vec!["--approval-threshold", "0.5"],
            "go with --approval calibrated",
        ),
        (
            vec!["--sweep", "auto,often"],
            "give `auto`, `oracle` or a threshold",
        ),
        (
            vec!["--approval", "calibrated"],
            "without `fit` needs `threshold`",
        ),
    ] {
        let out = ace()
            .args([
                "bench",
                "--config",
                "configs/sim-formula-noisy.toml",
                "--task",
                "formula",
            ])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}
