//! The journal's grammar, checked on replay.
//!
//! ```text
//! journal  = task-started body* [task-finished]
//! body     = workflow-set | mask-set | tracking | attempts-set | reviewed | step-reported
//!          | advanced | reopened | object-upserted | appearance-stored | said | interrupted
//! ```
//!
//! with these rules: the first `workflow-set` has no scope and every later one has one;
//! `mask-set`, `attempts-set`, `reviewed`, `step-reported` and `advanced` name the active step; `reopened`
//! names a done step; nothing follows `task-finished`.

use std::fmt;

use super::{Memory, Record};
use crate::error::{Error, ErrorKind};
use crate::workflow::StepStatus;

/// A journal record that breaks the grammar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JournalError {
    /// 1-based position of the record (its line in a JSONL journal).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for JournalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "journal record {}: {}", self.line, self.message)
    }
}

impl std::error::Error for JournalError {}

impl From<JournalError> for Error {
    fn from(e: JournalError) -> Self {
        Error::new(ErrorKind::Backend, e.to_string()).with_operation("journal replay")
    }
}

fn name(r: &Record) -> &'static str {
    match r {
        Record::TaskStarted { .. } => "task-started",
        Record::WorkflowSet { .. } => "workflow-set",
        Record::MaskSet { .. } => "mask-set",
        Record::StepEdited { .. } => "step-edited",
        Record::Tracking { .. } => "tracking",
        Record::AttemptsSet { .. } => "attempts-set",
        Record::StepReported { .. } => "step-reported",
        Record::Reviewed { .. } => "reviewed",
        Record::Advanced { .. } => "advanced",
        Record::Reopened { .. } => "reopened",
        Record::Interrupted { .. } => "interrupted",
        Record::ObjectUpserted { .. } => "object-upserted",
        Record::AppearanceStored { .. } => "appearance-stored",
        Record::Said { .. } => "said",
        Record::TaskFinished { .. } => "task-finished",
    }
}

/// Checks each record against the memory the records before it built, then applies it.
pub(super) fn replay_checked(records: &[Record]) -> Result<Memory, JournalError> {
    let mut m = Memory::default();
    let mut planned = false;
    let mut finished = false;
    for (i, r) in records.iter().enumerate() {
        let err = |message: String| JournalError {
            line: i + 1,
            message,
        };
        if finished {
            return Err(err(format!("`{}` after `task-finished`", name(r))));
        }
        if i == 0 && !matches!(r, Record::TaskStarted { .. }) {
            return Err(err(format!(
                "a journal starts with `task-started`, not `{}`",
                name(r)
            )));
        }
        let active = m.live.workflow.active().map(|g| g.id.clone());
        let must_be_active = |step: &str| {
            if active.as_deref() == Some(step) {
                Ok(())
            } else {
                Err(err(format!(
                    "`{}` for step `{step}`, but the active step is {}",
                    name(r),
                    active
                        .as_deref()
                        .map_or("none".to_string(), |a| format!("`{a}`"))
                )))
            }
        };
        match r {
            Record::TaskStarted { .. } if i > 0 => {
                return Err(err("a second `task-started`".into()));
            }
            Record::WorkflowSet { scope, .. } => {
                match (planned, scope) {
                    (false, Some(_)) => {
                        return Err(err("a revision before the first plan".into()));
                    }
                    (true, None) => return Err(err("a second first plan".into())),
                    _ => {}
                }
                planned = true;
            }
            Record::MaskSet { step_id, .. }
            | Record::StepEdited { step_id, .. }
            | Record::AttemptsSet { step_id, .. }
            | Record::Reviewed { step_id, .. }
            | Record::Advanced { step_id, .. } => must_be_active(step_id)?,
            Record::StepReported { report } => must_be_active(&report.step_id)?,
            Record::Reopened { step_id, .. } => {
                let done = m
                    .live
                    .workflow
                    .steps()
                    .iter()
                    .any(|s| s.status == StepStatus::Done && s.goal.id == *step_id);
                if !done {
                    return Err(err(format!(
                        "`reopened` for step `{step_id}`, which is not done"
                    )));
                }
            }
            Record::TaskFinished { .. } => finished = true,
            _ => {}
        }
        m.apply(r);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::TaskStatus;
    use crate::outcome::ReplanScope;
    use crate::workflow::{ObjectQuery, PlaceSpec, SubGoal, Workflow};

    fn started() -> Record {
        Record::TaskStarted {
            instruction: "make 7".into(),
            max_dialogue_turns: 4,
            origin: None,
        }
    }

    fn plan(ids: &[&str], scope: Option<ReplanScope>) -> Record {
        Record::WorkflowSet {
            workflow: Workflow::new(
                ids.iter()
                    .map(|id| SubGoal {
                        id: (*id).into(),
                        pick: ObjectQuery::text(*id),
                        place: PlaceSpec::Zone {
                            name: "slot 1".into(),
                        },
                        rationale: String::new(),
                    })
                    .collect(),
            ),
            scope,
        }
    }

    fn advanced(id: &str) -> Record {
        Record::Advanced {
            step_id: id.into(),
            placement: None,
        }
    }

    fn line_of(records: &[Record]) -> usize {
        replay_checked(records).unwrap_err().line
    }

    #[test]
    fn a_well_formed_journal_replays() {
        let records = vec![
            started(),
            plan(&["s1", "s2"], None),
            advanced("s1"),
            Record::Interrupted {
                reason: "SIGTERM".into(),
            },
            Record::Reopened {
                step_id: "s1".into(),
                reason: "moved".into(),
            },
            advanced("s1"),
            advanced("s2"),
            Record::TaskFinished {
                status: TaskStatus::Succeeded,
            },
        ];
        let m = replay_checked(&records).unwrap();
        assert!(m.live.workflow.is_finished());
        assert_eq!(m.live.interruptions, 1);
        assert_eq!(m.attempts("s1").reopens, 1);
    }

    #[test]
    fn records_that_break_the_grammar_are_named() {
        assert_eq!(line_of(&[plan(&["s1"], None)]), 1);
        assert_eq!(line_of(&[started(), started()]), 2);
        assert_eq!(
            line_of(&[started(), plan(&["s1"], None), plan(&["s1"], None)]),
            3
        );
        assert_eq!(
            line_of(&[started(), plan(&["s1"], Some(ReplanScope::Global))]),
            2
        );
        // A duplicated `advanced` names a step that is no longer active.
        let e = replay_checked(&[
            started(),
            plan(&["s1", "s2"], None),
            advanced("s1"),
            advanced("s1"),
        ])
        .unwrap_err();
        assert_eq!(e.line, 4);
        assert!(e.message.contains("active step is `s2`"), "{e}");
        // A person's edit names the active step; the step keeps its place and status.
        let edit = |id: &str| Record::StepEdited {
            step_id: id.into(),
            goal: SubGoal {
                id: id.into(),
                pick: ObjectQuery::object("cube_6", "the 6 cube"),
                place: PlaceSpec::Zone {
                    name: "slot 1".into(),
                },
                rationale: String::new(),
            },
        };
        let m = replay_checked(&[started(), plan(&["s1", "s2"], None), edit("s1")]).unwrap();
        assert_eq!(m.live.workflow.active().unwrap().pick.text, "the 6 cube");
        assert_eq!(m.live.workflow.cursor(), 0);
        assert_eq!(
            line_of(&[started(), plan(&["s1", "s2"], None), edit("s2")]),
            3
        );
        assert_eq!(
            line_of(&[
                started(),
                plan(&["s1"], None),
                Record::Reopened {
                    step_id: "s1".into(),
                    reason: String::new()
                }
            ]),
            3
        );
        assert_eq!(
            line_of(&[
                started(),
                Record::TaskFinished {
                    status: TaskStatus::Succeeded
                },
                plan(&["s1"], None)
            ]),
            3
        );
    }
}
