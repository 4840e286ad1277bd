//! `[approval] kind = "calibrated"`: ask the person only about the masks that need it.
//!
//! For each proposal the approver estimates the probability that the step succeeds if executed
//! as shown — from a fit on past runs' journals ([`ApprovalFit`]), or without one from the
//! grounder's own score (meaningful when the grounder's scores are calibrated probabilities)
//! — and approves it without asking above a threshold. Everything else goes to the approver it
//! wraps (`[approval.ask]`: a terminal, the web console, the simulated human). Whatever it
//! decides is returned as an [`Audit`] that the engine journals beside the evidence.
//!
//! Always asked, whatever the estimate: a proposal without an estimate (missing or NaN), one
//! that fails the engine's own checks ([`ReviewEvidence::concerns`]), the first grounding in a
//! task of an object class the fit never saw, and every later round of a review a person has
//! started.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::Mutex;

use async_trait::async_trait;
use serde::Deserialize;

use super::Audit;
use super::fit::ApprovalFit;
use crate::error::{Error, Result};
use crate::traits::{Approver, BackendInfo, Proposal, Verdict};

/// The kind name.
pub const CALIBRATED: &str = "calibrated";

/// `[approval] kind = "calibrated"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CalibratedConfig {
    /// A fit file written by `ace approval fit` (JSON). Without one the estimate is the
    /// grounder's score of the pick candidate and `threshold` is required.
    #[serde(default)]
    pub fit: Option<PathBuf>,
    /// Auto-approve estimates at or above this (in `[0, 1]`); overrides the fit's threshold.
    #[serde(default)]
    pub threshold: Option<f64>,
    /// Choose the threshold from the fit's risk table for this target risk instead (the
    /// fraction of auto-approved steps allowed to fail).
    #[serde(default)]
    pub target_risk: Option<f64>,
    /// The approver asked when the estimate is not enough: a table with its own `kind` and
    /// keys, as `[approval]` would have.
    pub ask: toml::Table,
}

impl CalibratedConfig {
    /// The wrapped approver's kind and keys.
    pub fn ask_slot(&self) -> Result<(String, toml::Table)> {
        let mut keys = self.ask.clone();
        let kind = match keys.remove("kind") {
            Some(toml::Value::String(k)) => k,
            _ => {
                return Err(Error::config(
                    "[approval.ask] needs `kind = \"…\"`: the approver asked when the estimate is not enough",
                ));
            }
        };
        if kind == CALIBRATED {
            return Err(Error::config(
                "[approval.ask] kind = \"calibrated\": a calibrated approver cannot ask another one",
            ));
        }
        Ok((kind, keys))
    }
}

/// How the estimate is made.
#[derive(Debug, Clone, PartialEq)]
pub enum Estimator {
    /// The grounder's score of the pick candidate, as it is.
    GroundingScore,
    /// A logistic model fitted on journals.
    Fitted(ApprovalFit),
}

/// Auto-approves what it is confident about and asks `inner` about the rest.
pub struct CalibratedApprover {
    inner: Box<dyn Approver>,
    estimator: Estimator,
    threshold: Option<f64>,
    /// Classes a person approved in this task (so later groundings of them may go
    /// unasked).
    approved_classes: Mutex<BTreeSet<String>>,
}

impl std::fmt::Debug for CalibratedApprover {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CalibratedApprover")
            .field("inner", &self.inner.info().kind)
            .field("threshold", &self.threshold)
            .finish()
    }
}

impl CalibratedApprover {
    /// An approver asking `inner` below `threshold` (`None`: always ask).
    pub fn new(inner: Box<dyn Approver>, estimator: Estimator, threshold: Option<f64>) -> Self {
        CalibratedApprover {
            inner,
            estimator,
            threshold,
            approved_classes: Mutex::new(BTreeSet::new()),
        }
    }

    /// The estimator and threshold a config asks for, or a config error saying what is
    /// missing (checked by `ace check` too).
    pub fn plan(
        cfg: &CalibratedConfig,
        resolve: impl Fn(&std::path::Path) -> PathBuf,
    ) -> Result<(Estimator, Option<f64>)> {
        cfg.ask_slot()?;
        if cfg.threshold.is_some() && cfg.target_risk.is_some() {
            return Err(Error::config(
                "[approval] kind = \"calibrated\": give `threshold` or `target_risk`, not both",
            ));
        }
        if let Some(t) = cfg.threshold
            && !(0.0..=1.0).contains(&t)
        {
            return Err(Error::config(format!(
                "[approval] key `threshold`: {t} is not a probability in [0, 1]"
            )));
        }
        let Some(path) = &cfg.fit else {
            let t = cfg.threshold.ok_or_else(|| {
                Error::config(
                    "[approval] kind = \"calibrated\" without `fit` needs `threshold` (the grounder's score above which a mask is approved without asking)",
                )
            })?;
            if cfg.target_risk.is_some() {
                return Err(Error::config(
                    "[approval] key `target_risk` needs `fit`: the risk table comes from `ace approval fit`",
                ));
            }
            return Ok((Estimator::GroundingScore, Some(t)));
        };
        let fit = ApprovalFit::load(&resolve(path))?;
        let threshold = match (cfg.threshold, cfg.target_risk) {
            (Some(t), _) => Some(t),
            (None, Some(r)) => {
                if !(r > 0.0 && r < 1.0) {
                    return Err(Error::config(format!(
                        "[approval] key `target_risk`: {r} is not in (0, 1)"
                    )));
                }
                fit.threshold_for(r)
            }
            (None, None) => fit.threshold,
        };
        Ok((Estimator::Fitted(fit), threshold))
    }

    /// The estimate for a proposal, `None` when there is none or it is not a number.
    pub fn estimate(&self, p: &Proposal) -> Option<f64> {
        let e = &p.evidence;
        match &self.estimator {
            Estimator::GroundingScore => e.grounding_score.map(f64::from),
            Estimator::Fitted(fit) => fit.estimate(e),
        }
        .filter(|v| v.is_finite())
    }

    /// Why a proposal must go to the person (`None`: it may be approved without asking).
    fn must_ask(&self, p: &Proposal, estimate: Option<f64>) -> Option<String> {
        let e = &p.evidence;
        if p.round > 1 {
            return Some("a review a person has started stays with them".into());
        }
        let Some(est) = estimate else {
            return Some("no estimate (missing or not a number)".into());
        };
        if !e.concerns.is_empty() {
            return Some(format!("the engine's checks: {}", e.concerns.join("; ")));
        }
        let known = |c: &String| {
            matches!(&self.estimator, Estimator::Fitted(f) if f.classes.contains(c))
                || self.approved_classes.lock().unwrap().contains(c)
        };
        match &e.class {
            None => return Some("the object has no class to judge it by".into()),
            Some(c) if !known(c) => {
                return Some(format!(
                    "first grounding of \"{c}\", a class the calibration has not seen"
                ));
            }
            Some(_) => {}
        }
        match self.threshold {
            None => Some("no threshold meets the target risk".into()),
            Some(t) if est < t => Some(format!("estimate {est:.3} below threshold {t:.3}")),
            Some(_) => None,
        }
    }
}

#[async_trait]
impl Approver for CalibratedApprover {
    fn info(&self) -> BackendInfo {
        let inner = self.inner.info().kind;
        let how = match &self.estimator {
            Estimator::GroundingScore => "the grounder's score",
            Estimator::Fitted(_) => "a fit on past journals",
        };
        let at = self
            .threshold
            .map_or("never".to_string(), |t| format!("at {t:.3}"));
        BackendInfo::new(
            CALIBRATED,
            format!("approves without asking {at} (estimate: {how}), else asks `{inner}`"),
            [],
        )
    }

    fn is_human(&self) -> bool {
        self.inner.is_human()
    }

    async fn review(&self, proposal: &Proposal) -> Result<Verdict> {
        Ok(self.review_audited(proposal).await?.0)
    }

    async fn review_audited(&self, proposal: &Proposal) -> Result<(Verdict, Option<Audit>)> {
        let estimate = self.estimate(proposal);
        let mut audit = Audit {
            asked: false,
            estimate,
            threshold: self.threshold,
            reason: String::new(),
        };
        match self.must_ask(proposal, estimate) {
            None => {
                audit.reason = "estimate at or above the threshold".into();
                Ok((Verdict::Approve, Some(audit)))
            }
            Some(why) => {
                audit.asked = true;
                audit.reason = why;
                let verdict = self.inner.review(proposal).await?;
                if matches!(verdict, Verdict::Approve)
                    && let Some(c) = &proposal.evidence.class
                {
                    self.approved_classes.lock().unwrap().insert(c.clone());
                }
                Ok((verdict, Some(audit)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::approve::ReviewEvidence;
    use crate::frame::Frame;
    use crate::mask::{BBox, BinaryMask, GoalMask, PixelPoint};
    use crate::workflow::{ObjectQuery, PlaceSpec, SubGoal};

    /// A test double: a person who approves everything and counts the questions.
    #[derive(Default)]
    struct CountingPerson(std::sync::atomic::AtomicU32);

    #[async_trait]
    impl Approver for CountingPerson {
        fn info(&self) -> BackendInfo {
            BackendInfo::new("counting-test-double", "approves, counting", [])
        }
        async fn review(&self, _: &Proposal) -> Result<Verdict> {
            self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            Ok(Verdict::Approve)
        }
    }

    fn proposal(score: Option<f32>, class: &str, round: u32) -> Proposal {
        let pick = BinaryMask::rect(
            64,
            48,
            BBox {
                x0: 4,
                y0: 4,
                x1: 12,
                y1: 12,
            },
        );
        Proposal {
            step: SubGoal {
                id: "s1".into(),
                pick: ObjectQuery::object("cube_6", "the 6 cube"),
                place: PlaceSpec::Zone {
                    name: "slot 1".into(),
                },
                rationale: String::new(),
            },
            mask: GoalMask::compose(&pick, PixelPoint::new(40.0, 30.0)).unwrap(),
            frame: Arc::new(Frame::from_rgb("test", 1, image::RgbImage::new(64, 48))),
            attempt: 1,
            round,
            marks: Vec::new(),
            evidence: ReviewEvidence {
                grounding_score: score,
                class: Some(class.into()),
                ..Default::default()
            },
        }
    }

    fn approver(threshold: Option<f64>) -> (CalibratedApprover, Arc<CountingPerson>) {
        let person = Arc::new(CountingPerson::default());
        struct Shared(Arc<CountingPerson>);
        #[async_trait]
        impl Approver for Shared {
            fn info(&self) -> BackendInfo {
                self.0.info()
            }
            async fn review(&self, p: &Proposal) -> Result<Verdict> {
                self.0.review(p).await
            }
        }
        let a = CalibratedApprover::new(
            Box::new(Shared(person.clone())),
            Estimator::GroundingScore,
            threshold,
        );
        (a, person)
    }

    fn asked(p: &CountingPerson) -> u32 {
        p.0.load(std::sync::atomic::Ordering::SeqCst)
    }

    #[tokio::test]
    async fn a_new_class_is_asked_once_then_the_threshold_decides() {
        let (a, person) = approver(Some(0.8));
        let (v, audit) = a
            .review_audited(&proposal(Some(0.9), "6 cube", 1))
            .await
            .unwrap();
        let audit = audit.unwrap();
        assert!(matches!(v, Verdict::Approve) && audit.asked, "{audit:?}");
        assert!(audit.reason.contains("first grounding"), "{}", audit.reason);
        assert_eq!(audit.estimate, Some(0.9f32 as f64));
        assert_eq!(audit.threshold, Some(0.8));
        // The person approved a 6 cube: the next one above the threshold goes unasked…
        let (_, audit) = a
            .review_audited(&proposal(Some(0.9), "6 cube", 1))
            .await
            .unwrap();
        assert!(!audit.unwrap().asked);
        // …one below it does not.
        let (_, audit) = a
            .review_audited(&proposal(Some(0.5), "6 cube", 1))
            .await
            .unwrap();
        let audit = audit.unwrap();
        assert!(
            audit.asked && audit.reason.contains("below threshold"),
            "{audit:?}"
        );
        assert_eq!(asked(&person), 2);
    }

    #[tokio::test]
    async fn missing_estimates_concerns_and_later_rounds_are_always_asked() {
        let (a, person) = approver(Some(0.0));
        a.review_audited(&proposal(Some(0.9), "6 cube", 1))
            .await
            .unwrap();
        for (p, why) in [
            (proposal(None, "6 cube", 1), "no estimate"),
            (proposal(Some(f32::NAN), "6 cube", 1), "no estimate"),
            (proposal(Some(0.99), "6 cube", 2), "stays with them"),
            (
                {
                    let mut p = proposal(Some(0.99), "6 cube", 1);
                    p.evidence.concerns = vec!["the place region is empty".into()];
                    p
                },
                "the place region is empty",
            ),
        ] {
            let (_, audit) = a.review_audited(&p).await.unwrap();
            let audit = audit.unwrap();
            assert!(audit.asked && audit.reason.contains(why), "{audit:?}");
        }
        assert_eq!(asked(&person), 5);
        // No threshold: every proposal is asked about.
        let (never, person) = approver(None);
        never
            .review_audited(&proposal(Some(0.9), "6 cube", 1))
            .await
            .unwrap();
        let (_, audit) = never
            .review_audited(&proposal(Some(0.99), "6 cube", 1))
            .await
            .unwrap();
        assert!(audit.unwrap().reason.contains("no threshold"));
        assert_eq!(asked(&person), 2);
    }

    #[test]
    fn configs_say_what_is_missing() {
        let parse = |s: &str| toml::from_str::<CalibratedConfig>(s).unwrap();
        let plan = |s: &str| CalibratedApprover::plan(&parse(s), |p| p.to_path_buf());
        let e = plan("ask = { kind = \"oracle\" }").unwrap_err().to_string();
        assert!(e.contains("needs `threshold`"), "{e}");
        let e = plan("threshold = 1.5\nask = { kind = \"oracle\" }")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a probability"), "{e}");
        let e = plan("threshold = 0.5\ntarget_risk = 0.1\nask = { kind = \"oracle\" }")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not both"), "{e}");
        let e = plan("threshold = 0.5\nask = { mode = \"x\" }")
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs `kind"), "{e}");
        let e = plan("fit = \"/nonexistent/fit.json\"\nask = { kind = \"oracle\" }")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/fit.json"), "{e}");
        let ok = plan("threshold = 0.7\nask = { kind = \"oracle\" }").unwrap();
        assert_eq!(ok, (Estimator::GroundingScore, Some(0.7)));
    }
}
