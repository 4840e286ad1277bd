//! What a step did ([`Outcome`]), what the engine does next ([`Decision`]), and the report the
//! planner reads ([`StepReport`]).

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, ErrorReport};

/// The verified result of executing one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Outcome {
    /// The object sits in the place region.
    Succeeded {
        /// Overlap of the object with the place region.
        iou: f32,
    },
    /// The object never left the pick region.
    GraspMissed,
    /// The object left the pick region but ended away from the place region.
    Dropped,
    /// The object ended near, but not in, the place region.
    Misplaced {
        /// Overlap of the object with the place region.
        iou: f32,
    },
    /// The object cannot be found any more.
    TargetLost,
    /// The human rejected the mask, with what they said.
    Rejected {
        /// The feedback sentence, for the planner.
        feedback: String,
    },
    /// A backend failed.
    Fault {
        /// The error, summarised.
        error: ErrorReport,
    },
}

impl Outcome {
    /// Short kebab-case name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Succeeded { .. } => "succeeded",
            Outcome::GraspMissed => "grasp-missed",
            Outcome::Dropped => "dropped",
            Outcome::Misplaced { .. } => "misplaced",
            Outcome::TargetLost => "target-lost",
            Outcome::Rejected { .. } => "rejected",
            Outcome::Fault { .. } => "fault",
        }
    }

    /// Whether the step succeeded.
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::Succeeded { .. })
    }

    /// The error kind of a fault.
    pub fn fault_kind(&self) -> Option<ErrorKind> {
        match self {
            Outcome::Fault { error } => Some(error.kind),
            _ => None,
        }
    }
}

/// How much of the workflow a revision may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplanScope {
    /// Revise the active step only (its grounding or choice of object).
    Local,
    /// Regenerate every remaining step.
    Global,
}

impl std::fmt::Display for ReplanScope {
    /// `local` or `global`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ReplanScope::Local => "local",
            ReplanScope::Global => "global",
        })
    }
}

/// What the engine does after an outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "decision", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Decision {
    /// Mark the step done and move to the next.
    Advance,
    /// Run the same step again with a fresh grounding.
    Retry,
    /// Re-ground the pick from where the object is now, keep the place target.
    RepairMask,
    /// Ask the planner for a revision.
    Replan {
        /// Local (active step) or global (remaining workflow).
        scope: ReplanScope,
    },
    /// Stop the task, arm stopped.
    Abort {
        /// Why.
        reason: String,
    },
}

impl Decision {
    /// Short kebab-case name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Decision::Advance => "advance",
            Decision::Retry => "retry",
            Decision::RepairMask => "repair-mask",
            Decision::Replan {
                scope: ReplanScope::Local,
            } => "replan-local",
            Decision::Replan {
                scope: ReplanScope::Global,
            } => "replan-global",
            Decision::Abort { .. } => "abort",
        }
    }
}

/// The execution report `PickPlace` returns for one attempt: what the planner sees as Δ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// The sub-goal's id.
    pub step_id: String,
    /// The sub-goal, described.
    pub description: String,
    /// The verified outcome.
    pub outcome: Outcome,
    /// Attempts made on this step so far (1 for the first).
    pub attempt: u32,
    /// Control ticks executed.
    pub ticks: u32,
    /// Pick-region score of the grounding.
    pub grounding_score: f32,
}
