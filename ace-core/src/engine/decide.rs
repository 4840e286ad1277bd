//! The decision table: outcome + budgets → what to do next. Pure, so it is tested exhaustively.

use crate::config::EngineConfig;
use crate::error::{ErrorKind, Recovery};
use crate::memory::Attempts;
use crate::outcome::{Decision, Outcome, ReplanScope};

/// Decides after a verified outcome, given the step's budgets and the task's revisions so far.
///
/// A fault follows [`ErrorKind::recovery`]: temporary errors are retried within
/// `max_retries`, permanent perception errors (and temporary ones past their retries) are
/// replanned, everything else (hardware faults, safety limits, cancellations, bugs) aborts. A
/// revision past `max_replans` aborts too.
pub fn decide(outcome: &Outcome, used: &Attempts, replans: u32, cfg: &EngineConfig) -> Decision {
    let replan = |scope| {
        if replans >= cfg.max_replans {
            Decision::Abort {
                reason: format!("revision budget of {} used up", cfg.max_replans),
            }
        } else {
            Decision::Replan { scope }
        }
    };
    match outcome {
        Outcome::Succeeded { .. } => Decision::Advance,
        Outcome::GraspMissed => {
            if used.retries < cfg.max_retries {
                Decision::Retry
            } else {
                replan(ReplanScope::Global)
            }
        }
        Outcome::Dropped | Outcome::Misplaced { .. } => {
            if used.repairs < cfg.max_repairs {
                Decision::RepairMask
            } else {
                replan(ReplanScope::Global)
            }
        }
        Outcome::TargetLost => replan(ReplanScope::Global),
        Outcome::Rejected { .. } => {
            if used.rejections >= cfg.max_rejections {
                Decision::Abort {
                    reason: format!(
                        "the reviewer rejected this step {} times",
                        used.rejections + 1
                    ),
                }
            } else {
                replan(ReplanScope::Local)
            }
        }
        Outcome::Fault { error } => {
            let abort = || Decision::Abort {
                reason: error.message.clone(),
            };
            match error.kind.recovery(error.status) {
                Recovery::Retry if used.retries < cfg.max_retries => Decision::Retry,
                // Retries spent on a perception fault: another plan may ground it.
                Recovery::Retry if error.kind == ErrorKind::Perception => {
                    replan(ReplanScope::Global)
                }
                Recovery::Replan => replan(ReplanScope::Global),
                _ => abort(),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::{Error, ErrorReport};

    fn fault(e: Error) -> Outcome {
        Outcome::Fault {
            error: ErrorReport::from(&e),
        }
    }

    #[test]
    fn table() {
        let cfg = EngineConfig::default();
        let fresh = Attempts::default();
        let spent = Attempts {
            executions: 5,
            retries: cfg.max_retries,
            repairs: cfg.max_repairs,
            rejections: cfg.max_rejections,
            reopens: 0,
        };
        let d = |o: &Outcome, a: &Attempts, r: u32| decide(o, a, r, &cfg);
        assert_eq!(
            d(&Outcome::Succeeded { iou: 0.9 }, &fresh, 0),
            Decision::Advance
        );
        assert_eq!(d(&Outcome::GraspMissed, &fresh, 0), Decision::Retry);
        assert_eq!(
            d(&Outcome::GraspMissed, &spent, 0),
            Decision::Replan {
                scope: ReplanScope::Global
            }
        );
        assert_eq!(
            d(&Outcome::Misplaced { iou: 0.2 }, &fresh, 0),
            Decision::RepairMask
        );
        assert_eq!(d(&Outcome::Dropped, &fresh, 0), Decision::RepairMask);
        assert_eq!(
            d(&Outcome::TargetLost, &fresh, 0),
            Decision::Replan {
                scope: ReplanScope::Global
            }
        );
        let rej = Outcome::Rejected {
            feedback: "no".into(),
        };
        assert_eq!(
            d(&rej, &fresh, 0),
            Decision::Replan {
                scope: ReplanScope::Local
            }
        );
        assert!(matches!(d(&rej, &spent, 0), Decision::Abort { .. }));
        assert!(matches!(
            d(&Outcome::TargetLost, &fresh, cfg.max_replans),
            Decision::Abort { .. }
        ));
        let hw = fault(Error::new(ErrorKind::HardwareFault, "overload").temporary());
        assert!(matches!(d(&hw, &fresh, 0), Decision::Abort { .. }));
        let safety = fault(Error::new(ErrorKind::SafetyLimit, "x"));
        assert!(matches!(d(&safety, &fresh, 0), Decision::Abort { .. }));
        let timeout = fault(Error::new(ErrorKind::Timeout, "slow").temporary());
        assert_eq!(d(&timeout, &fresh, 0), Decision::Retry);
        assert!(matches!(d(&timeout, &spent, 0), Decision::Abort { .. }));
        let global = Decision::Replan {
            scope: ReplanScope::Global,
        };
        let perception = fault(Error::perception("zone not found"));
        assert_eq!(d(&perception, &fresh, 0), global);
        let flicker = fault(Error::perception("not in this frame").temporary());
        assert_eq!(d(&flicker, &fresh, 0), Decision::Retry);
        assert_eq!(d(&flicker, &spent, 0), global);
        let backend = fault(Error::backend("model failed"));
        assert!(matches!(d(&backend, &fresh, 0), Decision::Abort { .. }));
        // A bug is never retried, even marked temporary.
        let bug = fault(Error::unexpected("bug").temporary());
        assert!(matches!(d(&bug, &fresh, 0), Decision::Abort { .. }));
    }
}
