//! `ace bench --sweep`: the approval-efficiency curve. The same trials (same seed, layouts,
//! phrasings and grounder noise) run once per point — `auto` (never ask: the paper's "w/o
//! human"), `oracle` (always ask: the paper's full ACE), or a threshold of the calibrated
//! approver asking the simulated human — and SR / GA are reported against the fraction of
//! review rounds the person was asked about.

use std::process::ExitCode;

use ace_core::Registry;
use ace_core::approve::CALIBRATED;
use anyhow::Context;

use super::bank::Bank;
use super::report::{Aggregate, aggregate};
use super::{BenchArgs, Children, bench_config, run_trials, trial, write_json};

/// One point of the curve.
#[derive(Debug, serde::Serialize)]
struct Point {
    /// As given: `auto`, `oracle` or the threshold.
    point: String,
    /// The `[approval]` kind it ran.
    approval: String,
    /// The calibrated approver's threshold.
    threshold: Option<f64>,
    aggregate: Aggregate,
}

pub(super) async fn run(
    args: &BenchArgs,
    registry: &Registry,
    bank: &Bank,
    engine: &trial::HandleSlot,
    children: &Children,
    caught: &crate::signals::Caught,
) -> anyhow::Result<ExitCode> {
    let mut points = Vec::new();
    for p in &args.sweep {
        let mut a = args.clone();
        a.sweep.clear();
        a.approval_threshold = None;
        match p.as_str() {
            "auto" | "oracle" => {
                a.approval = Some(p.clone());
                a.approval_fit = None;
            }
            t => {
                a.approval = Some(CALIBRATED.into());
                a.approval_threshold = Some(t.parse().context("--sweep threshold")?);
            }
        }
        let cfg = bench_config(&a, registry).with_context(|| format!("--sweep point {p}"))?;
        if !args.quiet {
            eprintln!("sweep point {p}:");
        }
        let Some(records) = run_trials(&a, &cfg, registry, bank, engine, children, caught).await?
        else {
            return Ok(caught
                .exit_code()
                .map(ExitCode::from)
                .unwrap_or(ExitCode::FAILURE));
        };
        points.push(Point {
            point: p.clone(),
            approval: a.approval.clone().unwrap_or_default(),
            threshold: a.approval_threshold,
            aggregate: aggregate(args.task, &records),
        });
    }
    let table = markdown(&points);
    let json_to_stdout = args.json.as_deref() == Some(std::path::Path::new("-"));
    if json_to_stdout {
        eprintln!("{table}");
    } else {
        println!("{table}");
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "task": args.task,
            "trials": args.trials,
            "seed": args.seed,
            "config": args.config,
            "fit": args.approval_fit,
            "points": points,
        });
        write_json(path, &json, "curve")?;
    }
    Ok(ExitCode::SUCCESS)
}

fn pct((v, lo, hi): (f64, f64, f64)) -> String {
    format!("{:.0} % [{:.0}–{:.0}]", v * 100.0, lo * 100.0, hi * 100.0)
}

fn markdown(points: &[Point]) -> String {
    let mut out = String::from(
        "| point | asked [95 % CI] | reviews | SR [95 % CI] | GA [95 % CI] | FGS | false successes |\n|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for p in points {
        let a = &p.aggregate;
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            match p.threshold {
                Some(t) => format!("calibrated ≥ {t}"),
                None => p.point.clone(),
            },
            pct(a.asked_fraction),
            a.reviews,
            pct(a.success_rate),
            pct(a.grounding_accuracy),
            a.mean_fgs.map_or("—".into(), |f| format!("{f:.1}")),
            a.verifier.false_successes,
        ));
    }
    out
}
