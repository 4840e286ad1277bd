//! Step-level verification against the simulator's ground truth: every `Verified` outcome of
//! real MuJoCo episodes is compared with where the cube truly is at that moment. A step the
//! engine calls succeeded must have its cube in the zone (no false success); the test also
//! reports how often a placement the truth accepts was called misplaced.
//!
//! The short run is part of the default tests; `-- --ignored` runs 12 episodes for the table in
//! docs/benchmarks.md.

use std::path::PathBuf;

use ace_backends::sim::sim_world;
use ace_core::{
    BuildContext, Engine, EventKind, ObjectQuery, Outcome, PlaceSpec, Registry, StackConfig,
    SubGoal, TaskId,
};
use ace_testkit::{ScriptedPlanner, plan};

fn stack(seed_cubes: &str) -> String {
    let scene = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    );
    format!(
        r#"
[planner]
kind = "scripted-test"
[grounder]
kind = "sim-oracle"
[tracker]
kind = "sim-oracle"
[policy]
kind = "mask-ik"
[arm]
kind = "mujoco"
scene = "{scene}"
[arm.layout]
cubes = [{seed_cubes}]
[camera]
kind = "mujoco"
[engine]
max_ticks = 700
track_every = 4
lost_frames = 40
save_frames = false
max_replans = 0
"#
    )
}

/// Counts of (engine verdict, truth) over every verification of one episode.
#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    succeeded_in_zone: usize,
    succeeded_outside: usize,
    rejected_in_zone: usize,
    rejected_outside: usize,
}

async fn episode(seed: u64, steps: Vec<(&str, &str)>) -> Counts {
    let goals: Vec<SubGoal> = steps
        .iter()
        .enumerate()
        .map(|(i, (cube, zone))| SubGoal {
            id: format!("s{}", i + 1),
            pick: ObjectQuery::object(*cube, *cube),
            place: PlaceSpec::Zone {
                name: (*zone).into(),
            },
            rationale: String::new(),
        })
        .collect();
    let cubes: Vec<String> = steps
        .iter()
        .map(|(c, _)| format!("{:?}", c.trim_start_matches("cube_").replace("plus", "+")))
        .collect();
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let g = goals.clone();
    r.planner("scripted-test", move |_: ace_core::registry::NoKeys, _| {
        Ok(Box::new(ScriptedPlanner::new(plan(g.clone()))))
    });
    let cfg = StackConfig::parse(&stack(&cubes.join(", ")), "t.toml", PathBuf::from(".")).unwrap();
    let ctx = BuildContext::new(".", seed);
    let built = r.build(&cfg, &ctx).unwrap();
    let world = sim_world(&ctx, "test").unwrap();
    let mut engine = Engine::new(built);
    let mut rx = engine.subscribe();
    let judge = {
        let world = world.clone();
        let goals = goals.clone();
        tokio::spawn(async move {
            let mut c = Counts::default();
            while let Ok(e) = rx.recv().await {
                let EventKind::Verified { outcome, .. } = &e.kind else {
                    continue;
                };
                let step = e.step_id.clone().unwrap_or_default();
                let Some(goal) = goals.iter().find(|g| g.id == step) else {
                    continue;
                };
                let (Some(id), PlaceSpec::Zone { name }) = (&goal.pick.object_id, &goal.place)
                else {
                    continue;
                };
                // The world does not move between verification and the next execution.
                let truth = world.truth().await.unwrap();
                let inside = match (truth.object(id), truth.zone(name)) {
                    (Some(o), Some(z)) => !o.held && z.contains(o.position),
                    _ => false,
                };
                let ok = matches!(outcome, Outcome::Succeeded { .. });
                match (ok, inside) {
                    (true, true) => c.succeeded_in_zone += 1,
                    (true, false) => c.succeeded_outside += 1,
                    (false, true) => c.rejected_in_zone += 1,
                    (false, false) => c.rejected_outside += 1,
                }
            }
            c
        })
    };
    let _ = engine.run(TaskId::new("verify-truth"), "scripted").await;
    drop(engine);
    let _ = world.truth().await;
    judge.await.unwrap()
}

fn formula_steps() -> Vec<(&'static str, &'static str)> {
    vec![
        ("cube_3", "slot 1"),
        ("cube_plus", "slot 2"),
        ("cube_4", "slot 3"),
    ]
}

async fn run(seeds: std::ops::Range<u64>) -> Counts {
    let mut all = Counts::default();
    for seed in seeds {
        let c = episode(seed, formula_steps()).await;
        eprintln!("seed {seed}: {c:?}");
        all.succeeded_in_zone += c.succeeded_in_zone;
        all.succeeded_outside += c.succeeded_outside;
        all.rejected_in_zone += c.rejected_in_zone;
        all.rejected_outside += c.rejected_outside;
    }
    eprintln!("all: {all:?}");
    all
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_step_is_called_succeeded_with_its_cube_outside_the_zone() {
    let c = run(0..2).await;
    assert_eq!(c.succeeded_outside, 0, "{c:?}");
    assert!(c.succeeded_in_zone > 0, "{c:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "12 episodes for docs/benchmarks.md"]
async fn verification_against_truth_over_twelve_episodes() {
    let c = run(0..12).await;
    assert_eq!(c.succeeded_outside, 0, "{c:?}");
}
