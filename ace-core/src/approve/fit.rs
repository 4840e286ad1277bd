//! Fitting the calibrated approver on past runs' journals.
//!
//! **Probability**: Platt scaling generalised to the evidence's features, i.e. an
//! L2-regularised logistic regression of "the step succeeded when executed as shown" on
//! [`ReviewEvidence::features`], fitted by Newton's method (iteratively reweighted least
//! squares). **Threshold**: Learn-then-Test (Angelopoulos, Bates, Candès, Jordan, Lei 2021):
//! on a calibration split the weights were not fitted on, a small family of thresholds (those
//! approving `n0`, `2·n0`, `4·n0`, … of its reviews) is tested, each with the exact binomial
//! p-value of "more than `target_risk` of the steps it auto-approves fail" at a Bonferroni
//! level `delta / K`; the lowest threshold that passes is chosen. With probability at least
//! `1 − delta` over the calibration runs, the chosen threshold's risk is at most
//! `target_risk`.
//!
//! A sample is the first review round of a step attempt: label 1 when the mask was approved
//! (by a person or automatically) and the attempt then succeeded, 0 when it was corrected or
//! rejected (a person said it was wrong) or the approved attempt failed. Attempts that ended
//! in a backend fault, or never reported, are left out.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::evidence::{FEATURES, ReviewEvidence};
use crate::error::{Error, Result};
use crate::memory::Record;
use crate::outcome::Outcome;

/// One labelled review.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// What the engine knew.
    pub evidence: ReviewEvidence,
    /// Whether the step succeeded as shown.
    pub success: bool,
}

/// The labelled reviews of one journal (see the module docs for what is a sample).
pub fn samples_from_journal(records: &[Record]) -> Vec<Sample> {
    let mut out = Vec::new();
    // Approved first rounds waiting for their attempt's report, by (step, attempt).
    let mut waiting: BTreeMap<(String, u32), ReviewEvidence> = BTreeMap::new();
    for r in records {
        match r {
            Record::Reviewed {
                step_id,
                attempt,
                round: 1,
                verdict,
                evidence,
                ..
            } => match verdict.as_str() {
                "approve" => {
                    waiting.insert((step_id.clone(), *attempt), evidence.clone());
                }
                "correct" | "reject" => out.push(Sample {
                    evidence: evidence.clone(),
                    success: false,
                }),
                _ => {}
            },
            Record::StepReported { report } => {
                let Some(evidence) = waiting.remove(&(report.step_id.clone(), report.attempt))
                else {
                    continue;
                };
                match &report.outcome {
                    Outcome::Fault { .. } => {}
                    o => out.push(Sample {
                        evidence,
                        success: matches!(o, Outcome::Succeeded { .. }),
                    }),
                }
            }
            _ => {}
        }
    }
    out
}

/// One row of the risk table: what auto-approving every estimate at or above `threshold`
/// did on the calibration split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RiskRow {
    /// The threshold.
    pub threshold: f64,
    /// Calibration samples it would auto-approve.
    pub approved: usize,
    /// Of those, the ones that failed.
    pub failures: usize,
}

/// A fitted calibration: what `ace approval fit` writes and `[approval] fit` points at (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ApprovalFit {
    /// How it was made, in words.
    pub method: String,
    /// The features, in the order of `weights`.
    pub features: Vec<String>,
    /// The logistic model's weights (the first is the bias).
    pub weights: Vec<f64>,
    /// The risk the threshold was chosen for.
    pub target_risk: f64,
    /// The allowed probability that the chosen threshold's risk is above `target_risk`.
    pub delta: f64,
    /// The chosen threshold; `None` when no threshold met the target (nothing is
    /// auto-approved).
    pub threshold: Option<f64>,
    /// Samples the weights were fitted on, and of them succeeded.
    pub fit_samples: (usize, usize),
    /// Samples the threshold was chosen on, and of them succeeded.
    pub calibration_samples: (usize, usize),
    /// Brier score of the estimates on the calibration split (lower is better; 0.25 is a coin).
    pub brier: f64,
    /// Expected calibration error on the calibration split (10 equal-width bins).
    pub ece: f64,
    /// The object classes the fit saw: a class outside them is always asked about on its
    /// first grounding in a task.
    pub classes: BTreeSet<String>,
    /// Every candidate threshold on the calibration split, highest first.
    pub risk_table: Vec<RiskRow>,
}

/// The L2 penalty on every weight but the bias.
const RIDGE: f64 = 1.0;

impl ApprovalFit {
    /// Fits on `samples`: every third sample (by position) goes to the calibration split, the
    /// rest fit the weights; `target_risk` and `delta` choose the threshold.
    pub fn fit(samples: &[Sample], target_risk: f64, delta: f64) -> Result<ApprovalFit> {
        if !(0.0..1.0).contains(&target_risk) || target_risk == 0.0 {
            return Err(Error::config(format!(
                "target risk {target_risk} is not in (0, 1)"
            )));
        }
        if !(0.0..1.0).contains(&delta) || delta == 0.0 {
            return Err(Error::config(format!("delta {delta} is not in (0, 1)")));
        }
        let (cal, fit): (Vec<_>, Vec<_>) =
            samples.iter().enumerate().partition(|(i, _)| i % 3 == 2);
        let fit: Vec<&Sample> = fit.into_iter().map(|(_, s)| s).collect();
        let cal: Vec<&Sample> = cal.into_iter().map(|(_, s)| s).collect();
        if fit.len() < 10 || cal.is_empty() {
            return Err(Error::config(format!(
                "{} labelled reviews are too few to fit (at least 15: run more episodes)",
                samples.len()
            )));
        }
        let weights = logistic(&fit)?;
        let mut out = ApprovalFit {
            method: "logistic regression (Platt scaling on the review evidence, L2 1.0, Newton) + \
                     Learn-then-Test threshold (doubling grid, Bonferroni, exact binomial p-values)"
                .into(),
            features: FEATURES.iter().map(|s| s.to_string()).collect(),
            weights,
            target_risk,
            delta,
            threshold: None,
            fit_samples: (fit.len(), fit.iter().filter(|s| s.success).count()),
            calibration_samples: (cal.len(), cal.iter().filter(|s| s.success).count()),
            brier: 0.0,
            ece: 0.0,
            classes: samples
                .iter()
                .filter_map(|s| s.evidence.class.clone())
                .collect(),
            risk_table: Vec::new(),
        };
        let scored: Vec<(f64, bool)> = cal
            .iter()
            .map(|s| (out.estimate(&s.evidence).unwrap_or(0.0), s.success))
            .collect();
        out.brier = scored
            .iter()
            .map(|(p, y)| (p - if *y { 1.0 } else { 0.0 }).powi(2))
            .sum::<f64>()
            / scored.len() as f64;
        out.ece = ece(&scored);
        out.risk_table = risk_table(&scored);
        out.threshold = threshold_for(&out.risk_table, target_risk, delta);
        Ok(out)
    }

    /// The estimated probability that the step succeeds as shown; `None` when the estimate
    /// is not a number.
    pub fn estimate(&self, e: &ReviewEvidence) -> Option<f64> {
        let x = e.features();
        let z: f64 = self.weights.iter().zip(&x).map(|(w, x)| w * x).sum();
        let p = sigmoid(z);
        p.is_finite().then_some(p)
    }

    /// The threshold the risk table gives for another target risk (same `delta`).
    pub fn threshold_for(&self, target_risk: f64) -> Option<f64> {
        threshold_for(&self.risk_table, target_risk, self.delta)
    }

    /// Reads a fit file, refusing one fitted on features this build does not compute.
    pub fn load(path: &std::path::Path) -> Result<ApprovalFit> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::config(format!("approval fit {}: {e}", path.display())))?;
        let fit: ApprovalFit = serde_json::from_str(&text).map_err(|e| {
            Error::config(format!(
                "approval fit {}: not a fit file ({e}); make one with `ace approval fit`",
                path.display()
            ))
        })?;
        if fit.features != FEATURES || fit.weights.len() != FEATURES.len() {
            return Err(Error::config(format!(
                "approval fit {}: fitted on features {:?} with {} weights; this build computes {:?} (fit again)",
                path.display(),
                fit.features,
                fit.weights.len(),
                FEATURES
            )));
        }
        if fit.weights.iter().any(|w| !w.is_finite()) {
            return Err(Error::config(format!(
                "approval fit {}: a weight is not a number",
                path.display()
            )));
        }
        Ok(fit)
    }
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// Newton's method on the L2-penalised log-likelihood; at most 50 steps.
fn logistic(samples: &[&Sample]) -> Result<Vec<f64>> {
    let d = FEATURES.len();
    let n = samples.len();
    let x = DMatrix::from_fn(n, d, |i, j| samples[i].evidence.features()[j]);
    let y = DVector::from_fn(n, |i, _| if samples[i].success { 1.0 } else { 0.0 });
    let mut penalty = DMatrix::identity(d, d) * RIDGE;
    penalty[(0, 0)] = 0.0;
    let mut w = DVector::zeros(d);
    for _ in 0..50 {
        let p = (&x * &w).map(sigmoid);
        let grad = x.transpose() * (&y - &p) - &penalty * &w;
        let s = p.map(|p| (p * (1.0 - p)).max(1e-9));
        let xs = DMatrix::from_fn(n, d, |i, j| x[(i, j)] * s[i]);
        // A tiny ridge on the bias too keeps the system solvable when a feature is constant.
        let hessian = x.transpose() * xs + &penalty + DMatrix::identity(d, d) * 1e-6;
        let step = hessian
            .cholesky()
            .map(|c| c.solve(&grad))
            .ok_or_else(|| Error::unexpected("the logistic fit's Hessian is not positive"))?;
        w += &step;
        if step.amax() < 1e-8 {
            break;
        }
    }
    Ok(w.iter().copied().collect())
}

fn ece(scored: &[(f64, bool)]) -> f64 {
    let mut bins = [(0.0f64, 0.0f64, 0usize); 10];
    for (p, y) in scored {
        let b = ((p * 10.0) as usize).min(9);
        bins[b].0 += p;
        bins[b].1 += if *y { 1.0 } else { 0.0 };
        bins[b].2 += 1;
    }
    bins.iter()
        .filter(|b| b.2 > 0)
        .map(|(p, y, _)| (p - y).abs())
        .sum::<f64>()
        / scored.len() as f64
}

/// Each distinct estimate as a threshold, highest first, with what it auto-approves.
fn risk_table(scored: &[(f64, bool)]) -> Vec<RiskRow> {
    let mut sorted = scored.to_vec();
    sorted.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut rows: Vec<RiskRow> = Vec::new();
    let (mut approved, mut failures) = (0, 0);
    for (i, (p, y)) in sorted.iter().enumerate() {
        approved += 1;
        failures += usize::from(!y);
        // Ties share a row: a threshold approves all of them or none.
        if sorted.get(i + 1).is_none_or(|next| next.0 < *p) {
            rows.push(RiskRow {
                threshold: *p,
                approved,
                failures,
            });
        }
    }
    rows
}

/// Learn-then-Test with a Bonferroni-corrected family: the thresholds that auto-approve
/// `n0`, `2·n0`, `4·n0`, … reviews and all of them (the grid depends on the estimates only,
/// never on the labels), each tested at `delta / K`; the lowest threshold whose test passes is
/// chosen. `n0` is the least count at which a test can pass at all (no failure among `n0`:
/// `(1 − target)^n0 ≤ delta / K`). Unlike a fixed sequence from the top, one early failure
/// among the few most confident reviews does not end the search.
fn threshold_for(table: &[RiskRow], target_risk: f64, delta: f64) -> Option<f64> {
    let total = table.last()?.approved;
    let grid = (1..=16).find_map(|k| {
        let n0 = ((delta / k as f64).ln() / (1.0 - target_risk).ln()).ceil() as usize;
        let mut counts: Vec<usize> = std::iter::successors(Some(n0.max(1)), |n| Some(n * 2))
            .take_while(|n| *n < total)
            .collect();
        counts.push(total);
        (counts.len() <= k).then_some((counts, k))
    });
    let (counts, k) = grid?;
    // The row of each grid count: the highest threshold approving at least that many (ties
    // share a row, so a row may approve more).
    counts
        .iter()
        .filter_map(|n| table.iter().find(|r| r.approved >= *n))
        .filter(|r| binomial_cdf(r.failures, r.approved, target_risk) <= delta / k as f64)
        .map(|r| r.threshold)
        .reduce(f64::min)
}

/// `P(X ≤ k)` for `X ~ Binomial(n, p)`, summed in log space.
pub fn binomial_cdf(k: usize, n: usize, p: f64) -> f64 {
    let (lp, lq) = (p.ln(), (1.0 - p).ln());
    let mut log_choose = 0.0f64;
    let mut total = 0.0;
    for i in 0..=k.min(n) {
        if i > 0 {
            log_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        total += (log_choose + i as f64 * lp + (n - i) as f64 * lq).exp();
    }
    total.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outcome::StepReport;

    fn sample(score: f32, contested: bool, success: bool) -> Sample {
        Sample {
            evidence: ReviewEvidence {
                grounding_score: Some(score),
                candidates: if contested { 2 } else { 1 },
                runner_up_score: contested.then_some(score + 0.05),
                class: Some("6 cube".into()),
                ..Default::default()
            },
            success,
        }
    }

    /// A world where contested groundings fail 80 % of the time and the rest about 1 %.
    fn world(n: usize) -> Vec<Sample> {
        (0..n)
            .map(|i| {
                let contested = i % 4 == 0;
                let fail = if contested { i % 5 != 0 } else { i % 100 == 7 };
                sample(0.9, contested, !fail)
            })
            .collect()
    }

    #[test]
    fn binomial_tail_matches_known_values() {
        assert!((binomial_cdf(0, 45, 0.05) - 0.95f64.powi(45)).abs() < 1e-12);
        // P(X ≤ 1), n = 10, p = 0.5: 11 / 1024.
        assert!((binomial_cdf(1, 10, 0.5) - 11.0 / 1024.0).abs() < 1e-12);
        assert!((binomial_cdf(10, 10, 0.3) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_fit_separates_what_fails_and_the_threshold_keeps_the_risk() {
        let samples = world(1200);
        let fit = ApprovalFit::fit(&samples, 0.05, 0.1).unwrap();
        let calm = fit.estimate(&sample(0.9, false, true).evidence).unwrap();
        let contested = fit.estimate(&sample(0.9, true, true).evidence).unwrap();
        assert!(calm > 0.9, "{calm}");
        assert!(contested < 0.5, "{contested}");
        let t = fit.threshold.expect("a threshold meets 5 %");
        assert!(t <= calm && t > contested, "{t}");
        // Its risk on the calibration split is within the target.
        let row = fit.risk_table.iter().find(|r| r.threshold == t).unwrap();
        assert!((row.failures as f64) / (row.approved as f64) <= 0.05);
        assert!(fit.brier < 0.15, "{}", fit.brier);
        assert!(fit.classes.contains("6 cube"));
        // A stricter target with the same table asks about everything.
        assert_eq!(fit.threshold_for(0.001), None);
    }

    #[test]
    fn one_early_failure_does_not_end_the_search() {
        // 1000 calibration reviews, highest estimate first: the very first one failed, then
        // none until the 500th, then one in three.
        let mut table = Vec::new();
        let mut failures = 0;
        for n in 1..=1000usize {
            failures += usize::from(n == 1 || (n > 500 && n % 3 == 0));
            table.push(RiskRow {
                threshold: 1.0 - n as f64 * 0.0005,
                approved: n,
                failures,
            });
        }
        // The grid is about 80, 160, 320, 640, 1000, each at 0.1 / K: 1 in ~320 passes, ~48 in
        // ~640 do not.
        let t = threshold_for(&table, 0.05, 0.1).expect("1 failure in 320 passes");
        let row = table.iter().find(|r| r.threshold == t).unwrap();
        assert!((300..=330).contains(&row.approved), "{row:?}");
        // A target no count can meet: nothing is approved without asking.
        assert_eq!(threshold_for(&table, 0.001, 0.1), None);
        assert_eq!(threshold_for(&[], 0.05, 0.1), None);
    }

    #[test]
    fn too_few_samples_or_a_bad_target_are_refused() {
        assert!(ApprovalFit::fit(&world(9), 0.05, 0.1).is_err());
        assert!(ApprovalFit::fit(&world(100), 0.0, 0.1).is_err());
        assert!(ApprovalFit::fit(&world(100), 0.05, 1.5).is_err());
    }

    #[test]
    fn a_fit_file_round_trips_and_foreign_features_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let fit = ApprovalFit::fit(&world(120), 0.1, 0.1).unwrap();
        let p = dir.path().join("fit.json");
        std::fs::write(&p, serde_json::to_string(&fit).unwrap()).unwrap();
        let back = ApprovalFit::load(&p).unwrap();
        assert_eq!(back.classes, fit.classes);
        assert_eq!(back.risk_table.len(), fit.risk_table.len());
        for (a, b) in back.weights.iter().zip(&fit.weights) {
            assert!((a - b).abs() < 1e-12);
        }
        let mut other = fit.clone();
        other.features[1] = "colour".into();
        std::fs::write(&p, serde_json::to_string(&other).unwrap()).unwrap();
        let e = ApprovalFit::load(&p).unwrap_err().to_string();
        assert!(e.contains("fit again"), "{e}");
        std::fs::write(&p, "{").unwrap();
        assert!(ApprovalFit::load(&p).is_err());
    }

    #[test]
    fn journal_samples_label_approvals_by_outcome_and_corrections_as_failures() {
        let reviewed = |step: &str, attempt, round, verdict: &str| Record::Reviewed {
            step_id: step.into(),
            attempt,
            round,
            verdict: verdict.into(),
            evidence: ReviewEvidence::default(),
            audit: None,
        };
        let report = |step: &str, attempt, outcome| Record::StepReported {
            report: StepReport {
                step_id: step.into(),
                description: String::new(),
                outcome,
                attempt,
                ticks: 0,
                grounding_score: 1.0,
            },
        };
        let records = vec![
            reviewed("s1", 1, 1, "correct"),
            // A later round of the same review is not a sample.
            reviewed("s1", 1, 2, "approve"),
            report("s1", 1, Outcome::Succeeded { iou: 0.9 }),
            reviewed("s2", 1, 1, "approve"),
            report("s2", 1, Outcome::Dropped),
            reviewed("s2", 2, 1, "approve"),
            report("s2", 2, Outcome::Succeeded { iou: 0.8 }),
            reviewed("s3", 1, 1, "abort"),
        ];
        let labels: Vec<bool> = samples_from_journal(&records)
            .iter()
            .map(|s| s.success)
            .collect();
        assert_eq!(labels, [false, false, true]);
    }
}
