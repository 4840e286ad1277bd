//! The closed-loop workflow engine.
//!
//! Per step a typed state machine runs `Ground → Review → Track → Execute → Verify → Decide`.
//! Planning and the human's review run as their own tokio tasks, perception (camera + tracker)
//! and control (policy + arm) too; they meet through channels. Every change goes to memory as a
//! journaled [`Record`]; every transition goes out as an [`Event`]. The arm is stopped on every
//! exit path — success, error, abort, cancellation and panic — by the supervisor in
//! [`Engine::run`], which outlives the task that does the work.

mod artifacts;
mod control;
mod decide;
mod events;
mod evidence;
mod perception;
pub mod place;
mod recheck;
mod review;
mod step;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{Mutex, broadcast, mpsc};
use tokio_util::sync::CancellationToken;

pub use decide::decide;
pub use events::{Event, EventKind, RunSummary};

use crate::config::{EngineConfig, SyncMode};
use crate::error::{Error, ErrorKind, Result};
use crate::memory::{DialogueTurn, Memory, Record, RunOrigin, Speaker, TaskId, TaskStatus};
use crate::outcome::{Decision, Outcome, ReplanScope, StepReport};
use crate::registry::Stack;
use crate::spawn::AbortOnDrop;
use crate::traits::{
    Approver, Arm, ArmInfo, Camera, Capability, Delta, Grounder, MemoryStore, Plan, PlanRequest,
    Planner, ReplanRequest, Tracker, VaPolicy,
};
use crate::workflow::Workflow;
use perception::Perception;

fn spawn_child<T: Send + 'static>(
    fut: impl std::future::Future<Output = T> + Send + 'static,
) -> AbortOnDrop<T> {
    AbortOnDrop::new(tokio::spawn(fut))
}

/// Send side of a running engine: user messages and cancellation, from any task.
#[derive(Debug, Clone)]
pub struct EngineHandle {
    user_tx: mpsc::UnboundedSender<String>,
    cancel: CancellationToken,
    reason: Arc<std::sync::Mutex<Option<String>>>,
    pause: Arc<tokio::sync::watch::Sender<bool>>,
}

impl EngineHandle {
    /// Sends a user message; it reaches the planner as Δ after the current step.
    pub fn say(&self, text: impl Into<String>) {
        let _ = self.user_tx.send(text.into());
    }

    /// Cancels the run: the arm is stopped and the journal records an interruption, from which
    /// the task can be resumed.
    pub fn cancel(&self) {
        self.interrupt("cancelled");
    }

    /// Cancels the run saying why (e.g. `"SIGTERM"`); the journal's `interrupted` record keeps
    /// the reason.
    pub fn interrupt(&self, reason: impl Into<String>) {
        let mut r = self.reason.lock().unwrap_or_else(|p| p.into_inner());
        if r.is_none() {
            *r = Some(reason.into());
        }
        drop(r);
        self.cancel.cancel();
    }

    /// The cancellation token (to tie it to a signal handler).
    pub fn token(&self) -> CancellationToken {
        self.cancel.clone()
    }

    /// Pauses (`true`) or resumes (`false`) the arm: while paused the control loop sends no
    /// command (the arm holds where the last one put it) and planning, grounding and review go
    /// on; the pause takes effect before the next control tick. Cancelling still works.
    pub fn pause(&self, paused: bool) {
        self.pause.send_replace(paused);
    }

    /// Whether the arm is paused.
    pub fn is_paused(&self) -> bool {
        *self.pause.borrow()
    }
}

/// Sends events from any task of a run, numbering them in order.
#[derive(Clone)]
struct Emitter {
    tx: broadcast::Sender<Event>,
    seq: Arc<AtomicU64>,
    started: Instant,
}

impl Emitter {
    fn emit(&self, step_id: Option<&str>, kind: EventKind) {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        tracing::debug!(step = step_id, "{kind:?}");
        let _ = self.tx.send(Event {
            seq,
            at: self.started.elapsed(),
            step_id: step_id.map(str::to_string),
            kind,
        });
    }
}

/// Backends shared by the tasks of one run.
struct Parts {
    planner: Arc<dyn Planner>,
    grounder: Arc<dyn Grounder>,
    approver: Arc<dyn Approver>,
    store: Arc<dyn MemoryStore>,
    policy: Arc<Mutex<Box<dyn VaPolicy>>>,
    arm: Arc<Mutex<Box<dyn Arm>>>,
    arm_info: ArmInfo,
    config: EngineConfig,
    /// Whether the arm is paused (see [`EngineHandle::pause`]).
    pause: Arc<tokio::sync::watch::Sender<bool>>,
    /// The latest frame and tracked mask during execution (see [`Engine::watch_view`]).
    view: tokio::sync::watch::Sender<Option<LiveView>>,
}

/// What the camera shows during execution: the latest frame and the goal mask as the tracker
/// has it on that frame.
#[derive(Debug, Clone)]
pub struct LiveView {
    /// The step being executed.
    pub step_id: String,
    /// The frame.
    pub frame: Arc<crate::frame::Frame>,
    /// The tracked goal mask on it (the last one the tracker gave when it lost the object).
    pub mask: crate::mask::GoalMask,
    /// Whether the tracker had the object on this frame.
    pub tracked: bool,
}

/// The closed-loop engine over one stack.
pub struct Engine {
    parts: Arc<Parts>,
    camera_tracker: Option<(Box<dyn Camera>, Box<dyn Tracker>)>,
    events: broadcast::Sender<Event>,
    user_tx: mpsc::UnboundedSender<String>,
    user_rx: Option<mpsc::UnboundedReceiver<String>>,
    cancel: CancellationToken,
    cancel_reason: Arc<std::sync::Mutex<Option<String>>>,
    origin: Option<RunOrigin>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("planner", &self.parts.planner.info().kind)
            .field("arm", &self.parts.arm_info.kind)
            .field("config", &self.parts.config)
            .finish()
    }
}

/// How a run is entered.
enum Start {
    Fresh(String),
    Resume,
}

impl Engine {
    /// An engine over a built stack.
    pub fn new(stack: Stack) -> Self {
        let (events, _) = broadcast::channel(1024);
        let (user_tx, user_rx) = mpsc::unbounded_channel();
        let arm_info = stack.arm.info();
        Engine {
            parts: Arc::new(Parts {
                planner: Arc::from(stack.planner),
                grounder: Arc::from(stack.grounder),
                approver: Arc::from(stack.approver),
                store: Arc::from(stack.memory),
                policy: Arc::new(Mutex::new(stack.policy)),
                arm: Arc::new(Mutex::new(stack.arm)),
                arm_info,
                config: stack.engine,
                pause: Arc::new(tokio::sync::watch::Sender::new(false)),
                view: tokio::sync::watch::Sender::new(None),
            }),
            camera_tracker: Some((stack.camera, stack.tracker)),
            events,
            user_tx,
            user_rx: Some(user_rx),
            cancel: CancellationToken::new(),
            cancel_reason: Arc::new(std::sync::Mutex::new(None)),
            origin: None,
        }
    }

    /// Journals `origin` (seed and stack fingerprint) with a new task, and refuses to resume a
    /// task that was started with another.
    pub fn with_origin(mut self, origin: RunOrigin) -> Self {
        self.origin = Some(origin);
        self
    }

    /// A handle to send user messages and cancel.
    pub fn handle(&self) -> EngineHandle {
        EngineHandle {
            user_tx: self.user_tx.clone(),
            cancel: self.cancel.clone(),
            reason: self.cancel_reason.clone(),
            pause: self.parts.pause.clone(),
        }
    }

    /// Subscribes to the engine's events (subscribe before `run` to see them all).
    pub fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.events.subscribe()
    }

    /// The latest frame and tracked mask while a step executes, for a live view (`None`
    /// before the first execution). Updated on every frame the control loop sees; a watcher
    /// that reads less often just gets the newest.
    pub fn watch_view(&self) -> tokio::sync::watch::Receiver<Option<LiveView>> {
        self.parts.view.subscribe()
    }

    /// The memory store (to read the journal after a run).
    pub fn store(&self) -> Arc<dyn MemoryStore> {
        self.parts.store.clone()
    }

    /// Carries out an instruction as task `task`, to the end.
    ///
    /// Returns the summary for every ending the engine chose (success or abort); errors only
    /// when the run could not be carried out at all: interrupted (`Cancelled`; the journal says
    /// `interrupted` and [`Engine::resume`] continues it), a task of that name already exists or
    /// is held by another process (`NotReady`), the journal unwritable.
    pub async fn run(
        &mut self,
        task: TaskId,
        instruction: impl Into<String>,
    ) -> Result<RunSummary> {
        self.supervise(task, Start::Fresh(instruction.into())).await
    }

    /// Continues a task from its journal: memory is rebuilt from the checked journal, the scene
    /// is observed afresh and every done step re-verified against it (steps found undone run
    /// again), then the workflow goes on at the cursor. A task never planned is planned.
    pub async fn resume(&mut self, task: TaskId) -> Result<RunSummary> {
        self.supervise(task, Start::Resume).await
    }

    async fn supervise(&mut self, task: TaskId, start: Start) -> Result<RunSummary> {
        let (camera, tracker) = self
            .camera_tracker
            .take()
            .ok_or_else(|| Error::new(ErrorKind::NotReady, "an engine runs one task at a time"))?;
        let user_rx = self
            .user_rx
            .take()
            .ok_or_else(|| Error::new(ErrorKind::NotReady, "an engine runs one task at a time"))?;
        let (perception, perception_task) = Perception::spawn(camera, tracker);
        let owned = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let run = Run {
            owned: owned.clone(),
            parts: self.parts.clone(),
            task: task.clone(),
            mem: Memory::default(),
            perception,
            emitter: Emitter {
                tx: self.events.clone(),
                seq: Arc::new(AtomicU64::new(0)),
                started: Instant::now(),
            },
            started: Instant::now(),
            stage_time: BTreeMap::new(),
            user_rx,
            cancel: self.cancel.clone(),
            origin: self.origin.clone(),
            ticks: 0,
            approvals: 0,
            rejections: 0,
            corrections: 0,
            reviews: 0,
            reviews_asked: 0,
        };
        let worker = spawn_child(run.drive(start));
        let cancel = self.cancel.clone();
        let result = tokio::select! {
            r = worker.join() => match r {
                Ok((r, user_rx)) => {
                    self.user_rx = Some(user_rx);
                    r
                }
                Err(e) => Err(e),
            },
            _ = cancel.cancelled() => Err(Error::new(ErrorKind::Cancelled, "run cancelled")),
        };
        // The worker future is gone by now (finished or aborted on drop): stop the arm.
        let asked = self
            .cancel_reason
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        let reason = match (&result, asked) {
            (Ok(s), _) => format!("task ended: {}", s.status),
            (Err(e), Some(why)) if e.kind() == ErrorKind::Cancelled => {
                format!("interrupted: {why}")
            }
            (Err(e), _) => format!("run ended with error: {e}"),
        };
        let stop = self.parts.arm.lock().await.stop().await;
        self.emit_stopped(&reason);
        if let Ok((camera, tracker)) = perception_task.await {
            self.camera_tracker = Some((camera, tracker));
        }
        if let Err(e) = &result {
            // Say in the journal how the run ended: an interruption can be resumed, any other
            // error closes the task. A journal this run never wrote to (another process holds
            // it, it is unreadable) is left alone.
            let records = self.parts.store.load(&task).await.unwrap_or_default();
            let finished = matches!(records.last(), Some(Record::TaskFinished { .. }));
            let ours = owned.load(Ordering::SeqCst);
            if !records.is_empty() && !finished && ours {
                let record = if e.kind() == ErrorKind::Cancelled {
                    let reason = self
                        .cancel_reason
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .clone()
                        .unwrap_or_else(|| e.to_string());
                    Record::Interrupted { reason }
                } else {
                    Record::TaskFinished {
                        status: TaskStatus::Aborted {
                            reason: e.to_string(),
                        },
                    }
                };
                let _ = self.parts.store.append(&task, &record).await;
            }
        }
        stop?;
        result
    }

    fn emit_stopped(&self, reason: &str) {
        let _ = self.events.send(Event {
            seq: u64::MAX,
            at: Duration::ZERO,
            step_id: None,
            kind: EventKind::ArmStopped {
                reason: reason.to_string(),
            },
        });
    }
}

/// The state of one run, owned by the worker task.
struct Run {
    parts: Arc<Parts>,
    task: TaskId,
    mem: Memory,
    perception: Perception,
    emitter: Emitter,
    started: Instant,
    stage_time: BTreeMap<String, Duration>,
    user_rx: mpsc::UnboundedReceiver<String>,
    cancel: CancellationToken,
    origin: Option<RunOrigin>,
    // Set once this run may write the task's journal (claimed, and new or checked): only then
    // does the supervisor record how the run ended.
    owned: Arc<std::sync::atomic::AtomicBool>,
    ticks: u64,
    approvals: u32,
    rejections: u32,
    corrections: u32,
    reviews: u32,
    reviews_asked: u32,
}

impl Run {
    async fn drive(
        mut self,
        start: Start,
    ) -> (Result<RunSummary>, mpsc::UnboundedReceiver<String>) {
        let r = self.drive_inner(start).await;
        let r = r.map(|()| self.summary());
        (r, self.user_rx)
    }

    fn emit(&self, step_id: Option<&str>, kind: EventKind) {
        self.emitter.emit(step_id, kind);
    }

    fn emitter(&self) -> Emitter {
        self.emitter.clone()
    }

    fn add_stage(&mut self, stage: &str, since: Instant) {
        *self.stage_time.entry(stage.to_string()).or_default() += since.elapsed();
    }

    /// Journals a dialogue turn.
    async fn say(&mut self, speaker: Speaker, text: String) -> Result<()> {
        self.commit(Record::Said {
            turn: DialogueTurn { speaker, text },
        })
        .await
    }

    /// Journals a record, then applies it: memory never holds what the journal lacks.
    async fn commit(&mut self, record: Record) -> Result<()> {
        self.parts.store.append(&self.task, &record).await?;
        self.mem.apply(&record);
        Ok(())
    }

    async fn drive_inner(&mut self, start: Start) -> Result<()> {
        self.parts.store.claim(&self.task).await?;
        self.parts.arm.lock().await.connect().await?;
        self.parts.grounder.connect().await?;
        match start {
            Start::Fresh(instruction) => {
                if !self.parts.store.load(&self.task).await?.is_empty() {
                    return Err(Error::new(
                        ErrorKind::NotReady,
                        format!(
                            "task `{}` already exists: resume it, or give the new task another name",
                            self.task
                        ),
                    ));
                }
                self.owned.store(true, Ordering::SeqCst);
                self.commit(Record::TaskStarted {
                    instruction: instruction.clone(),
                    max_dialogue_turns: self.parts.config.dialogue_turns,
                    origin: self.origin.clone(),
                })
                .await?;
                self.say(Speaker::User, instruction.clone()).await?;
                self.emit(
                    None,
                    EventKind::TaskStarted {
                        instruction,
                        resumed: false,
                    },
                );
                let frame = self.perception.capture().await?;
                self.survey(&frame).await?;
                if !self.plan_first(frame).await? {
                    return Ok(());
                }
            }
            Start::Resume => {
                let records = self.parts.store.load(&self.task).await?;
                if records.is_empty() {
                    return Err(Error::new(
                        ErrorKind::NotReady,
                        format!("no journal for task `{}` to resume", self.task),
                    ));
                }
                self.mem = Memory::replay_checked(&records)?;
                if let (Some(want), Some(have)) = (&self.origin, &self.mem.live.origin)
                    && want != have
                {
                    return Err(Error::config(format!(
                        "task `{}` was started with seed {} on stack {}; this run has seed {} on stack {}: resume it with the same seed and stack file",
                        self.task, have.seed, have.stack, want.seed, want.stack
                    )));
                }
                self.emit(
                    None,
                    EventKind::TaskStarted {
                        instruction: self.mem.live.instruction.clone(),
                        resumed: true,
                    },
                );
                if self.mem.live.status != TaskStatus::Running {
                    // Its journal is closed; the scene now is another task's business.
                    return Err(Error::new(
                        ErrorKind::NotReady,
                        format!(
                            "task `{}` already finished ({:?}); nothing to resume",
                            self.task, self.mem.live.status
                        ),
                    ));
                }
                self.owned.store(true, Ordering::SeqCst);
                // The world may have changed while nobody watched: look again.
                let frame = self.perception.capture().await?;
                self.survey(&frame).await?;
                if self.mem.live.workflow.steps().is_empty() {
                    if !self.plan_first(frame).await? {
                        return Ok(());
                    }
                } else if !self.recheck(&frame).await? {
                    return Ok(());
                }
            }
        }
        self.walk().await
    }

    /// The first plan. `Ok(false)` when the task ended instead (journaled).
    async fn plan_first(&mut self, frame: Arc<crate::frame::Frame>) -> Result<bool> {
        let t = Instant::now();
        let req = self.plan_request(Some(frame));
        let planner = self.parts.planner.clone();
        let plan = self
            .call_planner(async move { planner.plan(&req).await })
            .await;
        self.add_stage("plan", t);
        match plan {
            Ok(plan) if !plan.steps.is_empty() => {
                self.set_plan(plan, None).await?;
                Ok(true)
            }
            Ok(plan) => {
                // Nothing to do is a result when the planner says why (a constraint no object
                // meets), and a failure when it does not.
                match plan.message {
                    Some(message) => {
                        self.say(Speaker::Planner, message.clone()).await?;
                        self.emit(
                            None,
                            EventKind::Planned {
                                scope: None,
                                steps: Vec::new(),
                                message: Some(message),
                            },
                        );
                        self.finish(TaskStatus::Succeeded).await?;
                    }
                    None => {
                        self.finish(TaskStatus::Aborted {
                            reason: "the planner returned an empty workflow".into(),
                        })
                        .await?;
                    }
                }
                Ok(false)
            }
            Err(e) if e.kind() == ErrorKind::Cancelled => Err(e),
            Err(e) => {
                self.finish(TaskStatus::Aborted {
                    reason: format!("planning failed: {e}"),
                })
                .await?;
                Ok(false)
            }
        }
    }

    async fn survey(&mut self, frame: &Arc<crate::frame::Frame>) -> Result<()> {
        if !self.parts.grounder.info().has(Capability::Survey) {
            return Ok(());
        }
        let t = Instant::now();
        let objects = self.parts.grounder.survey(frame).await?;
        let zones = objects.iter().filter(|o| o.is_zone()).count();
        for mut object in objects {
            // Where each zone is, when the grounder can say: review pictures number places too.
            if object.is_zone() && object.position.is_none() {
                let q = crate::traits::GroundQuery {
                    text: object.name.clone(),
                    target: crate::traits::TargetKind::Zone,
                    points: Vec::new(),
                    object_id: None,
                };
                match self.parts.grounder.segment(frame, &q).await {
                    Ok(c) => {
                        if let Some(best) = c.into_iter().find(|c| c.mask.size() == frame.size()) {
                            object.position = best.mask.centroid();
                            object.last_mask = Some(best.mask);
                        }
                    }
                    Err(e) => tracing::debug!("zone {} not located at survey: {e}", object.name),
                }
            }
            self.commit(Record::ObjectUpserted { object }).await?;
        }
        self.add_stage("survey", t);
        self.emit(
            None,
            EventKind::SceneSurveyed {
                objects: self.mem.objects.len() - zones,
                zones,
            },
        );
        Ok(())
    }

    fn plan_request(&self, frame: Option<Arc<crate::frame::Frame>>) -> PlanRequest {
        let (zones, objects): (Vec<_>, Vec<_>) = self
            .mem
            .objects
            .values()
            .cloned()
            .partition(|o| o.is_zone());
        PlanRequest {
            instruction: self.mem.live.instruction.clone(),
            objects,
            zones: zones.into_iter().map(|z| z.name).collect(),
            dialogue: self.mem.dialogue.turns(),
            frame: if self.parts.planner.info().has(Capability::Vision) {
                frame
            } else {
                None
            },
        }
    }

    /// Runs a planner call on its own task, bounded by the timeout and cancellation.
    async fn call_planner(
        &self,
        fut: impl std::future::Future<Output = Result<Plan>> + Send + 'static,
    ) -> Result<Plan> {
        // Validated to (0, 1 day]; a config built in code without validation cannot panic here.
        let timeout = Duration::try_from_secs_f64(self.parts.config.planner_timeout_s)
            .unwrap_or(Duration::from_secs(120))
            .min(Duration::from_secs(86_400));
        let child = spawn_child(tokio::time::timeout(timeout, fut));
        tokio::select! {
            r = child.join() => match r? {
                Ok(plan) => plan,
                Err(_) => Err(Error::new(ErrorKind::Timeout, format!("the planner took longer than {timeout:?}"))
                    .with_operation("Planner")),
            },
            _ = self.cancel.cancelled() => Err(Error::new(ErrorKind::Cancelled, "cancelled while planning")),
        }
    }

    async fn set_plan(&mut self, plan: Plan, scope: Option<ReplanScope>) -> Result<()> {
        let mut workflow = self.mem.live.workflow.clone();
        match scope {
            None => workflow = Workflow::new(plan.steps),
            Some(ReplanScope::Local) => workflow.replace_active(plan.steps),
            Some(ReplanScope::Global) => workflow.replace_remaining(plan.steps),
        }
        self.commit(Record::WorkflowSet { workflow, scope }).await?;
        if let Some(message) = &plan.message {
            self.say(Speaker::Planner, message.clone()).await?;
        }
        let steps = self
            .mem
            .live
            .workflow
            .remaining()
            .map(|s| s.describe())
            .collect();
        self.emit(
            None,
            EventKind::Planned {
                scope,
                steps,
                message: plan.message,
            },
        );
        Ok(())
    }

    async fn finish(&mut self, status: TaskStatus) -> Result<()> {
        self.commit(Record::TaskFinished {
            status: status.clone(),
        })
        .await?;
        self.emit(None, EventKind::TaskFinished { status });
        Ok(())
    }

    /// Walks the workflow from the cursor until it is done or the engine aborts.
    async fn walk(&mut self) -> Result<()> {
        let mut repair: Option<step::RepairFrom> = None;
        loop {
            if self.cancel.is_cancelled() {
                return Err(Error::new(ErrorKind::Cancelled, "run cancelled"));
            }
            let Some(goal) = self.mem.live.workflow.active().cloned() else {
                // Success means the task: every done step must hold on a fresh observation.
                let frame = self.perception.capture().await?;
                if !self.recheck(&frame).await? {
                    return Ok(());
                }
                if self.mem.live.workflow.active().is_some() {
                    continue;
                }
                return self.finish(TaskStatus::Succeeded).await;
            };
            let mut used = self.mem.attempts(&goal.id);
            used.executions += 1;
            self.commit(Record::AttemptsSet {
                step_id: goal.id.clone(),
                attempts: used,
            })
            .await?;
            self.emit(
                Some(&goal.id),
                EventKind::StepStarted {
                    description: goal.describe(),
                    attempt: used.executions,
                },
            );
            let (outcome, evidence) =
                match self.run_step(&goal, used.executions, repair.take()).await {
                    Ok(v) => v,
                    Err(e) if e.kind() == ErrorKind::Cancelled => {
                        if self.cancel.is_cancelled() {
                            return Err(e);
                        }
                        // The reviewer aborted.
                        return self
                            .finish(TaskStatus::Aborted {
                                reason: e.message().to_string(),
                            })
                            .await;
                    }
                    Err(e) => (
                        Outcome::Fault { error: (&e).into() },
                        step::Evidence::default(),
                    ),
                };
            // The step as it ended: a correction may have edited what it picks.
            let described = self
                .mem
                .live
                .workflow
                .active()
                .filter(|g| g.id == goal.id)
                .map_or_else(|| goal.describe(), |g| g.describe());
            let report = StepReport {
                step_id: goal.id.clone(),
                description: described,
                outcome: outcome.clone(),
                attempt: used.executions,
                ticks: evidence.ticks,
                grounding_score: evidence.grounding_score,
            };
            self.commit(Record::StepReported {
                report: report.clone(),
            })
            .await?;
            let decision = decide(&outcome, &used, self.mem.live.replans, &self.parts.config);
            self.emit(
                Some(&goal.id),
                EventKind::Decided {
                    decision: decision.clone(),
                    retries: used.retries,
                    repairs: used.repairs,
                    replans: self.mem.live.replans,
                },
            );
            match decision {
                Decision::Advance => {
                    self.commit(Record::Advanced {
                        step_id: goal.id.clone(),
                        placement: evidence.placement,
                    })
                    .await?;
                }
                Decision::Retry => {
                    used.retries += 1;
                    self.commit(Record::AttemptsSet {
                        step_id: goal.id.clone(),
                        attempts: used,
                    })
                    .await?;
                }
                Decision::RepairMask => {
                    used.repairs += 1;
                    self.commit(Record::AttemptsSet {
                        step_id: goal.id.clone(),
                        attempts: used,
                    })
                    .await?;
                    repair = evidence.repair;
                }
                Decision::Replan { scope } => {
                    let delta = match &outcome {
                        Outcome::Rejected { feedback } => {
                            used.rejections += 1;
                            self.commit(Record::AttemptsSet {
                                step_id: goal.id.clone(),
                                attempts: used,
                            })
                            .await?;
                            Delta::Feedback {
                                step_id: goal.id.clone(),
                                text: feedback.clone(),
                            }
                        }
                        Outcome::TargetLost => Delta::SceneChange {
                            description: format!(
                                "the object for step `{}` ({}) cannot be found",
                                goal.id, goal.pick.text
                            ),
                        },
                        _ => Delta::Outcome { report },
                    };
                    if let Err(reason) = self.replan(scope, delta).await? {
                        return self.finish(TaskStatus::Aborted { reason }).await;
                    }
                    continue;
                }
                Decision::Abort { reason } => {
                    return self.finish(TaskStatus::Aborted { reason }).await;
                }
            }
            // User messages reach the planner after the current step, as Δ.
            while let Ok(text) = self.user_rx.try_recv() {
                self.emit(None, EventKind::UserMessage { text: text.clone() });
                if let Err(reason) = self
                    .replan(ReplanScope::Global, Delta::UserMessage { text })
                    .await?
                {
                    return self.finish(TaskStatus::Aborted { reason }).await;
                }
            }
        }
    }

    /// Asks for a revision and applies it. `Ok(Err(reason))` means the task cannot go on.
    async fn replan(
        &mut self,
        scope: ReplanScope,
        delta: Delta,
    ) -> Result<std::result::Result<(), String>> {
        if self.mem.live.replans >= self.parts.config.max_replans {
            return Ok(Err(format!(
                "revision budget of {} used up",
                self.parts.config.max_replans
            )));
        }
        let text = match &delta {
            Delta::Feedback { text, .. } | Delta::UserMessage { text } => Some(text.clone()),
            _ => None,
        };
        if let Some(text) = text {
            self.say(Speaker::User, text).await?;
        }
        let frame = self.perception.capture().await.ok();
        let req = ReplanRequest {
            context: self.plan_request(frame),
            workflow: self.mem.live.workflow.clone(),
            delta,
            scope,
            history: self.mem.reports.clone(),
        };
        let t = Instant::now();
        let planner = self.parts.planner.clone();
        let plan = self
            .call_planner(async move { planner.replan(&req).await })
            .await;
        self.add_stage("plan", t);
        match plan {
            Ok(plan) => {
                if plan.steps.is_empty() && scope == ReplanScope::Local {
                    return Ok(Err(
                        "the planner dropped the active step without a replacement".into(),
                    ));
                }
                self.set_plan(plan, Some(scope)).await?;
                Ok(Ok(()))
            }
            Err(e) if e.kind() == ErrorKind::Cancelled => Err(e),
            Err(e) => Ok(Err(format!("revision failed: {e}"))),
        }
    }

    fn summary(&self) -> RunSummary {
        let attempts = self.mem.live.attempts.values();
        let (retries, repairs) = attempts.fold((0, 0), |(r, p), a| (r + a.retries, p + a.repairs));
        RunSummary {
            task_id: self.task.clone(),
            instruction: self.mem.live.instruction.clone(),
            status: self.mem.live.status.clone(),
            steps_done: self.mem.live.workflow.done().count(),
            steps_planned: self.mem.live.workflow.done().count()
                + self.mem.live.workflow.remaining().count(),
            retries,
            repairs,
            replans: self.mem.live.replans,
            approvals: self.approvals,
            rejections: self.rejections,
            corrections: self.corrections,
            reviews: self.reviews,
            reviews_asked: self.reviews_asked,
            ticks: self.ticks,
            wall: self.started.elapsed(),
            stage_time: self.stage_time.clone(),
            reports: self.mem.reports.clone(),
        }
    }

    fn lockstep(&self) -> bool {
        match self.parts.config.sync {
            SyncMode::Lockstep => true,
            SyncMode::FreeRunning => false,
            SyncMode::Auto => !self.parts.arm_info.realtime,
        }
    }
}
