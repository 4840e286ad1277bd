//! Behavior suites: the `# Behavior` contracts of the traits as checks any backend can run.
//!
//! Each function takes the backend under test and panics with a message naming the contract it
//! broke. Call them from your own `#[tokio::test]`s.

use ace_core::error::ErrorKind;
use ace_core::frame::Frame;
use ace_core::joints::JointCommand;
use ace_core::mask::GoalMask;
use ace_core::memory::{DialogueTurn, Record, Speaker, TaskId};
use ace_core::traits::{
    Approver, Arm, Camera, GroundQuery, Grounder, MemoryStore, PlanRequest, Planner, PolicyInput,
    Proposal, Track, Tracker, VaPolicy, Verdict,
};

/// The `Arm` contract: connect is idempotent, out-of-range and over-step targets come back
/// clamped, a wrong joint count is a safety-limit error, observe moves toward the target,
/// stop is idempotent (also before connect on a fresh arm — call with `fresh = true`).
pub async fn arm(arm: &mut dyn Arm) {
    let info = arm.info();
    assert!(!info.joints.is_empty(), "ArmInfo::joints must not be empty");
    arm.stop().await.expect("stop before connect must succeed");
    arm.connect().await.expect("connect");
    arm.connect().await.expect("connect must be idempotent");
    let start = arm.observe().await.expect("observe after connect");
    assert_eq!(
        start.positions.len(),
        info.joints.len(),
        "observe: one position per joint"
    );

    // Far past every upper limit: the answer must be clamped into range and step.
    let far = JointCommand {
        positions: info.joints.iter().map(|j| j.max + 10.0).collect(),
        gripper: Some(2.0),
    };
    let sent = arm
        .send(&far)
        .await
        .expect("send of an out-of-range command must clamp, not fail");
    for ((s, j), q) in sent
        .positions
        .iter()
        .zip(&info.joints)
        .zip(&start.positions)
    {
        assert!(
            *s <= j.max + 1e-9,
            "{}: sent {s} above max {}",
            j.name,
            j.max
        );
        if let Some(step) = j.max_step {
            assert!(
                (s - q).abs() <= step + 1e-9,
                "{}: step {} over max_step {step}",
                j.name,
                (s - q).abs()
            );
        }
    }
    if let Some(g) = sent.gripper {
        assert!((0.0..=1.0).contains(&g), "gripper sent {g} outside 0..1");
    }
    // Observe after send moves toward the target.
    let mut moved = false;
    for _ in 0..50 {
        let now = arm.observe().await.expect("observe");
        let before: f64 = start
            .positions
            .iter()
            .zip(&sent.positions)
            .map(|(a, b)| (a - b).abs())
            .sum();
        let after: f64 = now
            .positions
            .iter()
            .zip(&sent.positions)
            .map(|(a, b)| (a - b).abs())
            .sum();
        if after < before - 1e-6 || before < 1e-9 {
            moved = true;
            break;
        }
        arm.send(&sent).await.expect("send");
    }
    assert!(moved, "observe after send must move toward the target");

    let wrong = JointCommand {
        positions: vec![0.0; info.joints.len() + 1],
        gripper: None,
    };
    let err = arm
        .send(&wrong)
        .await
        .expect_err("a command with the wrong joint count must fail");
    assert_eq!(
        err.kind(),
        ErrorKind::SafetyLimit,
        "wrong joint count: {err}"
    );
    arm.stop().await.expect("stop");
    arm.stop().await.expect("stop must be idempotent");
}

/// The `Camera` contract: sequences increase; intrinsics, depth and segmentation match the image.
pub async fn camera(camera: &mut dyn Camera) -> Frame {
    let a = camera.capture().await.expect("capture");
    let b = camera.capture().await.expect("capture");
    assert!(b.sequence > a.sequence, "sequence must increase");
    let (w, h) = b.size();
    assert_eq!(
        (b.intrinsics.width, b.intrinsics.height),
        (w, h),
        "intrinsics must match the image"
    );
    if let Some(d) = &b.depth {
        assert_eq!(d.size(), (w, h), "depth must match the image");
    }
    if let Some(s) = &b.segmentation {
        assert_eq!(s.size(), (w, h), "segmentation must match the image");
    }
    b
}

/// A query by text alone, like the engine's default (the rest of the fields at their defaults).
fn text_query(text: &str) -> GroundQuery {
    let mut q = GroundQuery::default();
    q.text = text.into();
    q
}

/// The `Grounder` contract on a frame: masks sized like the frame, scores in [0, 1] sorted
/// descending; a query for something absent gives an empty list, not an error.
pub async fn grounder(grounder: &dyn Grounder, frame: &Frame, present: &str) {
    let cands = grounder
        .segment(frame, &text_query(present))
        .await
        .expect("segment");
    assert!(!cands.is_empty(), "`{present}` should be found");
    for c in &cands {
        assert_eq!(
            c.mask.size(),
            frame.size(),
            "candidate mask must have the frame's size"
        );
        assert!(
            (0.0..=1.0).contains(&c.score),
            "score {} outside [0, 1]",
            c.score
        );
    }
    assert!(
        cands.windows(2).all(|w| w[0].score >= w[1].score),
        "candidates must be sorted by score"
    );
    let none = grounder
        .segment(frame, &text_query("a purple elephant"))
        .await
        .expect("a query with no match must not be an error");
    assert!(
        none.is_empty(),
        "a query with no match must return no candidate"
    );
}

/// The `Tracker` contract: not-ready before start, an empty pick region refused, the place
/// region kept and the frame size respected.
pub async fn tracker(tracker: &mut dyn Tracker, frame: &Frame, mask: &GoalMask) {
    let err = tracker
        .step(frame)
        .await
        .expect_err("step before start must fail");
    assert_eq!(err.kind(), ErrorKind::NotReady, "step before start: {err}");
    let empty = GoalMask::from_gray(
        mask.width(),
        mask.height(),
        vec![0; (mask.width() * mask.height()) as usize],
    )
    .expect("an all-zero mask is valid");
    let err = tracker
        .start(frame, &empty)
        .await
        .expect_err("an empty pick region must be refused");
    assert_eq!(
        err.kind(),
        ErrorKind::Perception,
        "empty pick region: {err}"
    );
    tracker.start(frame, mask).await.expect("start");
    match tracker.step(frame).await.expect("step") {
        Track::Visible { mask: m } => {
            assert_eq!(
                m.size(),
                frame.size(),
                "tracked mask must have the frame's size"
            );
            assert_eq!(m.place(), mask.place(), "the place region must be kept");
        }
        Track::Lost => panic!("an object that did not move must not be lost"),
        other => panic!("unexpected track {other:?} of an object that did not move"),
    }
}

/// The `MemoryStore` contract: records come back in order; an unknown task is empty.
pub async fn memory_store(store: &dyn MemoryStore) {
    let task = TaskId::new("behavior-suite");
    let recs: Vec<Record> = (0..5)
        .map(|i| Record::Said {
            turn: DialogueTurn {
                speaker: Speaker::User,
                text: format!("m{i}"),
            },
        })
        .collect();
    for r in &recs {
        store.append(&task, r).await.expect("append");
    }
    assert_eq!(
        store.load(&task).await.expect("load"),
        recs,
        "records must come back in append order"
    );
    assert!(
        store
            .load(&TaskId::new("never-written"))
            .await
            .expect("load")
            .is_empty(),
        "unknown task must be empty"
    );
}

/// The `VaPolicy` contract on one input (frame, joints, mask, arm): `reset` is idempotent, every
/// command has one position per arm joint, no chunk is empty unless `done_hint` is set, the
/// primitive finishes (`done_hint`) within `max_chunks` chunks when each chunk is reported
/// executed, and after `reset` the primitive starts again. Returns the chunks of one primitive.
pub async fn policy(
    policy: &mut dyn VaPolicy,
    input: &PolicyInput<'_>,
    max_chunks: usize,
) -> Vec<ace_core::joints::ActionChunk> {
    let joints = input.arm.joints.len();
    policy.reset().await.expect("reset");
    policy.reset().await.expect("reset must be idempotent");
    let mut chunks = Vec::new();
    let mut executed = 0;
    loop {
        let chunk = policy
            .act(&(*input).with_executed(executed))
            .await
            .expect("act");
        assert!(
            !chunk.actions.is_empty() || chunk.done_hint,
            "act returned an empty chunk without done_hint"
        );
        for (i, a) in chunk.actions.iter().enumerate() {
            assert_eq!(
                a.positions.len(),
                joints,
                "chunk {} action {i}: one position per arm joint",
                chunks.len()
            );
            assert!(
                a.positions.iter().all(|p| p.is_finite()),
                "chunk {} action {i}: positions must be finite",
                chunks.len()
            );
        }
        executed = chunk.actions.len();
        let done = chunk.done_hint;
        chunks.push(chunk);
        if done {
            break;
        }
        assert!(
            chunks.len() < max_chunks,
            "no done_hint after {max_chunks} chunks with every action executed"
        );
    }
    policy.reset().await.expect("reset after a primitive");
    let again = policy
        .act(&(*input).with_executed(0))
        .await
        .expect("act after reset");
    assert_eq!(
        again.actions.first().map(|a| &a.positions),
        chunks[0].actions.first().map(|a| &a.positions),
        "after reset the primitive must start from the beginning"
    );
    policy.reset().await.expect("reset");
    chunks
}

/// The `Planner` contract: a plan for `req` has at least one step and names only objects in
/// `req.objects`; an instruction it cannot carry out (`impossible`) is an `Unsupported` or
/// `Perception` error, never an empty plan.
pub async fn planner(planner: &dyn Planner, req: &PlanRequest, impossible: &str) {
    let info = planner.info();
    assert!(!info.kind.is_empty(), "BackendInfo::kind must not be empty");
    let plan = planner.plan(req).await.expect("plan");
    assert!(
        !plan.steps.is_empty(),
        "a plan for `{}` must have at least one step",
        req.instruction
    );
    for s in &plan.steps {
        if let Some(id) = &s.pick.object_id {
            assert!(
                req.objects.iter().any(|o| &o.id == id),
                "step {} picks `{id}`, which is not in req.objects",
                s.id
            );
        }
    }
    let mut bad = req.clone();
    bad.instruction = impossible.into();
    match planner.plan(&bad).await {
        Ok(p) => panic!(
            "`{impossible}` must be an error, got a plan of {} steps",
            p.steps.len()
        ),
        Err(e) => assert!(
            matches!(e.kind(), ErrorKind::Unsupported | ErrorKind::Perception),
            "`{impossible}`: expected an unsupported or perception error, got {e}"
        ),
    }
}

/// The `Approver` contract on one proposal: `review` answers with a verdict (an approver that
/// is not human must approve), and corrections have the proposal's size. Returns the verdict.
pub async fn approver(approver: &dyn Approver, proposal: &Proposal) -> Verdict {
    let info = approver.info();
    assert!(!info.kind.is_empty(), "BackendInfo::kind must not be empty");
    let v = approver.review(proposal).await.expect("review");
    if !approver.is_human() {
        assert!(
            matches!(v, Verdict::Approve),
            "an approver that is not human must approve, got {v:?}"
        );
    }
    if let Verdict::Correct(ace_core::traits::Correction::Mask(m)) = &v {
        assert_eq!(
            m.size(),
            proposal.mask.size(),
            "a drawn mask must have the proposal's size"
        );
    }
    v
}
