//! Approvers that ship with the core: automatic approval (no human in the loop).

use async_trait::async_trait;

use crate::error::Result;
use crate::traits::{Approver, BackendInfo, Proposal, Verdict};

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
