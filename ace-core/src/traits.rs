//! The traits a backend implements. All are dyn-compatible: the engine holds trait objects chosen
//! at run time from the config.
//!
//! Each method's `# Behavior` section is its contract; the suites in `ace_testkit::behavior` check it.
//! Blocking work (serial I/O, physics, model inference) belongs on a backend-owned thread or
//! `spawn_blocking`, never on the async executor.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::frame::{Channels, Frame};
use crate::joints::{ActionChunk, JointCommand, JointLimits, JointState};
use crate::mask::{BinaryMask, GoalMask, PixelPoint};
use crate::memory::{DialogueTurn, ObjectRecord, Record, TaskId};
use crate::outcome::{ReplanScope, StepReport};
use crate::workflow::{ObjectId, SubGoal, Workflow};

/// Something a backend can do beyond its trait's minimum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Capability {
    /// Grounder: honours point prompts.
    PointPrompts,
    /// Grounder: can list the objects in a frame ([`Grounder::survey`]).
    Survey,
    /// Planner: reads the frame itself (a multimodal model).
    Vision,
    /// Camera: delivers depth.
    Depth,
    /// Camera: delivers per-pixel segmentation (simulation).
    Segmentation,
    /// Arm or camera: paced by the real world (hardware) rather than stepped.
    Realtime,
    /// Backend reads simulator ground truth (never available on a real robot).
    GroundTruth,
}

/// Who a backend is and what it can do.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct BackendInfo {
    /// The config `kind` it was built from, e.g. `"rules"`.
    pub kind: String,
    /// One line for people.
    pub description: String,
    /// What it can do beyond the minimum.
    pub capabilities: BTreeSet<Capability>,
}

impl BackendInfo {
    /// Info with a kind, a description and capabilities.
    pub fn new(
        kind: impl Into<String>,
        description: impl Into<String>,
        capabilities: impl IntoIterator<Item = Capability>,
    ) -> Self {
        BackendInfo {
            kind: kind.into(),
            description: description.into(),
            capabilities: capabilities.into_iter().collect(),
        }
    }

    /// Whether the backend has a capability.
    pub fn has(&self, c: Capability) -> bool {
        self.capabilities.contains(&c)
    }
}

// ---------------------------------------------------------------------------------------------
// Planner

/// The context `c` of a planning call: instruction, scene, dialogue. Built by the engine
/// (and by tests with [`PlanRequest::new`] and the `with_` methods); it may gain fields.
#[derive(Debug, Clone, Default)]
#[non_exhaustive]
pub struct PlanRequest {
    /// The user's instruction `u`.
    pub instruction: String,
    /// Objects in task memory (ids, names, attributes, positions, zones).
    pub objects: Vec<ObjectRecord>,
    /// Zones the workspace has, by name.
    pub zones: Vec<String>,
    /// Bounded dialogue history, oldest first.
    pub dialogue: Vec<DialogueTurn>,
    /// The current frame, for planners with [`Capability::Vision`].
    pub frame: Option<Arc<Frame>>,
}

impl PlanRequest {
    /// A request for an instruction, with no scene or dialogue yet.
    pub fn new(instruction: impl Into<String>) -> Self {
        PlanRequest {
            instruction: instruction.into(),
            ..Default::default()
        }
    }

    /// With the objects in task memory.
    pub fn with_objects(mut self, objects: Vec<ObjectRecord>) -> Self {
        self.objects = objects;
        self
    }

    /// With the workspace's zones.
    pub fn with_zones(mut self, zones: Vec<String>) -> Self {
        self.zones = zones;
        self
    }

    /// With the dialogue so far, oldest first.
    pub fn with_dialogue(mut self, dialogue: Vec<DialogueTurn>) -> Self {
        self.dialogue = dialogue;
        self
    }

    /// With the current frame.
    pub fn with_frame(mut self, frame: Arc<Frame>) -> Self {
        self.frame = Some(frame);
        self
    }
}

/// What changed, `Δ`, for a revision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "delta", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Delta {
    /// An execution report of the active step.
    Outcome {
        /// The report.
        report: StepReport,
    },
    /// The human rejected the active step's mask and said why.
    Feedback {
        /// The step the feedback is about.
        step_id: String,
        /// What they said.
        text: String,
    },
    /// The user said something while the task ran.
    UserMessage {
        /// What they said.
        text: String,
    },
    /// The scene no longer matches the plan (an object vanished, moved, appeared).
    SceneChange {
        /// What was observed.
        description: String,
    },
}

/// A revision request: `W' = R(W, Δ)`. Built by the engine (and by tests with
/// [`ReplanRequest::new`]); it may gain fields.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct ReplanRequest {
    /// Instruction, scene and dialogue as for planning.
    pub context: PlanRequest,
    /// The workflow as it stands (done steps included).
    pub workflow: Workflow,
    /// What changed.
    pub delta: Delta,
    /// Whether to revise the active step or every remaining step.
    pub scope: ReplanScope,
    /// Execution reports so far, oldest first.
    pub history: Vec<StepReport>,
}

impl ReplanRequest {
    /// A revision of `workflow` after `delta`, with no execution history.
    pub fn new(context: PlanRequest, workflow: Workflow, delta: Delta, scope: ReplanScope) -> Self {
        ReplanRequest {
            context,
            workflow,
            delta,
            scope,
            history: Vec::new(),
        }
    }

    /// With the execution reports so far, oldest first.
    pub fn with_history(mut self, history: Vec<StepReport>) -> Self {
        self.history = history;
        self
    }
}

/// A planner's answer: build it with [`Plan::new`] (it may gain fields).
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub struct Plan {
    /// The sub-goals: the whole workflow for `plan`, the replacement for `replan` (the active
    /// step for [`ReplanScope::Local`], every remaining step for [`ReplanScope::Global`]).
    /// Empty means nothing is left to do.
    pub steps: Vec<SubGoal>,
    /// What the planner tells the user (shown and kept in the dialogue).
    pub message: Option<String>,
}

impl Plan {
    /// A plan of these steps, with no message.
    pub fn new(steps: Vec<SubGoal>) -> Self {
        Plan {
            steps,
            message: None,
        }
    }

    /// With a message for the user.
    pub fn with_message(mut self, message: impl Into<String>) -> Self {
        self.message = Some(message.into());
        self
    }
}

/// Turns an instruction into a workflow and revises it.
#[async_trait]
pub trait Planner: Send + Sync {
    /// Who this planner is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// `W = P(u, c)`: the workflow for an instruction.
    ///
    /// # Behavior
    /// - Returns at least one step for an instruction it can carry out.
    /// - Only names objects present in `req.objects` (by `object_id`) when it names ids at all.
    /// - An instruction it cannot carry out is an [`ErrorKind::Unsupported`](crate::ErrorKind)
    ///   or [`ErrorKind::Perception`](crate::ErrorKind) error whose message says why, never an
    ///   empty plan.
    async fn plan(&self, req: &PlanRequest) -> Result<Plan>;

    /// `W' = R(W, Δ)`: a revision after an outcome, feedback, a user message or a scene change.
    ///
    /// # Behavior
    /// - For [`ReplanScope::Local`] returns the replacement of the active step (usually one).
    /// - For [`ReplanScope::Global`] returns every remaining step; an empty list means the task
    ///   is complete as it stands.
    /// - Takes the feedback text in `req.delta` into account.
    async fn replan(&self, req: &ReplanRequest) -> Result<Plan>;
}

// ---------------------------------------------------------------------------------------------
// Grounder

/// Whether a grounding query means an object or a workspace zone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum TargetKind {
    /// A movable object.
    #[default]
    Object,
    /// A named region of the workspace.
    Zone,
}

/// An open-vocabulary grounding query. Built by the engine (and by tests with
/// [`GroundQuery::new`]); it may gain fields.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub struct GroundQuery {
    /// What to find, e.g. `"the cube with the digit 7"`.
    pub text: String,
    /// Object or zone.
    pub target: TargetKind,
    /// Pixel prompts on the target (a human's click).
    pub points: Vec<PixelPoint>,
    /// The task-memory object meant, when known (a grounder may use it to keep identity).
    pub object_id: Option<ObjectId>,
}

impl GroundQuery {
    /// A query for `text`, an object or a zone.
    pub fn new(text: impl Into<String>, target: TargetKind) -> Self {
        GroundQuery {
            text: text.into(),
            target,
            ..Default::default()
        }
    }

    /// With pixel prompts on the target.
    pub fn with_points(mut self, points: Vec<PixelPoint>) -> Self {
        self.points = points;
        self
    }

    /// With the task-memory object meant.
    pub fn with_object_id(mut self, id: impl Into<ObjectId>) -> Self {
        self.object_id = Some(id.into());
        self
    }
}

/// One instance a grounder found: build it with [`Candidate::new`] (it may gain fields).
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Candidate {
    /// Its region in the queried frame.
    pub mask: BinaryMask,
    /// How well it matches the query, in `[0, 1]`.
    pub score: f32,
    /// What the grounder calls it.
    pub label: String,
    /// The grounder's own identity for it, when it has one.
    pub object_id: Option<ObjectId>,
    /// What the model said beyond the score, for logs and analysis (e.g. which of a
    /// segmenter's mask tokens this is and its raw predicted IoU). The engine does not read it.
    pub metadata: std::collections::BTreeMap<String, serde_json::Value>,
}

impl Candidate {
    /// A candidate region with its score and the grounder's name for it.
    pub fn new(mask: BinaryMask, score: f32, label: impl Into<String>) -> Self {
        Candidate {
            mask,
            score,
            label: label.into(),
            object_id: None,
            metadata: Default::default(),
        }
    }

    /// With the grounder's own identity for it.
    pub fn with_object_id(mut self, id: impl Into<ObjectId>) -> Self {
        self.object_id = Some(id.into());
        self
    }

    /// With one more metadata entry.
    pub fn with_metadata(
        mut self,
        key: impl Into<String>,
        value: impl Into<serde_json::Value>,
    ) -> Self {
        self.metadata.insert(key.into(), value.into());
        self
    }
}

/// Grounds text (and optional point prompts) into instance masks.
#[async_trait]
pub trait Grounder: Send + Sync {
    /// Who this grounder is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// Gets ready to segment: loads models, opens connections. The engine calls it when a task
    /// starts or resumes, before anything moves, so a missing or wrong model file fails the run
    /// at once instead of at the first grounding.
    ///
    /// # Behavior
    /// - Idempotent; `segment` without it still works (it loads on first use).
    /// - Errors name what could not be loaded (the file, the key).
    /// - The default does nothing.
    async fn connect(&self) -> Result<()> {
        Ok(())
    }

    /// Instance masks for a query in one frame, best first.
    ///
    /// # Behavior
    /// - Every mask has the frame's size.
    /// - Returns an empty list, not an error, when nothing matches.
    /// - Scores lie in `[0, 1]`, sorted descending.
    /// - With [`Capability::PointPrompts`], a candidate containing the prompt points ranks first.
    async fn segment(&self, frame: &Frame, query: &GroundQuery) -> Result<Vec<Candidate>>;

    /// The objects in a frame, with names and attributes, to seed task memory.
    ///
    /// # Behavior
    /// - Only with [`Capability::Survey`]; otherwise an [`ErrorKind::Unsupported`](crate::ErrorKind)
    ///   error (the default).
    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        let _ = frame;
        Err(crate::Error::unsupported(format!(
            "grounder `{}` cannot survey a scene",
            self.info().kind
        )))
    }
}

// ---------------------------------------------------------------------------------------------
// Tracker

/// The tracked goal mask on a new frame, or the news that the object is gone.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Track {
    /// The pick region moved with the object; the place region is unchanged.
    Visible {
        /// `M_{k,t}`.
        mask: GoalMask,
    },
    /// The object is not visible in this frame.
    Lost,
}

/// Follows the pick object of an approved mask frame by frame.
#[async_trait]
pub trait Tracker: Send + Sync {
    /// Who this tracker is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// `T_k = T_init(I_t, M_k)`: starts tracking the pick region of `mask`.
    ///
    /// # Behavior
    /// - Replaces any previous track.
    /// - An empty pick region is an [`ErrorKind::Perception`](crate::ErrorKind) error.
    async fn start(&mut self, frame: &Frame, mask: &GoalMask) -> Result<()>;

    /// `(T_k, M_{k,t+1}) = T_update(T_k, I_{t+1})`.
    ///
    /// # Behavior
    /// - Before `start`: an [`ErrorKind::NotReady`](crate::ErrorKind) error.
    /// - The returned mask keeps the place region of the started mask and has the frame's size.
    /// - `Track::Lost` when the object is not visible; tracking may resume on a later frame.
    async fn step(&mut self, frame: &Frame) -> Result<Track>;

    /// The images `step` reads, so the engine asks the camera for no more while it tracks.
    ///
    /// # Behavior
    /// - Constant for the backend's lifetime.
    /// - The default, [`Channels::ALL`], gets every image the camera gives; a tracker that
    ///   reads less says so and frames during execution may then lack the rest
    ///   (e.g. [`Frame::colour`] errors).
    fn reads(&self) -> Channels {
        Channels::ALL
    }
}

// ---------------------------------------------------------------------------------------------
// Vision-action policy

/// What the policy sees: `(I_t, q_t, M_{k,t})` and the arm it drives. Built by the engine (and
/// by tests with [`PolicyInput::new`]); it may gain fields.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct PolicyInput<'a> {
    /// The current frame `I_t`.
    pub frame: &'a Frame,
    /// The proprioceptive state `q_t`.
    pub joints: &'a JointState,
    /// The tracked goal mask `M_{k,t}`.
    pub mask: &'a GoalMask,
    /// The arm's joints and limits.
    pub arm: &'a ArmInfo,
    /// How many actions of the previous chunk were executed (receding horizon: the engine runs
    /// only a prefix of each chunk); 0 on the first call of a primitive.
    pub executed: usize,
}

impl<'a> PolicyInput<'a> {
    /// The first call of a primitive (`executed` 0).
    pub fn new(
        frame: &'a Frame,
        joints: &'a JointState,
        mask: &'a GoalMask,
        arm: &'a ArmInfo,
    ) -> Self {
        PolicyInput {
            frame,
            joints,
            mask,
            arm,
            executed: 0,
        }
    }

    /// After `n` actions of the previous chunk ran.
    pub fn with_executed(mut self, n: usize) -> Self {
        self.executed = n;
        self
    }
}

/// The task-agnostic vision-action policy `π_VA(I_t, q_t, M_{k,t}) → a_{t:t+K-1}`.
#[async_trait]
pub trait VaPolicy: Send + Sync {
    /// Who this policy is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// Forgets every internal queue before a new primitive.
    ///
    /// # Behavior
    /// - Idempotent; the next `act` starts the primitive from the beginning.
    async fn reset(&mut self) -> Result<()>;

    /// The next action chunk.
    ///
    /// # Behavior
    /// - Every command has one position per arm joint.
    /// - `done_hint` is set on the chunk after which the primitive is complete.
    /// - Never returns an empty chunk unless `done_hint` is set.
    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk>;

    /// The images `act` reads from [`PolicyInput::frame`] (the mask and joints always come).
    ///
    /// # Behavior
    /// - Constant for the backend's lifetime.
    /// - The default, [`Channels::ALL`], gets every image the camera gives.
    fn reads(&self) -> Channels {
        Channels::ALL
    }
}

// ---------------------------------------------------------------------------------------------
// Arm

/// An arm's joints, limits and pacing: build it with [`ArmInfo::new`] (it may gain fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ArmInfo {
    /// The config `kind`.
    pub kind: String,
    /// Arm joints in command order, with limits.
    pub joints: Vec<JointLimits>,
    /// Whether the arm has a gripper (commanded 0 closed … 1 open).
    pub has_gripper: bool,
    /// Time one command takes to execute (the control period).
    pub control_period: Duration,
    /// Paced by the real world (hardware); false for a lock-step simulator.
    pub realtime: bool,
}

impl ArmInfo {
    /// An arm of `kind` with these joints, a gripper, paced by `control_period`; `realtime` for
    /// hardware, false for a lock-step simulator.
    pub fn new(
        kind: impl Into<String>,
        joints: Vec<JointLimits>,
        has_gripper: bool,
        control_period: Duration,
        realtime: bool,
    ) -> Self {
        ArmInfo {
            kind: kind.into(),
            joints,
            has_gripper,
            control_period,
            realtime,
        }
    }
}

/// A robot arm under position control.
#[async_trait]
pub trait Arm: Send + Sync {
    /// The arm's joints, limits and pacing.
    ///
    /// # Behavior
    /// - Available before `connect`; constant afterwards.
    fn info(&self) -> ArmInfo;

    /// Opens the connection and brings the arm into a controllable state.
    ///
    /// # Behavior
    /// - Idempotent.
    /// - On failure nothing is left energised.
    async fn connect(&mut self) -> Result<()>;

    /// The current joint state.
    ///
    /// # Behavior
    /// - Before `connect`: an [`ErrorKind::NotReady`](crate::ErrorKind) error.
    async fn observe(&mut self) -> Result<JointState>;

    /// Sends one position command and returns what was actually sent after clamping.
    ///
    /// # Behavior
    /// - Targets outside the joint range or farther than `max_step` from the current position
    ///   are clamped, not refused; the returned command shows the clamped values.
    /// - A command with the wrong number of joints is an
    ///   [`ErrorKind::SafetyLimit`](crate::ErrorKind) error and nothing moves.
    /// - Faults the hardware reports are [`ErrorKind::HardwareFault`](crate::ErrorKind) errors
    ///   naming the joint.
    /// - A lock-step simulator advances by one control period per call.
    /// - A realtime arm paces: a call sends no sooner than one control period after the
    ///   previous call sent, so the loop cannot drive hardware faster than its period.
    async fn send(&mut self, cmd: &JointCommand) -> Result<JointCommand>;

    /// Stops motion and leaves the arm safe (holding or torque off, as the backend documents).
    ///
    /// # Behavior
    /// - Idempotent; succeeds when already stopped or never connected.
    /// - Called by the engine on every exit path: success, error, cancellation and panic.
    async fn stop(&mut self) -> Result<()>;
}

// ---------------------------------------------------------------------------------------------
// Camera

/// A source of frames.
#[async_trait]
pub trait Camera: Send + Sync {
    /// Who this camera is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// The latest frame.
    ///
    /// # Behavior
    /// - `sequence` increases with every call that returns a frame.
    /// - Intrinsics match the image size; depth and segmentation, when present, too.
    /// - A dropped frame is a temporary error; the next call may succeed.
    async fn capture(&mut self) -> Result<Frame>;

    /// The latest frame, carrying at least the images in `want` that this camera has.
    ///
    /// # Behavior
    /// - As [`Camera::capture`]; a camera may leave out what `want` does not name to save
    ///   work (a simulator renders fewer passes) and may include more.
    /// - The default calls `capture`.
    async fn capture_channels(&mut self, want: Channels) -> Result<Frame> {
        let _ = want;
        self.capture().await
    }
}

// ---------------------------------------------------------------------------------------------
// Approver (the human)

/// A mask awaiting human verification.
#[derive(Debug, Clone)]
pub struct Proposal {
    /// The sub-goal the mask grounds.
    pub step: SubGoal,
    /// The unified mask.
    pub mask: GoalMask,
    /// The frame it was made on.
    pub frame: Arc<Frame>,
    /// Execution attempt on this step (1 for the first).
    pub attempt: u32,
    /// Review round within the attempt (1 for the first).
    pub round: u32,
    /// The objects memory knows on the table, then the places (zones) it has located, numbered
    /// from 1 where they were last seen, so a person can answer "pick number 3" or "put it at
    /// number 10" instead of with pixels.
    pub marks: Vec<Mark>,
    /// What the engine knows about the mask beside the mask itself (scores, memory,
    /// geometry, history), for approvers that decide without a person.
    pub evidence: crate::approve::ReviewEvidence,
}

/// A numbered object on a review picture.
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    /// Its number on the picture (from 1).
    pub number: usize,
    /// The object's id in memory.
    pub object_id: crate::workflow::ObjectId,
    /// Its name ("6 cube").
    pub name: String,
    /// Where it was last seen (its region's centroid), camera pixels.
    pub at: PixelPoint,
    /// Whether it is a place (a zone of the workspace) rather than an object to pick.
    pub zone: bool,
}

/// A human's correction of a proposed mask.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Correction {
    /// Click points: re-ground the pick and/or the place target from them.
    Points {
        /// A point on the object to pick.
        pick: Option<PixelPoint>,
        /// Where the object should go (its centroid).
        place: Option<PixelPoint>,
    },
    /// A mask drawn by the human, used as it is.
    Mask(GoalMask),
    /// Negative clicks: "not this object". The pick target is grounded again from the step's
    /// text, leaving out every object under these points (and under earlier negative clicks
    /// of the same review).
    Exclude {
        /// Points on objects that are not the one to pick.
        points: Vec<PixelPoint>,
    },
}

/// What the human said about a proposal.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Verdict {
    /// Execute it.
    Approve,
    /// Fix it this way, then show it again.
    Correct(Correction),
    /// Wrong; here is why (goes to the planner).
    Reject {
        /// The sentence.
        feedback: String,
    },
    /// Stop the whole task.
    Abort {
        /// Why.
        reason: String,
    },
}

/// Human verification of masks before anything moves.
#[async_trait]
pub trait Approver: Send + Sync {
    /// Who this approver is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// Whether verdicts come from a person (or stand in for one); `false` for auto-approval.
    ///
    /// # Behavior
    /// - When true, the engine sends no arm command for a step before `review` returned
    ///   [`Verdict::Approve`].
    fn is_human(&self) -> bool {
        true
    }

    /// Shows a proposal and waits for a verdict.
    ///
    /// # Behavior
    /// - May take as long as the person takes; the engine cancels it on Ctrl-C.
    async fn review(&self, proposal: &Proposal) -> Result<Verdict>;

    /// Like [`review`](Approver::review), with the record of how an approver that decides on
    /// its own reached the verdict. The engine calls this one and journals the audit.
    ///
    /// # Behavior
    /// - The default calls `review` and returns no audit (the verdict is all there is).
    /// - An approver that may approve without asking returns an audit for every verdict,
    ///   asked or not.
    async fn review_audited(
        &self,
        proposal: &Proposal,
    ) -> Result<(Verdict, Option<crate::approve::Audit>)> {
        Ok((self.review(proposal).await?, None))
    }
}

// ---------------------------------------------------------------------------------------------
// Memory store

/// Persists the journal of a task, from which memory is rebuilt.
#[async_trait]
pub trait MemoryStore: Send + Sync {
    /// Who this store is.
    ///
    /// # Behavior
    /// - Cheap and constant for the backend's lifetime.
    fn info(&self) -> BackendInfo;

    /// Appends one record to a task's journal.
    ///
    /// # Behavior
    /// - Durable when it returns (a crash afterwards keeps the record).
    /// - Records come back from `load` in append order.
    async fn append(&self, task: &TaskId, record: &Record) -> Result<()>;

    /// Every record of a task, in append order; empty for an unknown task.
    ///
    /// # Behavior
    /// - A torn last line (a crash mid-write) is dropped, not an error.
    /// - A record that cannot be read, or a gap or repeat in the store's own numbering, is an
    ///   error naming where it is.
    async fn load(&self, task: &TaskId) -> Result<Vec<Record>>;

    /// Claims a task's journal for this store (this process) until the store is dropped.
    ///
    /// # Behavior
    /// - Called by the engine before it writes; `append` may claim implicitly.
    /// - Fails with [`ErrorKind::NotReady`](crate::error::ErrorKind::NotReady), naming the
    ///   holder, while another process holds the task; two runs never write one journal.
    /// - Repairs what a crash left (a torn last line) before anything is appended.
    /// - The default (stores whose journals live in one process) claims nothing.
    async fn claim(&self, task: &TaskId) -> Result<()> {
        let _ = task;
        Ok(())
    }

    /// Stores a side file (a mask PNG, an overlay) for people to look at.
    ///
    /// # Behavior
    /// - Returns where it went, relative to the task's own record (a run directory: `name`
    ///   itself), or `None` for stores that keep no files (the default).
    async fn put_artifact(
        &self,
        task: &TaskId,
        name: &str,
        bytes: &[u8],
    ) -> Result<Option<String>> {
        let _ = (task, name, bytes);
        Ok(None)
    }
}
