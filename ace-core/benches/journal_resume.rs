//! Resume cost against journal length: loading a run-dir journal (read, parse, sequence checks)
//! and replaying it into memory (grammar checks), at 10² … 10⁵ records.
//!
//! The records are a real journal's: a 3-step task run on the test kit's fake world into a
//! run directory; longer journals repeat its body records that the grammar allows anywhere
//! (object sightings, appearances, dialogue, tracking on/off) after its plan, as a long task
//! with many observations would.

use std::path::Path;

use ace_core::memory::RunDirStore;
use ace_core::{Engine, EngineConfig, Memory, MemoryStore, Record, TaskId};
use ace_testkit::{
    FakeWorld, RecordingArm, ScriptedApprover, ScriptedPlanner, fake_stack, plan, step,
};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn real_journal(rt: &tokio::runtime::Runtime, root: &Path) -> Vec<Record> {
    let world = FakeWorld::number_cubes();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(plan(vec![
            step("s1", "cube_3", "slot 1"),
            step("s2", "cube_plus", "slot 2"),
            step("s3", "cube_4", "slot 3"),
        ])),
        ScriptedApprover::new(Some(world.clone()), []),
        RecordingArm::new(Some(world.clone())),
        EngineConfig::default(),
    );
    stack.memory = Box::new(RunDirStore::new(root));
    let task = TaskId::new("source");
    let s = rt
        .block_on(Engine::new(stack).run(task.clone(), "make 3 + 4"))
        .unwrap();
    assert!(s.success());
    rt.block_on(RunDirStore::new(root).load(&task)).unwrap()
}

/// `n` records: the real journal's head (up to its end) and then its free body records again.
fn lengthened(real: &[Record], n: usize) -> Vec<Record> {
    let head: Vec<Record> = real
        .iter()
        .filter(|r| !matches!(r, Record::TaskFinished { .. }))
        .cloned()
        .collect();
    let free: Vec<&Record> = real
        .iter()
        .filter(|r| {
            matches!(
                r,
                Record::ObjectUpserted { .. }
                    | Record::AppearanceStored { .. }
                    | Record::Said { .. }
                    | Record::Tracking { .. }
            )
        })
        .collect();
    let mut out = head;
    let mut i = 0;
    while out.len() < n {
        out.push(free[i % free.len()].clone());
        i += 1;
    }
    out.truncate(n);
    out
}

/// Writes the records as the run-dir store does: one JSON object per line with its `seq`.
fn write_journal(store: &RunDirStore, task: &TaskId, records: &[Record]) {
    let dir = store.task_dir(task);
    std::fs::create_dir_all(&dir).unwrap();
    let mut text = String::new();
    for (i, r) in records.iter().enumerate() {
        let mut v = serde_json::to_value(r).unwrap();
        v.as_object_mut()
            .unwrap()
            .insert("seq".into(), (i as u64 + 1).into());
        text.push_str(&serde_json::to_string(&v).unwrap());
        text.push('\n');
    }
    eprintln!("{} records: {} bytes", records.len(), text.len());
    std::fs::write(dir.join(ace_core::memory::JOURNAL_FILE), text).unwrap();
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let real = real_journal(&rt, &tmp.path().join("source"));
    let store = RunDirStore::new(tmp.path().join("long"));
    let mut g = c.benchmark_group("journal_resume");
    g.sample_size(10);
    for n in [100usize, 1_000, 10_000, 100_000] {
        let task = TaskId::new(format!("n{n}"));
        write_journal(&store, &task, &lengthened(&real, n));
        let loaded = rt.block_on(store.load(&task)).unwrap();
        assert_eq!(loaded.len(), n, "the written journal loads whole");
        Memory::replay_checked(&loaded).expect("the lengthened journal keeps the grammar");
        g.bench_with_input(BenchmarkId::new("load", n), &task, |b, task| {
            b.iter(|| rt.block_on(store.load(task)).unwrap())
        });
        g.bench_with_input(BenchmarkId::new("replay", n), &loaded, |b, records| {
            b.iter(|| Memory::replay_checked(records).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
