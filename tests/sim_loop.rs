//! The whole loop in MuJoCo with a scripted plan: grounding, review, tracking, mask-ik,
//! verification and recovery against real physics and rendering.

use std::path::PathBuf;

use ace_core::{
    BuildContext, Engine, EventKind, ObjectQuery, PlaceSpec, Registry, StackConfig, SubGoal, TaskId,
};
use ace_testkit::{ScriptedPlanner, plan};

fn stack_toml(extra_arm: &str, approval: &str) -> String {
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
{extra_arm}
[arm.layout]
cubes = ["1", "2", "3", "4", "+", "-"]
[camera]
kind = "mujoco"
[approval]
{approval}
[engine]
max_ticks = 700
track_every = 4
lost_frames = 40
save_frames = false
"#
    )
}

fn goal(id: &str, pick: &str, zone: &str) -> SubGoal {
    SubGoal {
        id: id.into(),
        pick: ObjectQuery::object(pick, pick),
        place: PlaceSpec::Zone { name: zone.into() },
        rationale: String::new(),
    }
}

async fn run(
    toml: &str,
    steps: Vec<SubGoal>,
    seed: u64,
) -> (ace_core::RunSummary, Vec<ace_core::Event>) {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let steps2 = steps.clone();
    r.planner("scripted-test", move |_: ace_core::registry::NoKeys, _| {
        Ok(Box::new(ScriptedPlanner::new(plan(steps2.clone()))))
    });
    let cfg = StackConfig::parse(toml, "test.toml", PathBuf::from(".")).unwrap();
    let stack = r.build(&cfg, &BuildContext::new(".", seed)).unwrap();
    let mut engine = Engine::new(stack);
    let mut rx = engine.subscribe();
    let s = engine.run(TaskId::new("sim"), "scripted").await.unwrap();
    let mut ev = vec![];
    while let Ok(e) = rx.try_recv() {
        ev.push(e);
    }
    (s, ev)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_steps_into_the_slots() {
    let (s, ev) = run(
        &stack_toml("", "kind = \"auto\""),
        vec![
            goal("s1", "cube_3", "slot 1"),
            goal("s2", "cube_plus", "slot 2"),
            goal("s3", "cube_4", "slot 3"),
        ],
        1,
    )
    .await;
    for e in &ev {
        if !matches!(e.kind, EventKind::ChunkExecuted { .. }) {
            eprintln!("{:?} {:?}", e.step_id, e.kind);
        }
    }
    eprintln!("{:?} wall {:?} stages {:?}", s.status, s.wall, s.stage_time);
    assert!(s.success(), "{:?}", s.status);
}
