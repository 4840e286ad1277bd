//! Engine paths, one test each, deterministic under tokio's paused clock.

use std::time::Duration;

use ace_core::{
    Correction, Decision, Delta, Engine, EngineConfig, ErrorKind, EventKind, Outcome, PixelPoint,
    ReplanScope, TaskId, TaskStatus, Verdict,
};
use ace_testkit::{
    FakeWorld, PlannerCall, RecordingArm, ScriptedApprover, ScriptedPlanner, TransferFault,
    fake_stack, plan, step,
};

fn cfg() -> EngineConfig {
    EngineConfig {
        save_frames: false,
        ..EngineConfig::default()
    }
}

fn three_steps() -> ace_core::Plan {
    plan(vec![
        step("s1", "cube_3", "slot 1"),
        step("s2", "cube_plus", "slot 2"),
        step("s3", "cube_4", "slot 3"),
    ])
}

fn decisions(events: &mut tokio::sync::broadcast::Receiver<ace_core::Event>) -> Vec<String> {
    let mut out = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let EventKind::Decided { decision, .. } = e.kind {
            out.push(decision.name().to_string());
        }
    }
    out
}

#[tokio::test(start_paused = true)]
async fn success_advances_through_every_step() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::new(Some(world.clone()), []),
        arm,
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("ok"), "make 3 + 4").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.steps_done, 3);
    assert_eq!(decisions(&mut events), ["advance", "advance", "advance"]);
    assert!(world.in_zone("cube_3", "slot 1"));
    assert!(world.in_zone("cube_plus", "slot 2"));
    assert!(world.in_zone("cube_4", "slot 3"));
    assert_eq!(s.approvals, 3);
    assert!(
        record.lock().unwrap().stops >= 1,
        "the arm is stopped at the end"
    );
    assert_eq!(s.ticks, 3 * 8);
}

#[tokio::test(start_paused = true)]
async fn grasp_missed_retries_within_budget_then_replans() {
    let world = FakeWorld::number_cubes();
    world.push_faults([
        TransferFault::Miss,
        TransferFault::Miss,
        TransferFault::Miss,
    ]);
    let planner = ScriptedPlanner::new(plan(vec![step("s1", "cube_3", "slot 1")]))
        .then(plan(vec![step("s1b", "cube_2", "slot 1")]));
    let calls = planner.calls();
    let stack = fake_stack(
        &world,
        planner,
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("miss"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(
        decisions(&mut events),
        ["retry", "retry", "replan-global", "advance"]
    );
    assert_eq!(s.retries, 2);
    let calls = calls.lock().unwrap();
    assert!(
        matches!(
            &calls[1],
            PlannerCall::Replan { scope: ReplanScope::Global, delta: Delta::Outcome { report }, .. }
                if report.outcome == Outcome::GraspMissed
        ),
        "{calls:?}"
    );
    assert!(world.in_zone("cube_2", "slot 1"));
}

#[tokio::test(start_paused = true)]
async fn misplaced_repairs_the_mask_from_where_the_object_is_now() {
    let world = FakeWorld::number_cubes();
    world.push_faults([TransferFault::Offset(9, 6)]);
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![step("s1", "cube_5", "slot 2")])),
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let store = engine.store();
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("misplaced"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let mut saw = Vec::new();
    while let Ok(e) = events.try_recv() {
        match e.kind {
            EventKind::Verified { outcome, .. } => saw.push(outcome.name().to_string()),
            EventKind::Grounded { repaired, .. } => {
                saw.push(format!("grounded repaired={repaired}"))
            }
            EventKind::Decided { decision, .. } => saw.push(decision.name().to_string()),
            _ => {}
        }
    }
    assert_eq!(
        saw,
        [
            "grounded repaired=false",
            "misplaced",
            "repair-mask",
            "grounded repaired=true",
            "succeeded",
            "advance"
        ]
    );
    assert_eq!(s.repairs, 1);
    assert!(world.in_zone("cube_5", "slot 2"));
    // The review of the repair says where its mask came from: the tracker, not a grounder.
    let records = store.load(&TaskId::new("misplaced")).await.unwrap();
    let reviewed: Vec<&ace_core::approve::ReviewEvidence> = records
        .iter()
        .filter_map(|r| match r {
            ace_core::Record::Reviewed { evidence, .. } => Some(evidence),
            _ => None,
        })
        .collect();
    assert_eq!(reviewed.len(), 2);
    assert!(!reviewed[0].repair && reviewed[0].grounding_score.is_some());
    assert!(reviewed[1].repair && reviewed[1].grounding_score.is_none());
    assert!(
        reviewed[1].tracker_confidence.is_some(),
        "{:?}",
        reviewed[1]
    );
    assert_eq!(reviewed[1].earlier_failures, 1);
}

#[tokio::test(start_paused = true)]
async fn target_lost_replans_globally() {
    let world = FakeWorld::number_cubes();
    world.push_faults([TransferFault::Vanish]);
    let planner = ScriptedPlanner::new(plan(vec![
        step("s1", "cube_6", "slot 1"),
        step("s2", "cube_1", "slot 2"),
    ]))
    .then(plan(vec![
        step("r1", "cube_5", "slot 1"),
        step("r2", "cube_1", "slot 2"),
    ]));
    let calls = planner.calls();
    let stack = fake_stack(
        &world,
        planner,
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("lost"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(
        decisions(&mut events),
        ["replan-global", "advance", "advance"]
    );
    assert!(matches!(
        &calls.lock().unwrap()[1],
        PlannerCall::Replan {
            scope: ReplanScope::Global,
            delta: Delta::SceneChange { .. },
            ..
        }
    ));
    assert!(world.in_zone("cube_5", "slot 1") && world.in_zone("cube_1", "slot 2"));
}

#[tokio::test(start_paused = true)]
async fn rejection_feedback_reaches_the_planner_and_the_revision_runs() {
    let world = FakeWorld::number_cubes();
    let planner = ScriptedPlanner::new(plan(vec![step("s1", "cube_3", "slot 1")]))
        .then(plan(vec![step("s1-rev", "cube_5", "slot 1")]));
    let calls = planner.calls();
    let approver = ScriptedApprover::new(
        Some(world.clone()),
        [Verdict::Reject {
            feedback: "no, use the 5 instead".into(),
        }],
    );
    let stack = fake_stack(
        &world,
        planner,
        approver,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let s = engine.run(TaskId::new("reject"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let calls = calls.lock().unwrap();
    match &calls[1] {
        PlannerCall::Replan {
            scope,
            delta,
            dialogue,
        } => {
            assert_eq!(*scope, ReplanScope::Local);
            assert_eq!(
                delta,
                &Delta::Feedback {
                    step_id: "s1".into(),
                    text: "no, use the 5 instead".into()
                }
            );
            assert!(
                dialogue.iter().any(|t| t == "no, use the 5 instead"),
                "{dialogue:?}"
            );
        }
        other => panic!("expected a replan, got {other:?}"),
    }
    assert!(world.in_zone("cube_5", "slot 1"));
    assert!(
        !world.in_zone("cube_3", "slot 1"),
        "the rejected object never moved"
    );
    // Nothing was sent between the rejection and the approval of the revision.
    let log = world.log_entries();
    let reject = log.iter().position(|l| l == "reject s1").unwrap();
    let approve = log.iter().position(|l| l == "approve s1-rev").unwrap();
    assert!(log[..approve].iter().all(|l| l != "send"), "{log:?}");
    assert!(reject < approve);
}

#[tokio::test(start_paused = true)]
async fn approval_on_means_no_send_before_approval() {
    let world = FakeWorld::number_cubes();
    // The human first corrects the place by a click, then approves.
    let target = world.zone_centre("slot 4").unwrap();
    let approver = ScriptedApprover::new(
        Some(world.clone()),
        [Verdict::Correct(Correction::Points {
            pick: None,
            place: Some(target),
        })],
    );
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![
            step("s1", "cube_2", "slot 1"),
            step("s2", "cube_4", "slot 2"),
        ])),
        approver,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let s = engine.run(TaskId::new("approval"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.corrections, 1);
    assert!(
        world.in_zone("cube_2", "slot 4"),
        "the human's correction was executed"
    );
    let log = world.log_entries();
    for stepid in ["s1", "s2"] {
        let review = log
            .iter()
            .position(|l| *l == format!("review {stepid}"))
            .unwrap();
        let approve = log
            .iter()
            .position(|l| *l == format!("approve {stepid}"))
            .unwrap();
        let sends_between = log[review..approve].iter().filter(|l| *l == "send").count();
        assert_eq!(
            sends_between, 0,
            "no send while {stepid} awaits approval: {log:?}"
        );
    }
    let first_send = log.iter().position(|l| l == "send").unwrap();
    let first_approve = log.iter().position(|l| l == "approve s1").unwrap();
    assert!(first_approve < first_send, "{log:?}");
}

#[tokio::test(start_paused = true)]
async fn a_mask_of_the_wrong_size_is_a_bug_not_retried_and_nothing_moves() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::new(None, []),
        arm,
        cfg(),
    );
    let square = ace_core::BinaryMask::from_bools(10, 10, &[true; 100]).unwrap();
    stack.grounder = Box::new(ace_testkit::FixedMaskGrounder {
        object: square.clone(),
        zone: square,
    });
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("bad-size"), "x").await.unwrap();
    match &s.status {
        TaskStatus::Aborted { reason } => {
            assert!(reason.contains("contract violation"), "{reason}")
        }
        other => panic!("expected abort, got {other:?}"),
    }
    assert_eq!(decisions(&mut events), ["abort"], "no retry, no replan");
    assert_eq!(
        s.reports[0].outcome.fault_kind(),
        Some(ErrorKind::Unexpected)
    );
    assert!(record.lock().unwrap().sent.is_empty(), "nothing moved");
}

#[tokio::test(start_paused = true)]
async fn hardware_fault_aborts_with_the_arm_stopped() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone())).fail_on_send(3, ErrorKind::HardwareFault);
    let record = arm.record();
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::new(None, []),
        arm,
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("fault"), "x").await.unwrap();
    match &s.status {
        TaskStatus::Aborted { reason } => assert!(reason.contains("injected fault"), "{reason}"),
        other => panic!("expected abort, got {other:?}"),
    }
    assert_eq!(decisions(&mut events), ["abort"]);
    assert_eq!(
        s.reports[0].outcome.fault_kind(),
        Some(ErrorKind::HardwareFault)
    );
    let rec = record.lock().unwrap();
    assert_eq!(rec.sent.len(), 2, "nothing sent after the fault");
    assert!(rec.stops >= 1, "stop() was called");
    assert_eq!(world.log_entries().last().map(String::as_str), Some("stop"));
}

#[tokio::test(start_paused = true)]
async fn ctrl_c_stops_the_arm_and_journals_an_interruption() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::never_answers(Some(world.clone())),
        arm,
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let handle = engine.handle();
    let store = engine.store();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(5)).await;
        handle.cancel();
    });
    let err = engine.run(TaskId::new("ctrl-c"), "x").await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Cancelled);
    assert!(record.lock().unwrap().stops >= 1, "stop() was called");
    assert!(record.lock().unwrap().sent.is_empty());
    let journal = store.load(&TaskId::new("ctrl-c")).await.unwrap();
    // Not final: the task can be resumed.
    assert!(
        matches!(journal.last(), Some(ace_core::Record::Interrupted { reason }) if reason == "cancelled"),
        "{:?}",
        journal.last()
    );
}

#[tokio::test(start_paused = true)]
async fn user_message_mid_run_replans_after_the_current_step() {
    let world = FakeWorld::number_cubes();
    let planner = ScriptedPlanner::new(plan(vec![
        step("s1", "cube_1", "slot 1"),
        step("s2", "cube_2", "slot 2"),
    ]))
    .then(plan(vec![step("u1", "cube_7", "slot 2")]));
    let calls = planner.calls();
    let stack = fake_stack(
        &world,
        planner,
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let handle = engine.handle();
    let mut events = engine.subscribe();
    // The message arrives while step 1 runs (right after its mask is grounded).
    let h = handle.clone();
    let mut watch = engine.subscribe();
    tokio::spawn(async move {
        while let Ok(e) = watch.recv().await {
            if matches!(e.kind, EventKind::Grounded { .. }) {
                h.say("actually put the 7 in slot 2");
                break;
            }
        }
    });
    let s = engine.run(TaskId::new("user"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let mut order = Vec::new();
    while let Ok(e) = events.try_recv() {
        match e.kind {
            EventKind::Decided {
                decision: Decision::Advance,
                ..
            } => order.push(format!("advance {}", e.step_id.unwrap())),
            EventKind::UserMessage { .. } => order.push("user".into()),
            EventKind::Planned { scope: Some(s), .. } => order.push(format!("planned {s:?}")),
            _ => {}
        }
    }
    assert_eq!(
        order,
        ["advance s1", "user", "planned Global", "advance u1"]
    );
    assert!(matches!(
        &calls.lock().unwrap()[1],
        PlannerCall::Replan { delta: Delta::UserMessage { text }, .. } if text == "actually put the 7 in slot 2"
    ));
    assert!(world.in_zone("cube_7", "slot 2") && !world.in_zone("cube_2", "slot 2"));
}

#[tokio::test(start_paused = true)]
async fn dropped_frames_are_retried_and_reviewer_abort_ends_the_task() {
    let world = FakeWorld::number_cubes();
    let approver = ScriptedApprover::new(
        None,
        [Verdict::Abort {
            reason: "stop now".into(),
        }],
    );
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        approver,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    stack.camera = Box::new(ace_testkit::FakeCamera::new(world.clone()).drop_frame(2));
    let mut engine = Engine::new(stack);
    let s = engine.run(TaskId::new("abort"), "x").await.unwrap();
    match s.status {
        TaskStatus::Aborted { reason } => assert!(reason.contains("stop now"), "{reason}"),
        other => panic!("{other:?}"),
    }
}

#[tokio::test(start_paused = true)]
async fn correction_by_click_regrounds_the_pick() {
    let world = FakeWorld::number_cubes();
    let six = world.object("cube_6").unwrap().centre();
    let approver = ScriptedApprover::new(
        None,
        [Verdict::Correct(Correction::Points {
            pick: Some(PixelPoint::new(six.x, six.y)),
            place: None,
        })],
    );
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![step("s1", "cube_3", "slot 1")])),
        approver,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let store = engine.store();
    let s = engine.run(TaskId::new("click"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert!(
        world.in_zone("cube_6", "slot 1"),
        "the clicked object was moved"
    );
    // The step follows the choice: the workflow and the report name the clicked object.
    let records = store.load(&TaskId::new("click")).await.unwrap();
    assert!(
        records.iter().any(
            |r| matches!(r, ace_core::Record::StepEdited { step_id, goal }
                if step_id == "s1" && goal.pick.object_id.as_deref() == Some("cube_6"))
        ),
        "the edit is journaled"
    );
    let mem = ace_core::Memory::replay_checked(&records).unwrap();
    let step = &mem.live.workflow.steps()[0].goal;
    assert_eq!(step.pick.object_id.as_deref(), Some("cube_6"));
    assert!(
        s.reports[0].description.contains(&step.pick.text) && step.pick.text != "cube_3",
        "{:?} / {}",
        step.pick,
        s.reports[0].description
    );
}

#[tokio::test(start_paused = true)]
async fn nothing_to_move_is_a_success_said_plainly_and_no_message_is_an_abort() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let nothing = ace_core::Plan::new(Vec::new())
        .with_message("nothing to move: no cube on the table is greater than 9");
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(nothing),
        ScriptedApprover::new(None, []),
        arm,
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let store = engine.store();
    let s = engine.run(TaskId::new("nothing"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!((s.steps_done, s.steps_planned), (0, 0));
    assert!(record.lock().unwrap().sent.is_empty(), "nothing moved");
    let mem = ace_core::Memory::replay_checked(&store.load(&TaskId::new("nothing")).await.unwrap())
        .unwrap();
    assert!(
        mem.dialogue
            .turns()
            .iter()
            .any(|t| t.text.starts_with("nothing to move")),
        "the planner's reason is in the dialogue"
    );
    // An empty plan without a reason is not a success.
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(Vec::new())),
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let s = Engine::new(stack)
        .run(TaskId::new("empty"), "x")
        .await
        .unwrap();
    assert!(
        matches!(s.status, TaskStatus::Aborted { .. }),
        "{:?}",
        s.status
    );
}

#[tokio::test(start_paused = true)]
async fn a_step_knocked_out_of_place_by_a_later_one_is_redone_before_success() {
    let world = FakeWorld::number_cubes();
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![
            step("s1", "cube_3", "slot 1"),
            step("s2", "cube_plus", "slot 2"),
        ])),
        NudgeAfterSecond {
            world: world.clone(),
            seen: std::sync::atomic::AtomicU32::new(0),
        },
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("knocked"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let mut started = Vec::new();
    let mut reopened = Vec::new();
    while let Ok(e) = events.try_recv() {
        match e.kind {
            EventKind::StepStarted { .. } => started.push(e.step_id.unwrap()),
            EventKind::Rechecked { reopened: r, .. } => reopened.extend(r),
            _ => {}
        }
    }
    assert_eq!(started, ["s1", "s2", "s1"], "s1 runs again");
    assert_eq!(reopened.len(), 1);
    assert_eq!(reopened[0].0, "s1");
    assert!(world.in_zone("cube_3", "slot 1"));
    assert!(world.in_zone("cube_plus", "slot 2"));
}

/// Approves everything; when the second step comes to review, knocks the first step's cube out
/// of its slot (as a careless arm or a person would).
struct NudgeAfterSecond {
    world: FakeWorld,
    seen: std::sync::atomic::AtomicU32,
}

#[async_trait::async_trait]
impl ace_core::Approver for NudgeAfterSecond {
    fn info(&self) -> ace_core::BackendInfo {
        ace_core::BackendInfo::new("test-nudge", "nudges cube_3 during s2's review", [])
    }
    async fn review(&self, p: &ace_core::Proposal) -> ace_core::Result<Verdict> {
        if p.step.id == "s2" && self.seen.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 0 {
            self.world.nudge("cube_3", 0, 30);
        }
        Ok(Verdict::Approve)
    }
}

/// A grounder whose models are missing: only `connect` says so.
struct UnloadableGrounder;

#[async_trait::async_trait]
impl ace_core::Grounder for UnloadableGrounder {
    fn info(&self) -> ace_core::BackendInfo {
        ace_core::BackendInfo::new("unloadable", "its model file is missing", [])
    }
    async fn connect(&self) -> ace_core::Result<()> {
        Err(ace_core::Error::config("models/decoder.onnx: no such file"))
    }
    async fn segment(
        &self,
        _: &ace_core::Frame,
        _: &ace_core::GroundQuery,
    ) -> ace_core::Result<Vec<ace_core::Candidate>> {
        panic!("segment must not be reached when connect failed")
    }
}

#[tokio::test(start_paused = true)]
async fn a_grounder_that_cannot_load_fails_the_run_before_anything_moves() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::new(None, []),
        arm,
        cfg(),
    );
    stack.grounder = Box::new(UnloadableGrounder);
    let mut engine = Engine::new(stack);
    let e = engine.run(TaskId::new("no-model"), "x").await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    assert!(e.to_string().contains("models/decoder.onnx"), "{e}");
    assert!(record.lock().unwrap().sent.is_empty(), "nothing moved");
}

/// A camera's grounder that cannot name `cube_3` once it stands in slot 1 (a carry turned it
/// so that its symbol reads otherwise): queries by name or id miss it, and a click on it names
/// it `misread_as` with probability `score`. With `hide_named`, a click finds the object really
/// named so nowhere (as if it had come to slot 1).
struct MisreadsPlacedCube {
    inner: ace_testkit::FakeGrounder,
    world: FakeWorld,
    misread_as: &'static str,
    score: f32,
    hide_named: bool,
}

#[async_trait::async_trait]
impl ace_core::Grounder for MisreadsPlacedCube {
    fn info(&self) -> ace_core::BackendInfo {
        self.inner.info()
    }
    async fn segment(
        &self,
        frame: &ace_core::Frame,
        q: &ace_core::GroundQuery,
    ) -> ace_core::Result<Vec<ace_core::Candidate>> {
        let cands = self.inner.segment(frame, q).await?;
        if !self.world.in_zone("cube_3", "slot 1") {
            return Ok(cands);
        }
        Ok(cands
            .into_iter()
            .filter_map(|mut c| {
                if self.hide_named
                    && !q.points.is_empty()
                    && c.object_id.as_deref() == Some(self.misread_as)
                {
                    return None;
                }
                if c.object_id.as_deref() != Some("cube_3") {
                    return Some(c);
                }
                if q.points.is_empty() {
                    return None;
                }
                c.object_id = Some(self.misread_as.into());
                c.score = self.score;
                Some(c)
            })
            .collect())
    }
    async fn survey(
        &self,
        frame: &ace_core::Frame,
    ) -> ace_core::Result<Vec<ace_core::ObjectRecord>> {
        self.inner.survey(frame).await
    }
}

async fn run_with_misread(
    misread_as: &'static str,
    score: f32,
    hide_named: bool,
) -> (ace_core::RunSummary, Vec<String>) {
    let world = FakeWorld::number_cubes();
    assert!(world.object("cube_9").is_none());
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![
            step("s1", "cube_3", "slot 1"),
            step("s2", "cube_plus", "slot 2"),
        ])),
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    stack.grounder = Box::new(MisreadsPlacedCube {
        inner: ace_testkit::FakeGrounder::new(world.clone()),
        world: world.clone(),
        misread_as,
        score,
        hide_named,
    });
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.run(TaskId::new("misread"), "x").await.unwrap();
    let mut reopened = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let EventKind::Rechecked { reopened: r, .. } = e.kind {
            reopened.extend(r.into_iter().map(|(id, _)| id));
        }
    }
    (s, reopened)
}

#[tokio::test(start_paused = true)]
async fn a_placed_object_that_reads_as_no_known_object_is_found_where_it_was_left() {
    let (s, reopened) = run_with_misread("cube_9", 0.8, false).await;
    assert!(s.success(), "{:?}", s.status);
    assert!(reopened.is_empty(), "{reopened:?}");
}

#[tokio::test(start_paused = true)]
async fn a_placed_object_named_as_another_known_one_still_in_its_place_is_ours_misread() {
    let (s, reopened) = run_with_misread("cube_plus", 0.9, false).await;
    assert!(s.success(), "{:?}", s.status);
    assert!(reopened.is_empty(), "{reopened:?}");
}

#[tokio::test(start_paused = true)]
async fn a_placed_object_named_as_another_known_one_gone_from_its_place_is_not_claimed() {
    let (s, reopened) = run_with_misread("cube_plus", 0.9, true).await;
    assert!(!s.success(), "{:?}", s.status);
    assert!(reopened.contains(&"s1".to_string()), "{reopened:?}");
}

#[tokio::test(start_paused = true)]
async fn a_paused_arm_gets_no_command_until_it_goes_on() {
    let world = FakeWorld::number_cubes();
    let arm = RecordingArm::new(Some(world.clone()));
    let record = arm.record();
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(three_steps()),
        ScriptedApprover::new(Some(world.clone()), []),
        arm,
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let handle = engine.handle();
    let mut events = engine.subscribe();
    handle.pause(true);
    assert!(handle.is_paused());
    let run = tokio::spawn(async move { engine.run(TaskId::new("paused"), "make 3 + 4").await });
    loop {
        let e = events.recv().await.unwrap();
        if matches!(e.kind, EventKind::Paused { paused: true }) {
            break;
        }
    }
    // A long while later (the paused clock runs on), still nothing sent.
    tokio::time::sleep(Duration::from_secs(60)).await;
    assert_eq!(
        record.lock().unwrap().sent.len(),
        0,
        "nothing moves while paused"
    );
    handle.pause(false);
    let s = run.await.unwrap().unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(record.lock().unwrap().sent.len(), 3 * 8);
    let mut went_on = false;
    while let Ok(e) = events.try_recv() {
        went_on |= matches!(e.kind, EventKind::Paused { paused: false });
    }
    assert!(went_on, "the stream says when the arm goes on");
}

/// Says "not this one" once, on the object the first proposal picks, then approves; records the
/// picks it was shown.
struct NotThisOne(std::sync::Mutex<Vec<PixelPoint>>);

#[async_trait::async_trait]
impl ace_core::Approver for NotThisOne {
    fn info(&self) -> ace_core::BackendInfo {
        ace_core::BackendInfo::new("test-not-this-one", "one negative click, then approve", [])
    }
    async fn review(&self, p: &ace_core::Proposal) -> ace_core::Result<Verdict> {
        let at = p.mask.pick().centroid().unwrap();
        let mut seen = self.0.lock().unwrap();
        seen.push(at);
        Ok(if seen.len() == 1 {
            Verdict::Correct(Correction::Exclude { points: vec![at] })
        } else {
            Verdict::Approve
        })
    }
}

#[tokio::test(start_paused = true)]
async fn a_negative_click_regrounds_the_pick_without_that_object() {
    let world = FakeWorld::number_cubes();
    // A pick the text leaves open: either the 3 or the 6.
    let mut s1 = step("s1", "cube_3", "slot 1");
    s1.pick = ace_core::ObjectQuery::text("cube_3 or cube_6");
    let approver = std::sync::Arc::new(NotThisOne(Default::default()));
    struct Shared(std::sync::Arc<NotThisOne>);
    #[async_trait::async_trait]
    impl ace_core::Approver for Shared {
        fn info(&self) -> ace_core::BackendInfo {
            self.0.info()
        }
        async fn review(&self, p: &ace_core::Proposal) -> ace_core::Result<Verdict> {
            self.0.review(p).await
        }
    }
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![s1])),
        Shared(approver.clone()),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let s = engine.run(TaskId::new("not-this"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.corrections, 1);
    let seen = approver.0.lock().unwrap().clone();
    assert_eq!(seen.len(), 2, "shown again after the negative click");
    let (first, second) = (seen[0], seen[1]);
    assert!(
        (first.x - second.x).abs() + (first.y - second.y).abs() > 5.0,
        "another object: {seen:?}"
    );
    let three = world.object("cube_3").unwrap().centre();
    let moved = if (first.x - three.x).abs() < 3.0 {
        "cube_6"
    } else {
        "cube_3"
    };
    assert!(
        world.in_zone(moved, "slot 1"),
        "the other object went to slot 1"
    );
}

#[tokio::test(start_paused = true)]
async fn calibrated_approval_asks_about_a_new_class_then_journals_what_it_approved_alone() {
    let world = FakeWorld::number_cubes();
    // Two missed grasps: three attempts at the same step, the same class each time.
    world.push_faults([TransferFault::Miss, TransferFault::Miss]);
    let person = ScriptedApprover::new(Some(world.clone()), []);
    let asked = person.proposals();
    let approver = ace_core::approve::CalibratedApprover::new(
        Box::new(person),
        ace_core::approve::Estimator::GroundingScore,
        Some(0.8),
    );
    let stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![step("s1", "cube_3", "slot 1")])),
        approver,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let store = engine.store();
    let s = engine.run(TaskId::new("calibrated"), "x").await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!((s.reviews, s.reviews_asked), (3, 1));
    assert_eq!(
        asked.lock().unwrap().len(),
        1,
        "the person saw one proposal"
    );
    let records = store.load(&TaskId::new("calibrated")).await.unwrap();
    ace_core::Memory::replay_checked(&records).unwrap();
    let audits: Vec<(bool, String)> = records
        .iter()
        .filter_map(|r| match r {
            ace_core::Record::Reviewed {
                verdict,
                audit: Some(a),
                evidence,
                ..
            } => {
                assert_eq!(verdict, "approve");
                assert_eq!(evidence.grounding_score, Some(0.9));
                assert_eq!(a.estimate, Some(0.9f32 as f64));
                Some((a.asked, a.reason.clone()))
            }
            _ => None,
        })
        .collect();
    assert_eq!(audits.len(), 3, "{audits:?}");
    assert!(audits[0].0 && audits[0].1.contains("first grounding"));
    assert!(!audits[1].0 && !audits[2].0, "{audits:?}");
    // What `ace approval fit` learns from: two misses, then the success.
    let labels: Vec<bool> = ace_core::approve::samples_from_journal(&records)
        .iter()
        .map(|s| s.success)
        .collect();
    assert_eq!(labels, [false, false, true]);
    let evidence: Vec<u32> = ace_core::approve::samples_from_journal(&records)
        .iter()
        .map(|s| s.evidence.earlier_failures)
        .collect();
    assert_eq!(evidence, [0, 1, 2]);
}

/// A tracker or policy double that declares what it reads and fails if a frame lacks it.
struct Declares<T> {
    inner: T,
    reads: ace_core::Channels,
}

fn lacks(frame: &ace_core::Frame, reads: ace_core::Channels) -> Option<ace_core::Error> {
    (frame.channels().intersection(reads) != reads).then(|| {
        ace_core::Error::unexpected(format!(
            "frame {} carries {} but {reads} was declared",
            frame.sequence,
            frame.channels()
        ))
    })
}

#[async_trait::async_trait]
impl ace_core::Tracker for Declares<ace_testkit::FakeTracker> {
    fn info(&self) -> ace_core::BackendInfo {
        self.inner.info()
    }
    async fn start(
        &mut self,
        frame: &ace_core::Frame,
        mask: &ace_core::GoalMask,
    ) -> ace_core::Result<()> {
        self.inner.start(frame, mask).await
    }
    async fn step(&mut self, frame: &ace_core::Frame) -> ace_core::Result<ace_core::Track> {
        match lacks(frame, self.reads) {
            Some(e) => Err(e),
            None => self.inner.step(frame).await,
        }
    }
    fn reads(&self) -> ace_core::Channels {
        self.reads
    }
}

#[async_trait::async_trait]
impl ace_core::VaPolicy for Declares<ace_testkit::ScriptedPolicy> {
    fn info(&self) -> ace_core::BackendInfo {
        self.inner.info()
    }
    async fn reset(&mut self) -> ace_core::Result<()> {
        self.inner.reset().await
    }
    async fn act(
        &mut self,
        input: &ace_core::PolicyInput<'_>,
    ) -> ace_core::Result<ace_core::ActionChunk> {
        match lacks(input.frame, self.reads) {
            Some(e) => Err(e),
            None => self.inner.act(input).await,
        }
    }
    fn reads(&self) -> ace_core::Channels {
        self.reads
    }
}

/// Frames captured while executing carry what the tracker and the policy declared they read
/// and nothing more; grounding and verification frames carry everything; a live-view watcher
/// adds colour.
#[tokio::test(start_paused = true)]
async fn execution_frames_carry_what_the_tracker_and_the_policy_read() {
    use ace_core::Channels;
    // (policy reads, live view watched, what execution frames must carry); the tracker reads
    // segmentation.
    let seg = Channels::SEGMENTATION;
    for (policy_reads, watched, want) in [
        (Channels::DEPTH, false, seg.union(Channels::DEPTH)),
        (Channels::NONE, true, seg.union(Channels::RGB)),
    ] {
        let world = FakeWorld::number_cubes();
        let mut stack = fake_stack(
            &world,
            ScriptedPlanner::new(three_steps()),
            ScriptedApprover::new(Some(world.clone()), []),
            RecordingArm::new(Some(world.clone())),
            cfg(),
        );
        stack.tracker = Box::new(Declares {
            inner: ace_testkit::FakeTracker::new(world.clone()),
            reads: Channels::SEGMENTATION,
        });
        stack.policy = Box::new(Declares {
            inner: ace_testkit::ScriptedPolicy::new(Some(world.clone()), 2, 4),
            reads: policy_reads,
        });
        let mut engine = Engine::new(stack);
        let _view = watched.then(|| engine.watch_view());
        let s = engine.run(TaskId::new("lean"), "make 3 + 4").await.unwrap();
        assert!(s.success(), "{:?}", s.status);
        let asked = world.0.lock().unwrap().asked.clone();
        let during: Vec<_> = asked.iter().filter(|c| **c != Channels::ALL).collect();
        // One tracked frame per tick while executing; grounding and verification frames (at
        // least one each per step) carry everything.
        assert!(!during.is_empty(), "{asked:?}");
        assert!(during.iter().all(|c| **c == want), "{asked:?}");
        assert!(
            asked.iter().filter(|c| **c == Channels::ALL).count() >= 3,
            "{asked:?}"
        );
    }
}
