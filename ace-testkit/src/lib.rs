//! Test doubles for every trait, a fake world they share, registry entries for them, and the
//! behavior suites every backend should pass.
//!
//! Everything here is for tests: labs use it to test their own backends and engines without
//! hardware or a simulator. Nothing in it is a backend to run a robot with. A separate crate (as
//! tower and tokio ship `-test` crates), so ace-core has no test-only feature: a lab adds
//! `ace-testkit` to its `[dev-dependencies]` beside `ace-core`.
#![deny(missing_docs)]

mod agents;
pub mod behavior;
mod control;
mod perception;
mod world;

use serde::Deserialize;

pub use agents::{PlannerCall, ScriptedApprover, ScriptedPlanner, plan, step};
pub use control::{ArmRecord, RecordingArm, ScriptedPolicy};
pub use perception::{FakeCamera, FakeGrounder, FakeTracker, FixedMaskGrounder};
pub use world::{FakeObject, FakeWorld, FakeZone, TransferFault, WorldState};

use ace_core::config::EngineConfig;
use ace_core::memory::InMemoryStore;
use ace_core::registry::{BuildContext, NoKeys, Registry, SharedKey, Stack};
use ace_core::traits::{Approver, Planner};

/// A stack over a fake world: fake camera, grounder and tracker, scripted policy, recording arm,
/// in-memory journal; planner and approver as given.
pub fn fake_stack(
    world: &FakeWorld,
    planner: impl Planner + 'static,
    approver: impl Approver + 'static,
    arm: RecordingArm,
    engine: EngineConfig,
) -> Stack {
    Stack {
        planner: Box::new(planner),
        grounder: Box::new(FakeGrounder::new(world.clone())),
        tracker: Box::new(FakeTracker::new(world.clone())),
        policy: Box::new(ScriptedPolicy::new(Some(world.clone()), 2, 4)),
        arm: Box::new(arm),
        camera: Box::new(FakeCamera::new(world.clone())),
        approver: Box::new(approver),
        memory: Box::new(InMemoryStore::new()),
        engine,
    }
}

/// `[policy] kind = "scripted"` keys.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedPolicyConfig {
    /// Chunks per primitive.
    #[serde(default = "two")]
    pub chunks: usize,
    /// Actions per chunk.
    #[serde(default = "four")]
    pub chunk_len: usize,
}

fn two() -> usize {
    2
}
fn four() -> usize {
    4
}

/// `[planner] kind = "scripted"` keys: one plan of steps `pick → zone`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedPlannerConfig {
    /// Steps as `[object id, zone]` pairs.
    pub steps: Vec<(String, String)>,
}

/// Registers the doubles under test kinds (`fake`, `scripted`, `recording`) over one fake world
/// shared through the [`BuildContext`] (the number-cubes world).
pub fn register(r: &mut Registry) {
    const WORLD: SharedKey<FakeWorld> = SharedKey::new("testkit-world");
    fn world(ctx: &BuildContext) -> ace_core::Result<FakeWorld> {
        Ok((*ctx.shared(&WORLD, || Ok(FakeWorld::number_cubes()))?).clone())
    }
    r.planner("scripted", |c: ScriptedPlannerConfig, _| {
        let steps = c
            .steps
            .iter()
            .enumerate()
            .map(|(i, (o, z))| step(&format!("s{}", i + 1), o, z))
            .collect();
        Ok(Box::new(ScriptedPlanner::new(plan(steps))))
    });
    r.grounder("fake", |_: NoKeys, ctx| {
        Ok(Box::new(FakeGrounder::new(world(ctx)?)))
    });
    r.tracker("fake", |_: NoKeys, ctx| {
        Ok(Box::new(FakeTracker::new(world(ctx)?)))
    });
    r.policy("scripted", |c: ScriptedPolicyConfig, ctx| {
        Ok(Box::new(ScriptedPolicy::new(
            Some(world(ctx)?),
            c.chunks,
            c.chunk_len,
        )))
    });
    r.arm("recording", |_: NoKeys, ctx| {
        Ok(Box::new(RecordingArm::new(Some(world(ctx)?))))
    });
    r.camera("fake", |_: NoKeys, ctx| {
        Ok(Box::new(FakeCamera::new(world(ctx)?)))
    });
    r.approver("scripted", |_: NoKeys, ctx| {
        Ok(Box::new(ScriptedApprover::new(Some(world(ctx)?), [])))
    });
}

/// The LeRobot venv's python for tests that check files with LeRobot itself:
/// `ACE_LEROBOT_PYTHON`, else the one `tools/setup-lerobot.sh` links at `<repo>/.lerobot-venv`;
/// `None` when neither exists (the caller says it skipped).
pub fn lerobot_python() -> Option<std::path::PathBuf> {
    let p = std::env::var_os("ACE_LEROBOT_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.lerobot-venv/bin/python")
        });
    p.exists().then_some(p)
}
