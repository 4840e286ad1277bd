//! The paper's multi-timescale memory, event-sourced.
//!
//! [`Memory`] has four parts — live execution, task-scoped objects, appearance references and the
//! bounded dialogue — and changes only through [`Memory::apply`] of a [`Record`]. The engine
//! journals every record through a [`MemoryStore`](crate::traits::MemoryStore) before applying it,
//! so replaying a journal rebuilds exactly the memory a killed run had.

mod grammar;
mod store;

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

pub use grammar::JournalError;
pub use store::{InMemoryStore, JOURNAL_FILE, LOCK_FILE, RunDirStore};

use crate::mask::{BinaryMask, GoalMask, PixelPoint};
use crate::outcome::{ReplanScope, StepReport};
use crate::workflow::{ObjectId, SubGoal, Workflow};

/// Identity of one task (one instruction's run); names its journal.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TaskId(String);

impl TaskId {
    /// A task id from a string; only `[A-Za-z0-9._-]` is kept so it is safe as a directory name.
    pub fn new(s: impl AsRef<str>) -> Self {
        TaskId(
            s.as_ref()
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
                .collect(),
        )
    }
}

impl TaskId {
    /// The id as a string (also its directory name).
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for TaskId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// What a scene entry is: something to pick, or a region of the table to place into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum ObjectKind {
    /// A movable object.
    #[default]
    Object,
    /// A named region of the workspace (`slot_1`, `left_area`); never picked.
    Zone,
}

/// An object in task-scoped memory; its `id` survives corrections and re-grounding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ObjectRecord {
    /// Stable identity within the task.
    pub id: ObjectId,
    /// An object or a zone.
    #[serde(default)]
    pub kind: ObjectKind,
    /// Its main name, e.g. `"7 cube"`.
    pub name: String,
    /// Other names people used for it ("the seven", "that one").
    #[serde(default)]
    pub aliases: Vec<String>,
    /// Its role in the task ("first operand", "constraint satisfied").
    #[serde(default)]
    pub role: Option<String>,
    /// Attributes, e.g. `value = "7"`, `kind = "digit"`, `colour = "red"`.
    #[serde(default)]
    pub attributes: BTreeMap<String, String>,
    /// Its region on the last frame it was seen.
    #[serde(default)]
    pub last_mask: Option<BinaryMask>,
    /// Its centroid on the last frame it was seen.
    #[serde(default)]
    pub position: Option<PixelPoint>,
    /// The zone it lies in, when known.
    #[serde(default)]
    pub zone: Option<String>,
}

impl ObjectRecord {
    /// Whether it is a zone. Journals written by 0.1 marked zones with the attribute
    /// `kind = "zone"` instead of [`ObjectKind::Zone`]; they read the same.
    pub fn is_zone(&self) -> bool {
        self.kind == ObjectKind::Zone || self.attributes.get("kind").is_some_and(|k| k == "zone")
    }

    /// Whether `name` is its name or one of its aliases (case-insensitive).
    pub fn answers_to(&self, name: &str) -> bool {
        let n = name.trim().to_lowercase();
        self.name.to_lowercase() == n || self.aliases.iter().any(|a| a.to_lowercase() == n)
    }
}

/// A stored appearance reference (a crop) for re-acquiring a lost object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppearanceRef {
    /// The object.
    pub object_id: ObjectId,
    /// The frame the crop came from.
    pub frame_id: u64,
    /// Where the crop is stored (a run-directory artifact), when stored.
    pub artifact: Option<String>,
    /// Mean colour of the object's pixels, a cheap feature for re-identification.
    pub mean_rgb: [u8; 3],
}

/// Who said a dialogue turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Speaker {
    /// The person.
    User,
    /// The planner.
    Planner,
    /// The engine (execution reports).
    System,
}

/// One turn of the conversation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DialogueTurn {
    /// Who said it.
    pub speaker: Speaker,
    /// What was said.
    pub text: String,
}

/// Budgets used on one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Attempts {
    /// Executions of the step.
    pub executions: u32,
    /// Grasp retries.
    pub retries: u32,
    /// Mask repairs.
    pub repairs: u32,
    /// Rejections by the human.
    pub rejections: u32,
    /// Times the step was found undone by a later observation and reopened.
    #[serde(default)]
    pub reopens: u32,
}

/// What made a task: the seed and a fingerprint of the stack it ran on. A resume on another
/// seed or stack would act in another world, so it is refused.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunOrigin {
    /// The seed of the simulator and of seeded backends.
    pub seed: u64,
    /// [`StackConfig::fingerprint`](crate::config::StackConfig::fingerprint) of the stack.
    pub stack: String,
}

/// Where a verified step left its object: re-observation compares the scene against it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// The object placed, when the grounder gives identities.
    pub object_id: Option<ObjectId>,
    /// The object's region when the step was verified.
    pub region: BinaryMask,
    /// The zone it must stand in, when the step's target was a zone the person did not move.
    #[serde(default)]
    pub zone: Option<String>,
}

/// How the task ended, once it has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "kebab-case")]
pub enum TaskStatus {
    /// Still going (or killed mid-way).
    Running,
    /// Every step verified done.
    Succeeded,
    /// Stopped, with why.
    Aborted {
        /// The reason.
        reason: String,
    },
}

impl std::fmt::Display for TaskStatus {
    /// A person's words: `running`, `succeeded`, `aborted: <reason>`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TaskStatus::Running => f.write_str("running"),
            TaskStatus::Succeeded => f.write_str("succeeded"),
            TaskStatus::Aborted { reason } => write!(f, "aborted: {reason}"),
        }
    }
}

/// Live execution memory: the fast timescale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveState {
    /// The instruction being carried out.
    pub instruction: String,
    /// The workflow and its cursor.
    pub workflow: Workflow,
    /// The mask of the active step, once grounded.
    pub active_mask: Option<GoalMask>,
    /// Whether the tracker is following the active mask.
    pub tracking: bool,
    /// Per-step budgets, by step id.
    pub attempts: BTreeMap<String, Attempts>,
    /// Revisions so far.
    pub replans: u32,
    /// Where the task stands.
    pub status: TaskStatus,
    /// Seed and stack the task was started with (absent in journals that predate it).
    pub origin: Option<RunOrigin>,
    /// Where each done step left its object, by step id.
    pub placements: BTreeMap<String, Placement>,
    /// Interruptions (signals) the task has survived.
    pub interruptions: u32,
}

impl Default for LiveState {
    fn default() -> Self {
        LiveState {
            instruction: String::new(),
            workflow: Workflow::default(),
            active_mask: None,
            tracking: false,
            attempts: BTreeMap::new(),
            replans: 0,
            status: TaskStatus::Running,
            origin: None,
            placements: BTreeMap::new(),
            interruptions: 0,
        }
    }
}

/// The bounded dialogue: the oldest turns fall off past `max_turns`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dialogue {
    turns: VecDeque<DialogueTurn>,
    max_turns: usize,
}

impl Dialogue {
    /// An empty dialogue keeping at most `max_turns` turns.
    pub fn new(max_turns: usize) -> Self {
        Dialogue {
            turns: VecDeque::new(),
            max_turns: max_turns.max(1),
        }
    }

    /// Adds a turn, dropping the oldest past the bound.
    pub fn push(&mut self, turn: DialogueTurn) {
        self.turns.push_back(turn);
        while self.turns.len() > self.max_turns {
            self.turns.pop_front();
        }
    }

    /// The kept turns, oldest first.
    pub fn turns(&self) -> Vec<DialogueTurn> {
        self.turns.iter().cloned().collect()
    }

    /// How many turns are kept.
    pub fn len(&self) -> usize {
        self.turns.len()
    }

    /// Whether no turn is kept.
    pub fn is_empty(&self) -> bool {
        self.turns.is_empty()
    }
}

/// One change to memory; the journal is a sequence of these.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "record", rename_all = "kebab-case")]
pub enum Record {
    /// A task began.
    TaskStarted {
        /// The instruction.
        instruction: String,
        /// Dialogue bound for this task.
        max_dialogue_turns: usize,
        /// Seed and stack fingerprint.
        #[serde(default)]
        origin: Option<RunOrigin>,
    },
    /// The workflow was set by a plan or a revision.
    WorkflowSet {
        /// The whole workflow after the change.
        workflow: Workflow,
        /// `None` for the first plan; the scope for a revision.
        scope: Option<ReplanScope>,
    },
    /// The active step's mask (grounded, corrected or repaired).
    MaskSet {
        /// The step.
        step_id: String,
        /// The mask.
        mask: GoalMask,
    },
    /// A person's correction changed what the active step picks (the same step, its pick
    /// now naming the object they chose).
    StepEdited {
        /// The active step.
        step_id: String,
        /// The step as it is now.
        goal: SubGoal,
    },
    /// The tracker started or stopped following the active mask.
    Tracking {
        /// Whether it is tracking now.
        on: bool,
    },
    /// A step's budgets changed.
    AttemptsSet {
        /// The step.
        step_id: String,
        /// Its budgets now.
        attempts: Attempts,
    },
    /// A proposal of the active step was reviewed: the verdict, what the engine knew, and how
    /// an approver that decides on its own decided (the data `ace approval fit` learns from).
    Reviewed {
        /// The step.
        step_id: String,
        /// Its attempt (1 for the first).
        attempt: u32,
        /// The review round within the attempt (1 for the first).
        round: u32,
        /// `approve`, `correct`, `reject` or `abort`.
        verdict: String,
        /// What the engine knew.
        evidence: crate::approve::ReviewEvidence,
        /// How it was decided, when the approver says.
        #[serde(default)]
        audit: Option<crate::approve::Audit>,
    },
    /// An execution report.
    StepReported {
        /// The report.
        report: StepReport,
    },
    /// The active step was verified and the cursor moved on.
    Advanced {
        /// The step that is done.
        step_id: String,
        /// Where it left its object, for later re-observation.
        #[serde(default)]
        placement: Option<Placement>,
    },
    /// A done step was found undone by a fresh observation; it runs again before the steps
    /// that were pending.
    Reopened {
        /// The step.
        step_id: String,
        /// What the observation showed.
        reason: String,
    },
    /// The process was interrupted (a signal); the task is not over and can be resumed.
    Interrupted {
        /// What interrupted it.
        reason: String,
    },
    /// An object was added or updated in task memory.
    ObjectUpserted {
        /// The object as it is now.
        object: ObjectRecord,
    },
    /// An appearance reference was stored.
    AppearanceStored {
        /// The reference.
        appearance: AppearanceRef,
    },
    /// A dialogue turn.
    Said {
        /// The turn.
        turn: DialogueTurn,
    },
    /// The task ended.
    TaskFinished {
        /// How.
        status: TaskStatus,
    },
}

/// How many appearance references are kept per object (newest win).
pub const APPEARANCE_REFS_PER_OBJECT: usize = 4;

/// Everything the engine knows about the task, on four timescales.
#[derive(Debug, Clone, PartialEq)]
pub struct Memory {
    /// Live execution state.
    pub live: LiveState,
    /// Task-scoped objects, by id.
    pub objects: BTreeMap<ObjectId, ObjectRecord>,
    /// Appearance references, by object id, newest last.
    pub appearance: BTreeMap<ObjectId, Vec<AppearanceRef>>,
    /// Bounded dialogue history.
    pub dialogue: Dialogue,
    /// Every execution report, oldest first.
    pub reports: Vec<StepReport>,
}

impl Default for Memory {
    fn default() -> Self {
        Memory {
            live: LiveState::default(),
            objects: BTreeMap::new(),
            appearance: BTreeMap::new(),
            dialogue: Dialogue::new(20),
            reports: Vec::new(),
        }
    }
}

impl Memory {
    /// Rebuilds memory from a journal that follows the journal's grammar, or says which record
    /// (1-based, as the journal's line) breaks it and how.
    pub fn replay_checked(records: &[Record]) -> std::result::Result<Self, JournalError> {
        grammar::replay_checked(records)
    }

    /// Rebuilds memory from a journal, trusting it (see [`Memory::replay_checked`]).
    pub fn replay<'a>(records: impl IntoIterator<Item = &'a Record>) -> Self {
        let mut m = Memory::default();
        for r in records {
            m.apply(r);
        }
        m
    }

    /// Applies one record: the only way memory changes.
    pub fn apply(&mut self, record: &Record) {
        match record {
            Record::TaskStarted {
                instruction,
                max_dialogue_turns,
                origin,
            } => {
                *self = Memory {
                    dialogue: Dialogue::new(*max_dialogue_turns),
                    ..Memory::default()
                };
                self.live.instruction = instruction.clone();
                self.live.origin = origin.clone();
            }
            Record::WorkflowSet { workflow, scope } => {
                self.live.workflow = workflow.clone();
                self.live.active_mask = None;
                if scope.is_some() {
                    self.live.replans += 1;
                }
            }
            Record::MaskSet { mask, .. } => self.live.active_mask = Some(mask.clone()),
            Record::StepEdited { step_id, goal } => {
                if self
                    .live
                    .workflow
                    .active()
                    .is_some_and(|g| &g.id == step_id)
                {
                    self.live.workflow.edit_active(goal.clone());
                }
            }
            Record::Tracking { on } => self.live.tracking = *on,
            Record::AttemptsSet { step_id, attempts } => {
                self.live.attempts.insert(step_id.clone(), *attempts);
            }
            Record::StepReported { report } => self.reports.push(report.clone()),
            // The journal keeps reviews for audits and fits; memory has no use for them.
            Record::Reviewed { .. } => {}
            Record::Advanced { step_id, placement } => {
                // Checked replay ([`Memory::replay_checked`]) rejects an `advanced` for a step
                // that is not active; here it cannot fail.
                let _ = self.live.workflow.advance();
                self.live.active_mask = None;
                self.live.tracking = false;
                match placement {
                    Some(p) => self.live.placements.insert(step_id.clone(), p.clone()),
                    None => self.live.placements.remove(step_id),
                };
            }
            Record::Reopened { step_id, .. } => {
                let _ = self.live.workflow.reopen(step_id);
                self.live.placements.remove(step_id);
                self.live
                    .attempts
                    .entry(step_id.clone())
                    .or_default()
                    .reopens += 1;
            }
            Record::Interrupted { .. } => {
                self.live.interruptions += 1;
                self.live.tracking = false;
            }
            Record::ObjectUpserted { object } => {
                self.objects.insert(object.id.clone(), object.clone());
            }
            Record::AppearanceStored { appearance } => {
                let refs = self
                    .appearance
                    .entry(appearance.object_id.clone())
                    .or_default();
                refs.push(appearance.clone());
                if refs.len() > APPEARANCE_REFS_PER_OBJECT {
                    refs.remove(0);
                }
            }
            Record::Said { turn } => self.dialogue.push(turn.clone()),
            Record::TaskFinished { status } => self.live.status = status.clone(),
        }
    }

    /// The budgets used on a step so far.
    pub fn attempts(&self, step_id: &str) -> Attempts {
        self.live.attempts.get(step_id).copied().unwrap_or_default()
    }

    /// The object that answers to a name or alias.
    pub fn find_object(&self, name: &str) -> Option<&ObjectRecord> {
        self.objects.values().find(|o| o.answers_to(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workflow::{ObjectQuery, PlaceSpec};

    #[test]
    fn replay_rebuilds_state_and_bounds_dialogue() {
        let goal = SubGoal {
            id: "s1".into(),
            pick: ObjectQuery::text("7"),
            place: PlaceSpec::Zone {
                name: "slot 1".into(),
            },
            rationale: String::new(),
        };
        let mut records = vec![
            Record::TaskStarted {
                instruction: "make 7".into(),
                max_dialogue_turns: 2,
                origin: None,
            },
            Record::WorkflowSet {
                workflow: Workflow::new(vec![goal]),
                scope: None,
            },
            Record::ObjectUpserted {
                object: ObjectRecord {
                    id: "cube_7".into(),
                    name: "7 cube".into(),
                    aliases: vec!["seven".into()],
                    ..Default::default()
                },
            },
        ];
        for i in 0..3 {
            records.push(Record::Said {
                turn: DialogueTurn {
                    speaker: Speaker::User,
                    text: format!("t{i}"),
                },
            });
        }
        records.push(Record::Advanced {
            step_id: "s1".into(),
            placement: None,
        });
        let m = Memory::replay_checked(&records).unwrap();
        assert_eq!(m.live.instruction, "make 7");
        assert!(m.live.workflow.is_finished());
        assert_eq!(m.dialogue.len(), 2);
        assert_eq!(m.dialogue.turns()[0].text, "t1");
        assert_eq!(m.find_object("Seven").unwrap().id, "cube_7");
        // Records round-trip through JSON exactly.
        for r in &records {
            let line = serde_json::to_string(r).unwrap();
            let back: Record = serde_json::from_str(&line).unwrap();
            assert_eq!(&back, r);
        }
    }
}
