//! The result table in the paper's layout, and the aggregate for JSON.

use std::collections::BTreeMap;

use serde::Serialize;

use super::bank::Task;
use super::probe::TrackingScore;
use super::score::wilson;
use super::trial::{Cause, TrialRecord};

/// Aggregate metrics of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Trials.
    pub n: usize,
    /// Success rate and its Wilson 95 % interval.
    pub success_rate: (f64, f64, f64),
    /// Mean fine-grained score (formula).
    pub mean_fgs: Option<f64>,
    /// Episode grounding accuracy and interval.
    pub grounding_accuracy: (f64, f64, f64),
    /// Fraction of executed attempts whose mask was right.
    pub step_grounding_accuracy: f64,
    /// Reviews answered per executed step.
    pub approvals_per_step: f64,
    /// The fraction of review rounds a (simulated) person was asked about, with its Wilson
    /// 95 % interval over the rounds (rounds of one episode are not independent: read it as
    /// a guide).
    pub asked_fraction: (f64, f64, f64),
    /// Review rounds in all.
    pub reviews: usize,
    /// Episodes with at least one revision.
    pub replanning_rate: f64,
    /// Mean grasp retries per episode.
    pub retries_per_episode: f64,
    /// Mean wall time per episode, seconds.
    pub wall_s_per_episode: f64,
    /// Failures by cause.
    pub failures: BTreeMap<String, usize>,
    /// The engine's verdict against the ground truth.
    pub verifier: Verifier,
    /// The tracker against the truth, over every trial (`--score-tracker`).
    pub tracking: Option<TrackingScore>,
}

/// The engine's own verdict ("succeeded") against the ground truth, over the trials.
#[derive(Debug, Clone, Copy, Serialize, Default, PartialEq)]
pub struct Verifier {
    /// The engine said succeeded and the truth agrees.
    pub true_successes: usize,
    /// The engine said succeeded, the truth denies: the bar is zero.
    pub false_successes: usize,
    /// The engine did not say succeeded, the truth says the task is done.
    pub missed_successes: usize,
    /// Neither.
    pub true_failures: usize,
    /// true / (true + false successes); 1 when the engine claimed none.
    pub precision: f64,
    /// true / (true + missed successes); 1 when the truth had none.
    pub recall: f64,
}

impl Verifier {
    fn of(r: &[TrialRecord]) -> Self {
        let mut v = Verifier::default();
        for t in r {
            match (t.status == "Succeeded", t.success) {
                (true, true) => v.true_successes += 1,
                (true, false) => v.false_successes += 1,
                (false, true) => v.missed_successes += 1,
                (false, false) => v.true_failures += 1,
            }
        }
        let ratio = |a: usize, b: usize| {
            if a + b == 0 {
                1.0
            } else {
                a as f64 / (a + b) as f64
            }
        };
        v.precision = ratio(v.true_successes, v.false_successes);
        v.recall = ratio(v.true_successes, v.missed_successes);
        v
    }
}

fn rate(k: usize, n: usize) -> (f64, f64, f64) {
    let (lo, hi) = wilson(k, n);
    (if n == 0 { 0.0 } else { k as f64 / n as f64 }, lo, hi)
}

/// Aggregates trial records.
pub fn aggregate(task: Task, r: &[TrialRecord]) -> Aggregate {
    let n = r.len();
    let attempts: Vec<_> = r.iter().flat_map(|t| &t.attempts).collect();
    let steps: usize = r.iter().map(|t| t.steps.max(1)).sum();
    let mut failures = BTreeMap::new();
    for t in r {
        if let Some(c) = t.cause {
            let name = match c {
                Cause::Planning => "planning",
                Cause::Approval => "approval",
                Cause::Grounding => "grounding",
                Cause::Tracking => "tracking",
                Cause::GraspPolicy => "grasp/policy",
                Cause::Verification => "verification",
                Cause::Other => "other",
            };
            *failures.entry(name.to_string()).or_insert(0) += 1;
        }
    }
    let nf = n.max(1) as f64;
    Aggregate {
        n,
        success_rate: rate(r.iter().filter(|t| t.success).count(), n),
        mean_fgs: (task == Task::Formula).then(|| {
            r.iter()
                .filter_map(|t| t.fgs)
                .map(|f| f.total as f64)
                .sum::<f64>()
                / nf
        }),
        grounding_accuracy: rate(r.iter().filter(|t| t.grounding_ok).count(), n),
        step_grounding_accuracy: if attempts.is_empty() {
            0.0
        } else {
            attempts.iter().filter(|a| a.pick_ok && a.place_ok).count() as f64
                / attempts.len() as f64
        },
        approvals_per_step: r
            .iter()
            .map(|t| (t.approvals + t.corrections + t.rejections) as f64)
            .sum::<f64>()
            / steps as f64,
        asked_fraction: rate(
            r.iter().map(|t| t.reviews_asked as usize).sum(),
            r.iter().map(|t| t.reviews as usize).sum(),
        ),
        reviews: r.iter().map(|t| t.reviews as usize).sum(),
        replanning_rate: r.iter().filter(|t| t.replans > 0).count() as f64 / nf,
        retries_per_episode: r.iter().map(|t| t.retries as f64).sum::<f64>() / nf,
        wall_s_per_episode: r.iter().map(|t| t.wall_s).sum::<f64>() / nf,
        failures,
        verifier: Verifier::of(r),
        tracking: r
            .iter()
            .filter_map(|t| t.tracking.as_ref())
            .fold(None, |acc, t| {
                let mut a: TrackingScore = acc.unwrap_or_default();
                a.add(t);
                Some(a)
            }),
    }
}

fn pct(v: (f64, f64, f64)) -> String {
    format!("{:.1} [{:.0}–{:.0}]", v.0 * 100.0, v.1 * 100.0, v.2 * 100.0)
}

/// The table (markdown), then the secondary metrics and per-trial lines.
pub fn markdown(
    task: Task,
    approval: &str,
    noise: &str,
    a: &Aggregate,
    r: &[TrialRecord],
) -> String {
    let mut s = String::new();
    let setting = if approval == "auto" {
        "ACE (w/o. human verification)"
    } else {
        "ACE (simulated human verification)"
    };
    match task {
        Task::Formula => {
            s.push_str("| Method | avg. FGS (max 20) | SR (%) [95% CI] | GA (%) [95% CI] |\n|---|---|---|---|\n");
            s.push_str(&format!(
                "| {setting} | {:.1} | {} | {} |\n",
                a.mean_fgs.unwrap_or(0.0),
                pct(a.success_rate),
                pct(a.grounding_accuracy)
            ));
        }
        Task::Retrieval => {
            s.push_str("| Method | SR (%) [95% CI] | GA (%) [95% CI] |\n|---|---|---|\n");
            s.push_str(&format!(
                "| {setting} | {} | {} |\n",
                pct(a.success_rate),
                pct(a.grounding_accuracy)
            ));
        }
    }
    s.push_str(&format!(
        "\n{} trials, approval `{approval}`, grounder noise {noise}\nstep grounding accuracy {:.1} %, reviews per step {:.2} (a person asked about {:.0} % of {} review rounds), replanning rate {:.0} %, retries per episode {:.2}, wall {:.1} s per episode\n",
        a.n, a.step_grounding_accuracy * 100.0, a.approvals_per_step, a.asked_fraction.0 * 100.0, a.reviews, a.replanning_rate * 100.0, a.retries_per_episode, a.wall_s_per_episode
    ));
    let v = &a.verifier;
    s.push_str(&format!(
        "verifier against the ground truth: {} true successes, {} false successes, {} missed, {} true failures (precision {:.1} %, recall {:.1} %)\n",
        v.true_successes, v.false_successes, v.missed_successes, v.true_failures, v.precision * 100.0, v.recall * 100.0
    ));
    if let Some(t) = &a.tracking {
        s.push_str(&format!(
            "tracker against the ground truth: {} tracks, {} frames, object shown on {}: mean IoU {:.3} (lost = 0), lost while shown {:.1} %, identity switches {}\n",
            t.tracks,
            t.frames,
            t.shown,
            t.mean_iou(),
            100.0 * t.lost_while_shown as f64 / t.shown.max(1) as f64,
            t.switches
        ));
    }
    if !a.failures.is_empty() {
        let f: Vec<String> = a.failures.iter().map(|(k, v)| format!("{k} {v}")).collect();
        s.push_str(&format!("failures by cause: {}\n", f.join(", ")));
    }
    for t in r {
        s.push_str(&format!(
            "  trial {:>2} seed {:>10} {} {}{} — \"{}\"{}\n",
            t.index,
            t.episode.seed,
            if t.success { "ok  " } else { "FAIL" },
            t.fgs
                .map(|f| format!("FGS {:>2} ", f.total))
                .unwrap_or_default(),
            if t.grounding_ok { "GA ok" } else { "GA miss" },
            t.episode.instruction,
            t.error
                .as_ref()
                .map(|e| format!(" [error: {e}]"))
                .unwrap_or_default(),
        ));
    }
    s
}
