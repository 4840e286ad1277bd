//! One bench trial: build the stack for the episode, run the engine, score against the truth.

use std::collections::BTreeMap;

use ace_backends::sim::{SimTruth, sim_world};
use ace_backends::sim_oracle::{names::canonical_zone, zone_region};
use ace_core::{
    BuildContext, Engine, EventKind, Memory, Outcome, PlaceSpec, Registry, Slot, StackConfig,
    TaskId, TaskStatus,
};
use serde::{Deserialize, Serialize};

use super::bank::{Episode, Task};
use super::score::{Fgs, RoleRecord, evaluate, fine_grained};

/// One execution attempt as the bench saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttemptRecord {
    /// The step.
    pub step_id: String,
    /// Attempt number on that step.
    pub attempt: u32,
    /// The object the arm went for (the grounder's identity).
    pub object_id: Option<String>,
    /// The object the step meant.
    pub intended: Option<String>,
    /// Whether the approved pick region was on the intended object.
    pub pick_ok: bool,
    /// Whether the approved place region was in the intended zone.
    pub place_ok: bool,
    /// The verified outcome.
    pub outcome: String,
}

/// Why a failed trial failed (the first cause that applies).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// The planner failed or gave up.
    Planning,
    /// The reviewer stopped the task.
    Approval,
    /// A mask missed the intended object or place and was executed.
    Grounding,
    /// The object was lost.
    Tracking,
    /// Grasps missed or dropped, or the policy faulted.
    GraspPolicy,
    /// The engine believed success that the ground truth denies.
    Verification,
    /// Anything else.
    Other,
}

/// Everything recorded about one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Index in the run.
    pub index: usize,
    /// The task family.
    pub task: Task,
    /// What was drawn.
    pub episode: Episode,
    /// Where every cube started (id → x, y in metres).
    pub layout: BTreeMap<String, [f64; 2]>,
    /// Where every cube ended.
    pub final_positions: BTreeMap<String, [f64; 2]>,
    /// Success by the ground truth.
    pub success: bool,
    /// The engine's own ending.
    pub status: String,
    /// Formula: the fine-grained score.
    pub fgs: Option<Fgs>,
    /// Formula: per role.
    pub roles: Option<[RoleRecord; 3]>,
    /// Formula: the symbols in slots 1–3 at the end.
    pub final_slots: Option<[Option<String>; 3]>,
    /// Every executed attempt's mask was right (pick and place).
    pub grounding_ok: bool,
    /// Attempts.
    pub attempts: Vec<AttemptRecord>,
    /// Reviews approved / corrected / rejected.
    pub approvals: u32,
    /// Corrections by the reviewer.
    pub corrections: u32,
    /// Rejections by the reviewer.
    pub rejections: u32,
    /// Review rounds in all (approved without asking or not).
    #[serde(default)]
    pub reviews: u32,
    /// Of those, the ones the (simulated) person was asked about.
    #[serde(default)]
    pub reviews_asked: u32,
    /// Workflow revisions.
    pub replans: u32,
    /// Grasp retries.
    pub retries: u32,
    /// Steps in the final workflow.
    pub steps: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Why it failed, when it did.
    pub cause: Option<Cause>,
    /// A setup or run error, when there was one.
    pub error: Option<String>,
    /// The tracker's frames against the truth (`--score-tracker`).
    #[serde(default)]
    pub tracking: Option<super::probe::TrackingScore>,
}

fn positions(truth: &SimTruth) -> BTreeMap<String, [f64; 2]> {
    truth
        .objects
        .iter()
        .map(|o| (o.id.clone(), [o.position[0], o.position[1]]))
        .collect()
}

fn symbol_of(truth: &SimTruth, id: &str) -> Option<String> {
    truth.object(id).map(|o| o.symbol.clone())
}

/// Where an object placed on a footprint whose centroid is `place` stands, as a pixel: the
/// footprint is the pick region moved, so the object's standing point (its centre dropped to
/// the table) moves with it. The offset from region centroid to standing point is read from the
/// truth when the object is still where it started (`start`, its true centre then, against
/// `pick`, the approved pick region's centroid), and otherwise from the true camera model at the
/// zone (`half`: the object's centre height). The judge of a footprint: an object placed on it
/// stands there.
fn standing_pixel(
    frame: &ace_core::Frame,
    z: &ace_backends::sim::TruthZone,
    pick: Option<ace_core::PixelPoint>,
    place: ace_core::PixelPoint,
    start: Option<[f64; 3]>,
) -> Option<ace_core::PixelPoint> {
    let pose = frame.extrinsics?.inverse();
    let project = |x: f64, y: f64, h: f64| {
        frame
            .intrinsics
            .project(&(pose * nalgebra::Point3::new(x, y, h)))
    };
    let from_start = match (pick, start) {
        (Some(pick), Some([x, y, h])) => {
            let (centre, base) = (project(x, y, h)?, project(x, y, 0.0)?);
            // Still where it started: the approved region is on the object's start.
            (centre.distance(&pick) <= 3.0).then_some((base.x - pick.x, base.y - pick.y))
        }
        _ => None,
    };
    let (dx, dy) = match from_start {
        Some(d) => d,
        None => {
            let half = start.map_or(0.0, |p| p[2]);
            let (centre, base) = (
                project(z.centre[0], z.centre[1], z.centre[2] + half)?,
                project(z.centre[0], z.centre[1], z.centre[2])?,
            );
            (base.x - centre.x, base.y - centre.y)
        }
    };
    Some(ace_core::PixelPoint::new(place.x + dx, place.y + dy))
}

pub(crate) fn in_zone(truth: &SimTruth, id: &str, zone: &str) -> bool {
    match (
        truth.object(id),
        truth
            .zones
            .iter()
            .find(|z| canonical_zone(&z.name) == canonical_zone(zone)),
    ) {
        (Some(o), Some(z)) => !o.held && z.contains(o.position),
        _ => false,
    }
}

/// Where a running trial's engine handle is kept, so a signal can interrupt it.
pub type HandleSlot = std::sync::Arc<std::sync::Mutex<Option<ace_core::EngineHandle>>>;

/// Runs one trial of `cfg` (already set up for the bench) on `ep`; its engine's handle is put
/// in `handle` while it runs.
pub async fn run_trial(
    cfg: &StackConfig,
    registry: &Registry,
    task: Task,
    index: usize,
    ep: &Episode,
    handle: &HandleSlot,
    score_tracker: bool,
) -> anyhow::Result<TrialRecord> {
    let mut cfg = cfg.clone();
    let mut arm = cfg.slot(Slot::Arm).keys.clone();
    let mut layout = arm
        .get("layout")
        .and_then(|v| v.as_table().cloned())
        .unwrap_or_default();
    layout.insert(
        "cubes".into(),
        toml::Value::Array(
            ep.cubes
                .iter()
                .map(|c| toml::Value::String(c.clone()))
                .collect(),
        ),
    );
    arm.insert("layout".into(), toml::Value::Table(layout));
    let arm_kind = cfg.slot(Slot::Arm).kind.clone();
    cfg.set_slot(Slot::Arm, arm_kind, arm);
    // A trial's journal stays in memory, except for a report (`save_frames`, set only by
    // `--report`), whose run directories keep the overlays the page shows.
    if !cfg.engine.save_frames {
        cfg.set_slot(Slot::Memory, "in-memory", toml::Table::new());
    }
    registry.validate(&cfg)?;
    let ctx = BuildContext::new(cfg.base_dir.clone(), ep.seed);
    let mut stack = registry.build(&cfg, &ctx)?;
    let world = sim_world(&ctx, "ace bench")?;
    let tracking =
        score_tracker.then(|| std::sync::Arc::new(std::sync::Mutex::new(Default::default())));
    if let Some(score) = &tracking {
        let inner = stack.tracker;
        stack.tracker = Box::new(super::probe::TrackerProbe::new(
            inner,
            world.clone(),
            score.clone(),
        ));
    }
    // A second view of the same fixed camera, for the geometry of the grounding check.
    let mut camera = registry.build_camera(cfg.slot(Slot::Camera), &ctx)?;
    let frame = camera.capture().await?;
    let start = world.truth().await?;
    let layout = positions(&start);
    let mut engine = Engine::new(stack);
    *handle.lock().unwrap_or_else(|p| p.into_inner()) = Some(engine.handle());
    let collector = crate::events::Collector::start(engine.subscribe());
    let task_id = TaskId::new(format!("bench-{index}"));
    let result = engine.run(task_id.clone(), ep.instruction.clone()).await;
    let (events, missed) = collector.finish().await;
    anyhow::ensure!(
        missed == 0,
        "the bench missed {missed} of the run's events; its record of the trial would be wrong"
    );
    let truth = world.truth().await?;
    let final_positions = positions(&truth);
    let mem = Memory::replay(&engine.store().load(&task_id).await?);
    let goals = goals_by_id(&mem);

    // Attempts, from the event stream.
    let mut attempts: Vec<AttemptRecord> = Vec::new();
    let mut current: Option<(String, u32)> = None;
    for e in &events {
        match &e.kind {
            EventKind::StepStarted { attempt, .. } => {
                current = e.step_id.clone().map(|s| (s, *attempt))
            }
            EventKind::TrackingStarted {
                object_id,
                pick_centroid,
                place_centroid,
                ..
            } => {
                let Some((step, attempt)) = current.clone() else {
                    continue;
                };
                let goal = goals.get(&step);
                let intended = goal.and_then(|g| g.pick.object_id.clone());
                let pick_ok = intended.is_none() || intended == *object_id;
                let place_ok = match (goal.map(|g| &g.place), place_centroid) {
                    (Some(PlaceSpec::Zone { name }), Some(c)) => truth
                        .zones
                        .iter()
                        .find(|z| canonical_zone(&z.name) == canonical_zone(name))
                        .and_then(|z| {
                            let at_start = object_id
                                .as_deref()
                                .and_then(|id| start.object(id))
                                .map(|o| o.position);
                            let stands = standing_pixel(&frame, z, *pick_centroid, *c, at_start)?;
                            let region = zone_region(world.as_ref(), &frame, z)?;
                            Some(
                                stands.x >= 0.0
                                    && stands.y >= 0.0
                                    && region.get(stands.x.round() as u32, stands.y.round() as u32),
                            )
                        })
                        .unwrap_or(false),
                    _ => true,
                };
                attempts.push(AttemptRecord {
                    step_id: step,
                    attempt,
                    object_id: object_id.clone(),
                    intended,
                    pick_ok,
                    place_ok,
                    outcome: "running".into(),
                });
            }
            EventKind::Verified { outcome, .. } => {
                if let Some(a) = attempts.last_mut()
                    && a.outcome == "running"
                {
                    a.outcome = outcome.name().to_string();
                }
            }
            _ => {}
        }
    }
    let grounding_ok = !attempts.is_empty() && attempts.iter().all(|a| a.pick_ok && a.place_ok);

    let (success, fgs, roles, final_slots) = match task {
        Task::Formula => {
            let target = ep.target.unwrap_or(0);
            let runs: Vec<Execution> = attempts
                .iter()
                .map(|a| (a.step_id.clone(), a.object_id.clone(), a.outcome.clone()))
                .collect();
            let (roles, final_slots) = formula_roles(&runs, &mem, &truth);
            let ok = matches!((&final_slots[0], &final_slots[1], &final_slots[2]), (Some(a), Some(op), Some(b)) if evaluate(a, op, b) == Some(target));
            (
                ok,
                Some(fine_grained(target, &roles, &final_slots)),
                Some(roles),
                Some(final_slots),
            )
        }
        Task::Retrieval => {
            let t = ep.threshold.unwrap_or(0);
            let below = ep.below_side.clone().unwrap_or_else(|| "left".into());
            let above = if below == "left" { "right" } else { "left" };
            let ok = truth
                .objects
                .iter()
                .filter_map(|o| o.symbol.parse::<i64>().ok().map(|v| (o, v)))
                .all(|(o, v)| {
                    let side = if v < t { &below } else { above };
                    in_zone(&truth, &o.id, &format!("{side}_area"))
                });
            (ok, None, None, None)
        }
    };

    let (status, error, summary) = match &result {
        Ok(s) => (format!("{:?}", s.status), None, Some(s.clone())),
        Err(e) => ("error".to_string(), Some(e.to_string()), None),
    };
    let cause = if success {
        None
    } else {
        let reason = match summary.as_ref().map(|s| &s.status) {
            Some(TaskStatus::Aborted { reason }) => reason.clone(),
            _ => String::new(),
        };
        Some(
            if reason.contains("planning failed")
                || reason.contains("revision failed")
                || goals.is_empty()
            {
                Cause::Planning
            } else if reason.contains("reviewer") {
                Cause::Approval
            } else if !grounding_ok && !attempts.is_empty() {
                Cause::Grounding
            } else if attempts.iter().any(|a| a.outcome == "target-lost") {
                Cause::Tracking
            } else if attempts.iter().any(|a| {
                matches!(
                    a.outcome.as_str(),
                    "grasp-missed" | "dropped" | "fault" | "running"
                )
            }) || summary.as_ref().is_some_and(|s| {
                s.reports
                    .iter()
                    .any(|r| matches!(r.outcome, Outcome::Fault { .. }))
            }) {
                Cause::GraspPolicy
            } else if summary.as_ref().is_some_and(|s| s.success()) {
                Cause::Verification
            } else {
                Cause::Other
            },
        )
    };
    let s = summary.as_ref();
    Ok(TrialRecord {
        index,
        task,
        episode: ep.clone(),
        layout,
        final_positions,
        success,
        status,
        fgs,
        roles,
        final_slots,
        grounding_ok,
        attempts,
        approvals: s.map_or(0, |s| s.approvals),
        corrections: s.map_or(0, |s| s.corrections),
        rejections: s.map_or(0, |s| s.rejections),
        reviews: s.map_or(0, |s| s.reviews),
        reviews_asked: s.map_or(0, |s| s.reviews_asked),
        replans: s.map_or(0, |s| s.replans),
        retries: s.map_or(0, |s| s.retries),
        steps: s.map_or(0, |s| s.steps_planned),
        wall_s: s.map_or(0.0, |s| s.wall.as_secs_f64()),
        cause,
        error,
        tracking: tracking.map(|t| t.lock().unwrap_or_else(|p| p.into_inner()).clone()),
    })
}

/// The fine-grained score of a finished formula episode, from its events, its journal and the
/// simulator's ground truth (what `ace run` prints for formula tasks in simulation).
pub fn formula_score(
    events: &[ace_core::Event],
    mem: &Memory,
    truth: &SimTruth,
    target: i64,
) -> Fgs {
    let mut runs: Vec<Execution> = Vec::new();
    let mut current: Option<String> = None;
    for e in events {
        match &e.kind {
            EventKind::StepStarted { .. } => current = e.step_id.clone(),
            EventKind::TrackingStarted { object_id, .. } => {
                if let Some(step) = &current {
                    runs.push((step.clone(), object_id.clone(), "running".into()));
                }
            }
            EventKind::Verified { outcome, .. } => {
                if let Some(r) = runs.last_mut()
                    && r.2 == "running"
                {
                    r.2 = outcome.name().to_string();
                }
            }
            _ => {}
        }
    }
    let (roles, final_slots) = formula_roles(&runs, mem, truth);
    fine_grained(target, &roles, &final_slots)
}

/// What the simulator's ground truth says of a finished task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// The task family that judged it (`formula`, `retrieval`).
    pub task: String,
    /// What the instruction asks, as the family reads it (`target 7`, `below 5 → left`).
    pub asked: String,
    /// Whether the final scene satisfies the instruction.
    pub satisfied: bool,
    /// Formula tasks: the fine-grained score out of 20.
    pub score: Option<u32>,
    /// Whether the engine's own verdict (succeeded or not) agrees.
    pub agrees: bool,
}

/// (step, object the arm went for, verified outcome) of one execution.
type Execution = (String, Option<String>, String);

/// Per formula role (slots 1–3): the planned and executed symbols, grasped, placed; and what the
/// slots hold at the end. One place for the rubric's bookkeeping, for `ace bench` and `ace run`.
fn formula_roles(
    runs: &[Execution],
    mem: &Memory,
    truth: &SimTruth,
) -> ([RoleRecord; 3], [Option<String>; 3]) {
    let goals = goals_by_id(mem);
    let mut roles: [RoleRecord; 3] = Default::default();
    let mut final_slots: [Option<String>; 3] = Default::default();
    for k in 0..3 {
        let slot = format!("slot_{}", k + 1);
        let for_slot = |g: &ace_core::SubGoal| matches!(&g.place, PlaceSpec::Zone { name } if canonical_zone(name) == slot);
        let planned = mem
            .live
            .workflow
            .steps()
            .iter()
            .rev()
            .find(|s| s.status != ace_core::workflow::StepStatus::Superseded && for_slot(&s.goal))
            .and_then(|s| s.goal.pick.object_id.clone());
        let executed = runs
            .iter()
            .rev()
            .find(|r| goals.get(&r.0).is_some_and(for_slot))
            .and_then(|r| r.1.clone());
        let grasped = executed.as_deref().is_some_and(|id| {
            runs.iter().any(|r| {
                r.1.as_deref() == Some(id)
                    && matches!(r.2.as_str(), "succeeded" | "misplaced" | "dropped")
            })
        });
        roles[k] = RoleRecord {
            planned: planned.as_deref().and_then(|id| symbol_of(truth, id)),
            executed: executed.as_deref().and_then(|id| symbol_of(truth, id)),
            grasped,
            placed: executed
                .as_deref()
                .is_some_and(|id| in_zone(truth, id, &slot)),
        };
        final_slots[k] = truth
            .objects
            .iter()
            .find(|o| in_zone(truth, &o.id, &slot))
            .map(|o| o.symbol.clone());
    }
    (roles, final_slots)
}

/// Every sub-goal of the final workflow (superseded ones included), by id.
fn goals_by_id(mem: &Memory) -> BTreeMap<String, ace_core::SubGoal> {
    mem.live
        .workflow
        .steps()
        .iter()
        .map(|s| (s.goal.id.clone(), s.goal.clone()))
        .collect()
}
