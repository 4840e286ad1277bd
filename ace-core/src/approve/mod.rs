//! Approvers that ship with the core: automatic approval (no human in the loop) and the
//! calibrated approver (ask the human only when it matters), with the evidence they read and
//! the fit that calibrates them.

mod calibrated;
mod evidence;
mod fit;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

pub use calibrated::{CALIBRATED, CalibratedApprover, CalibratedConfig, Estimator};
pub use evidence::{CLIPPED_FOOTPRINT, FEATURES, PLACE_ON_OBJECTS_CONCERN, ReviewEvidence};
pub use fit::{ApprovalFit, RiskRow, Sample, binomial_cdf, samples_from_journal};

use crate::error::Result;
use crate::traits::{Approver, BackendInfo, Proposal, Verdict};

/// How an approver that decides on its own reached a verdict, journaled beside the review so a
/// run can be audited and a calibration fitted again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Audit {
    /// Whether a person (the wrapped approver) was asked.
    pub asked: bool,
    /// The estimated probability that the step succeeds as shown, if there was one.
    pub estimate: Option<f64>,
    /// The threshold it was compared with (`None`: nothing is approved without asking).
    pub threshold: Option<f64>,
    /// Why it asked, or why it did not, in words.
    pub reason: String,
}

/// Approves every mask at once: the paper's "without human verification" setting.
#[derive(Debug, Default, Clone, Copy)]
pub struct AutoApprover;

#[async_trait]
impl Approver for AutoApprover {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("auto", "approves every mask without a human", [])
    }

    fn is_human(&self) -> bool {
        false
    }

    async fn review(&self, _proposal: &Proposal) -> Result<Verdict> {
        Ok(Verdict::Approve)
    }
}
