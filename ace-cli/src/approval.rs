//! `ace approval fit`: calibrate `[approval] kind = "calibrated"` on past runs' journals.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use ace_core::approve::{ApprovalFit, Sample, samples_from_journal};
use ace_core::memory::{JOURNAL_FILE, RunDirStore};
use ace_core::{MemoryStore, TaskId};
use anyhow::Context;
use clap::Subcommand;

/// `ace approval …`
#[derive(Debug, Subcommand)]
pub(crate) enum ApprovalCommand {
    /// Fit the calibrated approver on the journals under run directories (a run-dir
    /// memory's root, one task's directory, or a bench report's trials/): a logistic model of
    /// "the step succeeded as shown" on the review evidence, and the threshold that keeps the
    /// failures among auto-approved steps under `--target-risk` (Learn-then-Test).
    Fit {
        /// Run directories to read (searched for journal.jsonl files).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// The fit file to write (JSON; `[approval] fit` points at it).
        #[arg(short, long)]
        out: PathBuf,
        /// At most this fraction of auto-approved steps may fail.
        #[arg(long, default_value_t = 0.05)]
        target_risk: f64,
        /// The allowed probability that the chosen threshold misses the target.
        #[arg(long, default_value_t = 0.1)]
        delta: f64,
        /// One JSON summary on stdout instead of the text.
        #[arg(long)]
        json: bool,
    },
}

pub(crate) async fn approval(cmd: ApprovalCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        ApprovalCommand::Fit {
            runs,
            out,
            target_risk,
            delta,
            json,
        } => fit(&runs, &out, target_risk, delta, json).await,
    }
}

async fn fit(
    runs: &[PathBuf],
    out: &Path,
    target_risk: f64,
    delta: f64,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let mut journals = Vec::new();
    for r in runs {
        anyhow::ensure!(r.is_dir(), "{}: not a directory", r.display());
        find_journals(r, &mut journals)?;
    }
    anyhow::ensure!(
        !journals.is_empty(),
        "no {JOURNAL_FILE} under {}: give run directories (`[memory] kind = \"run-dir\"`, or `ace bench --report DIR`'s DIR/trials)",
        runs.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    journals.sort();
    let mut samples: Vec<Sample> = Vec::new();
    for task_dir in &journals {
        let (root, task) = match (task_dir.parent(), task_dir.file_name()) {
            (Some(root), Some(task)) => (root, task.to_string_lossy()),
            _ => continue,
        };
        let records = RunDirStore::new(root)
            .load(&TaskId::new(&*task))
            .await
            .with_context(|| format!("reading {}", task_dir.join(JOURNAL_FILE).display()))?;
        samples.extend(samples_from_journal(&records));
    }
    let fit = ApprovalFit::fit(&samples, target_risk, delta)
        .map_err(|e| anyhow::anyhow!("{} journals: {}", journals.len(), e.message()))?;
    let text = serde_json::to_string_pretty(&fit)?;
    let tmp = out.with_extension("json.tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
    let auto = fit.threshold.and_then(|t| {
        fit.risk_table
            .iter()
            .rfind(|r| r.threshold >= t)
            .map(|r| (r.approved, r.failures))
    });
    let (cal_n, _) = fit.calibration_samples;
    if json {
        let summary = serde_json::json!({
            "out": out,
            "journals": journals.len(),
            "samples": samples.len(),
            "succeeded": samples.iter().filter(|s| s.success).count(),
            "threshold": fit.threshold,
            "target_risk": target_risk,
            "delta": delta,
            "calibration_samples": cal_n,
            "calibration_auto_approved": auto.map(|a| a.0),
            "calibration_auto_failed": auto.map(|a| a.1),
            "brier": fit.brier,
            "ece": fit.ece,
        });
        println!("{summary}");
    } else {
        println!(
            "{} reviews from {} journals ({} succeeded as shown); fitted on {}, calibrated on {}",
            samples.len(),
            journals.len(),
            samples.iter().filter(|s| s.success).count(),
            fit.fit_samples.0,
            cal_n
        );
        println!(
            "calibration split: Brier {:.3}, ECE {:.3}",
            fit.brier, fit.ece
        );
        match (fit.threshold, auto) {
            (Some(t), Some((n, k))) => println!(
                "threshold {t:.3}: would approve {n} of {cal_n} calibration reviews without asking, {k} of them failed (target ≤ {:.0} % with probability ≥ {:.0} %)",
                target_risk * 100.0,
                (1.0 - delta) * 100.0
            ),
            _ => println!(
                "no threshold keeps failures under {:.0} % with probability ≥ {:.0} % on these runs: every step will be asked about (record more runs, or accept a higher --target-risk)",
                target_risk * 100.0,
                (1.0 - delta) * 100.0
            ),
        }
        println!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Every directory under `dir` (itself included) that holds a journal.
fn find_journals(dir: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    if dir.join(JOURNAL_FILE).is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let entry = entry?;
        if entry.file_type()?.is_dir() {
            find_journals(&entry.path(), out)?;
        }
    }
    Ok(())
}
