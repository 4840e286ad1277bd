//! The rules planner driving the real engine over the testkit's fake number-cubes world.

use ace_backends::rules::{RulesConfig, RulesPlanner};
use ace_core::{Engine, EngineConfig, EventKind, RunSummary, TaskId};
use ace_testkit::{FakeWorld, RecordingArm, ScriptedApprover, TransferFault, fake_stack};

fn cfg() -> EngineConfig {
    EngineConfig {
        save_frames: false,
        ..EngineConfig::default()
    }
}

async fn run(world: &FakeWorld, instruction: &str) -> (RunSummary, Vec<String>) {
    let stack = fake_stack(
        world,
        RulesPlanner::new(RulesConfig::default()).unwrap(),
        ScriptedApprover::new(Some(world.clone()), []),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let summary = engine.run(TaskId::new("rules"), instruction).await.unwrap();
    let mut decisions = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let EventKind::Decided { decision, .. } = e.kind {
            decisions.push(decision.name().to_string());
        }
    }
    (summary, decisions)
}

#[tokio::test(start_paused = true)]
async fn formula_assembly_runs_to_success() {
    let world = FakeWorld::number_cubes();
    let (s, decisions) = run(&world, "make an equation that equals 7").await;
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.steps_done, 3);
    assert_eq!(decisions, ["advance", "advance", "advance"]);
    assert!(world.in_zone("cube_1", "slot 1"));
    assert!(world.in_zone("cube_plus", "slot 2"));
    assert!(world.in_zone("cube_6", "slot 3"));
}

#[tokio::test(start_paused = true)]
async fn constraint_retrieval_runs_to_success() {
    let world = FakeWorld::number_cubes();
    let (s, _) = run(
        &world,
        "put the cubes smaller than 4 on the left and the others on the right",
    )
    .await;
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.steps_done, 7);
    for n in 1..=3 {
        assert!(world.in_zone(&format!("cube_{n}"), "left area"), "cube_{n}");
    }
    for n in 4..=7 {
        assert!(
            world.in_zone(&format!("cube_{n}"), "right area"),
            "cube_{n}"
        );
    }
    // Operators are not numbers: they stay where they were.
    assert!(!world.in_zone("cube_plus", "left area") && !world.in_zone("cube_plus", "right area"));
}

#[tokio::test(start_paused = true)]
async fn a_vanished_cube_is_replanned_around() {
    let world = FakeWorld::number_cubes();
    // The first transfer (the 1 cube) makes it vanish: the planner picks 2 + 5 instead.
    world.push_faults([TransferFault::Vanish]);
    let (s, decisions) = run(&world, "make an equation that equals 7").await;
    assert!(s.success(), "{:?}", s.status);
    assert!(
        decisions.contains(&"replan-global".to_string()),
        "{decisions:?}"
    );
    assert!(world.in_zone("cube_2", "slot 1"));
    assert!(world.in_zone("cube_plus", "slot 2"));
    assert!(world.in_zone("cube_5", "slot 3"));
    assert_eq!(s.replans, 1);
}
