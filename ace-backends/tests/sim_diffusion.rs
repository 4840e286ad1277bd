//! A LeRobot Diffusion Policy checkpoint driving the MuJoCo SO-101 through the whole ACE loop.
//!
//! The checkpoint is the parity fixture `gn1` (one mask camera, 6-D state and action in
//! LeRobot's SO-101 units) with rule-generated, untrained weights, so it does not pick the cube:
//! the test shows the wiring — the approved, tracked mask and the joints reach the policy, its
//! chunks run on the arm receding-horizon, `max_actions` ends the primitive, the outcome is
//! verified by mask overlap and the arm is stopped — not a trained policy's success.
#![cfg(all(
    feature = "candle",
    feature = "mujoco",
    feature = "sim-oracle",
    feature = "rules"
))]

use std::path::Path;

use ace_backends::diffusion::fixtures;
use ace_core::{BuildContext, Engine, EventKind, Registry, Slot, StackConfig, TaskId, TaskStatus};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_diffusion_checkpoint_runs_the_ace_loop_in_mujoco() {
    let ckpt = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/diffusion/gn1");
    fixtures::materialize(&src, ckpt.path()).unwrap();

    let path = format!("{}/../configs/sim-formula.toml", env!("CARGO_MANIFEST_DIR"));
    let mut cfg = StackConfig::from_file(path).unwrap();
    cfg.set_slot(Slot::Memory, "in-memory", toml::Table::new());
    cfg.engine.save_frames = false;
    cfg.engine.max_retries = 1;
    cfg.engine.max_repairs = 0;
    cfg.engine.max_replans = 0;
    let policy: toml::Table = toml::from_str(&format!(
        "checkpoint = {:?}\nscheduler = \"DDIM\"\ninference_steps = 5\nmax_actions = 24",
        ckpt.path().display().to_string()
    ))
    .unwrap();
    cfg.set_slot(Slot::Policy, "diffusion", policy);

    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(cfg.base_dir.clone(), 1);
    let stack = r.build(&cfg, &ctx).unwrap();
    assert_eq!(stack.policy.info().kind, "diffusion");
    let mut engine = Engine::new(stack);
    let mut rx = engine.subscribe();
    let summary = engine
        .run(TaskId::new("diffusion"), "make an equation that equals 7")
        .await
        .unwrap();
    let mut events = vec![];
    while let Ok(e) = rx.try_recv() {
        events.push(e.kind);
    }

    // the reviewed (auto-approved) mask came first, then the policy's chunks ran on the arm
    let first_review = events
        .iter()
        .position(|e| matches!(e, EventKind::Reviewed { .. }));
    let first_chunk = events
        .iter()
        .position(|e| matches!(e, EventKind::ChunkExecuted { .. }));
    assert!(first_review.unwrap() < first_chunk.unwrap(), "{events:#?}");
    // max_actions = 24 with an execute horizon of 8: three chunks per attempt, then verification
    let mut per_attempt = vec![0usize];
    for e in &events {
        match e {
            EventKind::ChunkExecuted { actions, .. } => *per_attempt.last_mut().unwrap() += actions,
            EventKind::Verified { .. } => per_attempt.push(0),
            _ => {}
        }
    }
    per_attempt.pop();
    assert!(
        !per_attempt.is_empty() && per_attempt.iter().all(|n| *n == 24),
        "{per_attempt:?}"
    );
    assert!(summary.ticks >= 24);
    eprintln!("attempts {per_attempt:?}, status {:?}", summary.status);
    // untrained weights do not assemble the equation; every exit path stops the arm
    assert!(
        matches!(summary.status, TaskStatus::Aborted { .. }),
        "{:?}",
        summary.status
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e, EventKind::ArmStopped { .. }))
    );
}
