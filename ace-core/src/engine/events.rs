//! Typed events: every transition of the engine, with its evidence, on a broadcast channel.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::memory::{TaskId, TaskStatus};
use crate::outcome::{Decision, Outcome, ReplanScope, StepReport};

/// One engine transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Increasing per run.
    pub seq: u64,
    /// Time since the run started.
    pub at: Duration,
    /// The step it concerns, if any.
    pub step_id: Option<String>,
    /// What happened.
    pub kind: EventKind,
}

/// What happened, with its evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum EventKind {
    /// A task began (or resumed).
    TaskStarted {
        /// The instruction.
        instruction: String,
        /// Whether this continues a journal.
        resumed: bool,
    },
    /// Objects found in the first frame.
    SceneSurveyed {
        /// How many objects.
        objects: usize,
        /// How many zones.
        zones: usize,
    },
    /// The workflow was set or revised.
    Planned {
        /// `None` for the first plan.
        scope: Option<ReplanScope>,
        /// The remaining steps, described.
        steps: Vec<String>,
        /// What the planner said.
        message: Option<String>,
    },
    /// A step attempt began.
    StepStarted {
        /// The step, described.
        description: String,
        /// Execution attempt (1 for the first).
        attempt: u32,
    },
    /// The step was grounded into a mask.
    Grounded {
        /// Best pick candidate's score.
        pick_score: f32,
        /// Pick region pixels.
        pick_area: usize,
        /// Place region pixels.
        place_area: usize,
        /// Whether this is a repair from where the object is now.
        repaired: bool,
        /// Where the mask PNG was stored, if anywhere.
        artifact: Option<String>,
    },
    /// The mask went to review.
    ReviewRequested {
        /// Review round (1 for the first).
        round: u32,
    },
    /// The reviewer answered.
    Reviewed {
        /// `approve`, `correct`, `reject` or `abort`.
        verdict: String,
        /// What they said, for rejections and aborts.
        feedback: Option<String>,
        /// How an approver that decides on its own decided (`None` for the others).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        audit: Option<crate::approve::Audit>,
    },
    /// The tracker started on the approved mask: execution follows.
    TrackingStarted {
        /// The grounder's identity of the object to pick, when it has one.
        object_id: Option<String>,
        /// Centroid of the approved pick region.
        pick_centroid: Option<crate::mask::PixelPoint>,
        /// Centroid of the approved place footprint (all of it, also where the pick region hides
        /// it in the unified mask).
        place_centroid: Option<crate::mask::PixelPoint>,
    },
    /// One chunk of actions ran.
    ChunkExecuted {
        /// Actions sent from this chunk.
        actions: usize,
        /// Control ticks so far in this execution.
        ticks: u32,
        /// Whether any command was clamped by the arm.
        clamped: bool,
        /// Whether the tracker had the object on the last frame.
        tracked: bool,
    },
    /// Execution ended and the outcome was verified.
    Verified {
        /// The outcome.
        outcome: Outcome,
        /// Object-to-place-region IoU.
        place_iou: f32,
        /// Object-to-original-pick-region IoU.
        pick_iou: f32,
    },
    /// The engine decided.
    Decided {
        /// The decision.
        decision: Decision,
        /// Retries used on the step.
        retries: u32,
        /// Repairs used on the step.
        repairs: u32,
        /// Revisions used in the task.
        replans: u32,
    },
    /// A fresh observation was compared with every done step (on resume, and before the task
    /// may succeed).
    Rechecked {
        /// Done steps checked.
        checked: usize,
        /// Steps found undone, with what the observation showed; they run again.
        reopened: Vec<(String, String)>,
    },
    /// The user said something while the task ran.
    UserMessage {
        /// What they said.
        text: String,
    },
    /// The arm paused (no command is sent until it goes on) or went on.
    Paused {
        /// `true` when it paused, `false` when it went on.
        paused: bool,
    },
    /// The arm was stopped (every exit path).
    ArmStopped {
        /// Why.
        reason: String,
    },
    /// The task ended.
    TaskFinished {
        /// How.
        status: TaskStatus,
    },
}

/// What a run did, for the CLI, the bench and people.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The task.
    pub task_id: TaskId,
    /// The instruction.
    pub instruction: String,
    /// How it ended.
    pub status: TaskStatus,
    /// Steps verified done.
    pub steps_done: usize,
    /// Steps in the final workflow (done and remaining).
    pub steps_planned: usize,
    /// Grasp retries in all.
    pub retries: u32,
    /// Mask repairs in all.
    pub repairs: u32,
    /// Revisions of the workflow.
    pub replans: u32,
    /// Reviews answered with approve.
    pub approvals: u32,
    /// Reviews answered with reject.
    pub rejections: u32,
    /// Reviews answered with a correction.
    pub corrections: u32,
    /// Review rounds in all (approved automatically or not).
    #[serde(default)]
    pub reviews: u32,
    /// Of those, the ones a person (or the simulated one) was asked about.
    #[serde(default)]
    pub reviews_asked: u32,
    /// Control ticks in all.
    pub ticks: u64,
    /// Wall time of the run, seconds.
    #[serde(rename = "wall_s", with = "secs")]
    pub wall: Duration,
    /// Wall time per stage (plan, survey, ground, review, track, execute, verify, recheck),
    /// seconds.
    #[serde(rename = "stage_time_s", with = "secs_map")]
    pub stage_time: BTreeMap<String, Duration>,
    /// Every execution report, oldest first.
    pub reports: Vec<StepReport>,
}

impl RunSummary {
    /// Whether the task succeeded.
    pub fn success(&self) -> bool {
        self.status == TaskStatus::Succeeded
    }
}

/// Durations as seconds (a number) on the wire, for scripts.
mod secs {
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let v = f64::deserialize(d)?;
        Duration::try_from_secs_f64(v).map_err(serde::de::Error::custom)
    }
}

/// A map of durations as seconds.
mod secs_map {
    use std::collections::BTreeMap;
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(
        m: &BTreeMap<String, Duration>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.collect_map(m.iter().map(|(k, v)| (k, v.as_secs_f64())))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<BTreeMap<String, Duration>, D::Error> {
        BTreeMap::<String, f64>::deserialize(d)?
            .into_iter()
            .map(|(k, v)| {
                Duration::try_from_secs_f64(v)
                    .map(|d| (k, d))
                    .map_err(serde::de::Error::custom)
            })
            .collect()
    }
}
