//! Engine overhead per control tick with test doubles: one step of 2 000 ticks, timed per tick.
//!
//! `control-only` tracks once per step (the control loop, its channels and the arm's mutex);
//! `with-perception` captures and tracks after every tick on a 64×48 fake camera.

use std::time::{Duration, Instant};

use ace_core::{BBox, Engine, EngineConfig, TaskId};
use ace_testkit::{
    FakeObject, FakeWorld, RecordingArm, ScriptedApprover, ScriptedPlanner, ScriptedPolicy,
    fake_stack, plan, step,
};
use criterion::{Criterion, criterion_group, criterion_main};

const CHUNKS: usize = 250;
const CHUNK_LEN: usize = 8;
const TICKS: u32 = (CHUNKS * CHUNK_LEN) as u32;

fn world() -> FakeWorld {
    let w = FakeWorld::new(64, 48);
    w.add_object(FakeObject {
        id: "cube".into(),
        label: "cube".into(),
        attributes: Default::default(),
        x: 4,
        y: 4,
        size: 6,
        visible: true,
        rgb: [200, 30, 30],
    });
    w.add_zone(
        "slot",
        BBox {
            x0: 40,
            y0: 30,
            x1: 50,
            y1: 40,
        },
    );
    w
}

fn run_once(rt: &tokio::runtime::Runtime, track_every: u32) -> Duration {
    let w = world();
    let cfg = EngineConfig {
        max_ticks: TICKS + 1,
        track_every,
        lost_frames: u32::MAX,
        save_frames: false,
        ..EngineConfig::default()
    };
    let mut stack = fake_stack(
        &w,
        ScriptedPlanner::new(plan(vec![step("s1", "cube", "slot")])),
        ScriptedApprover::new(None, []),
        RecordingArm::new(Some(w.clone())),
        cfg,
    );
    stack.policy = Box::new(ScriptedPolicy::new(Some(w.clone()), CHUNKS, CHUNK_LEN));
    let mut engine = Engine::new(stack);
    let t = Instant::now();
    let s = rt
        .block_on(engine.run(TaskId::new("bench"), "bench"))
        .unwrap();
    let elapsed = t.elapsed();
    assert_eq!(s.ticks, TICKS as u64);
    elapsed / TICKS
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut g = c.benchmark_group("engine_per_tick");
    g.sample_size(20);
    for (name, every) in [("control-only", TICKS * 2), ("with-perception", 1)] {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| (0..iters).map(|_| run_once(&rt, every)).sum())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
