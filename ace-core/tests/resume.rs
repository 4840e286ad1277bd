//! Resume: a run really killed (SIGKILL, in a child process) after step 2 of 3 resumes from its
//! run directory with objects and dialogue intact, and re-observes the world before trusting
//! its journal; an interrupted run whose world is unchanged only does what is left.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use ace_core::memory::RunOrigin;
use ace_core::memory::{Memory, RunDirStore};
use ace_core::{
    Approver, BackendInfo, Engine, EngineConfig, EventKind, MemoryStore, Proposal, Record, TaskId,
    Verdict,
};
use ace_testkit::{FakeWorld, RecordingArm, ScriptedPlanner, fake_stack, plan, step};

const CHILD_ENV: &str = "ACE_RESUME_TEST_RUN_DIR";
const READY: &str = "ACE-CHILD-REVIEWING-STEP-3";

/// Approves, but on step 3 announces itself and never answers: the parent kills the process.
struct StallOnThird;

#[async_trait::async_trait]
impl Approver for StallOnThird {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("test-stall", "stalls on s3", [])
    }
    async fn review(&self, p: &Proposal) -> ace_core::Result<Verdict> {
        if p.step.id == "s3" {
            println!("{READY}");
            std::future::pending::<()>().await;
        }
        Ok(Verdict::Approve)
    }
}

fn three() -> ace_core::Plan {
    plan(vec![
        step("s1", "cube_3", "slot 1"),
        step("s2", "cube_plus", "slot 2"),
        step("s3", "cube_4", "slot 3"),
    ])
}

fn steps_started(events: &[ace_core::Event]) -> Vec<String> {
    events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::StepStarted { .. }))
        .filter_map(|e| e.step_id.clone())
        .collect()
}

fn recheck_reopened(events: &[ace_core::Event]) -> Vec<String> {
    events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Rechecked { reopened, .. } => Some(reopened.clone()),
            _ => None,
        })
        .flatten()
        .map(|(s, _)| s)
        .collect()
}

fn cfg() -> EngineConfig {
    EngineConfig {
        save_frames: false,
        ..EngineConfig::default()
    }
}

/// The child's body: runs the task until the parent kills it. Ignored unless spawned.
#[test]
#[ignore = "run only as the child of killed_run_resumes_at_the_next_step"]
fn child_process_entry() {
    let Ok(dir) = std::env::var(CHILD_ENV) else {
        return;
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let world = FakeWorld::number_cubes();
        let mut stack = fake_stack(
            &world,
            ScriptedPlanner::new(three()),
            StallOnThird,
            RecordingArm::new(Some(world.clone())),
            cfg(),
        );
        stack.memory = Box::new(RunDirStore::new(&dir));
        let mut engine = Engine::new(stack);
        let _ = engine.run(TaskId::new("killed"), "make 3 + 4").await;
    });
    unreachable!("the parent kills this process while step 3 awaits review");
}

#[tokio::test]
async fn killed_run_resumes_at_the_next_step() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "child_process_entry",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let ready = tokio::task::spawn_blocking(move || {
        BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .any(|l| l.contains(READY))
    });
    let ready = tokio::time::timeout(std::time::Duration::from_secs(60), ready).await;
    child.kill().unwrap(); // SIGKILL: no destructor, no flush, no journal close.
    child.wait().unwrap();
    assert!(
        matches!(ready, Ok(Ok(true))),
        "the child never reached step 3"
    );

    let store = RunDirStore::new(dir.path());
    let task = TaskId::new("killed");
    let before = store.load(&task).await.unwrap();
    assert!(
        !matches!(before.last(), Some(Record::TaskFinished { .. })),
        "a killed run has no end record"
    );
    let mem = Memory::replay(&before);
    assert_eq!(
        mem.live.workflow.cursor(),
        2,
        "steps 1 and 2 were done when killed"
    );
    let objects_before = mem.objects.len();
    assert!(objects_before >= 10, "surveyed objects are in the journal");

    // Resume in a fresh engine: the planner has nothing scripted, so any planning call would fail.
    let world = FakeWorld::number_cubes();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::default(),
        ace_core::approve::AutoApprover,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    stack.memory = Box::new(RunDirStore::new(dir.path()));
    let mut engine = Engine::new(stack);
    let mut events = engine.subscribe();
    let s = engine.resume(task.clone()).await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let mut s_events = Vec::new();
    while let Ok(e) = events.try_recv() {
        s_events.push(e);
    }
    let started = steps_started(&s_events);
    // The resumed world is a fresh one: every cube is back where it started, so the journal's
    // "s1 and s2 are done" is no longer true. The engine looks, reopens both and does them again.
    assert_eq!(
        started,
        ["s1", "s2", "s3"],
        "undone steps run again, in order"
    );
    let reopened = recheck_reopened(&s_events);
    assert_eq!(reopened, ["s1", "s2"]);
    for (cube, slot) in [
        ("cube_3", "slot 1"),
        ("cube_plus", "slot 2"),
        ("cube_4", "slot 3"),
    ] {
        assert!(world.in_zone(cube, slot), "{cube} in {slot}");
    }
    let after = Memory::replay_checked(&store.load(&task).await.unwrap()).unwrap();
    assert_eq!(
        after.objects.len(),
        objects_before,
        "object identities survive"
    );
    assert_eq!(
        after.dialogue.turns()[0].text,
        "make 3 + 4",
        "dialogue survives"
    );
    assert_eq!(after.live.workflow.done().count(), 3);
    let _ = store.info();
}

/// Interrupts the run (as a signal handler would) when step 3 comes to review.
type HandleSlot = std::sync::Arc<std::sync::Mutex<Option<ace_core::EngineHandle>>>;
struct InterruptOnThird(HandleSlot);

#[async_trait::async_trait]
impl Approver for InterruptOnThird {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("test-interrupt", "interrupts on s3", [])
    }
    async fn review(&self, p: &Proposal) -> ace_core::Result<Verdict> {
        if p.step.id == "s3" {
            if let Some(h) = self.0.lock().unwrap().as_ref() {
                h.interrupt("SIGTERM");
            }
            std::future::pending::<()>().await;
        }
        Ok(Verdict::Approve)
    }
}

fn origin(seed: u64) -> RunOrigin {
    RunOrigin {
        seed,
        stack: "0123456789abcdef".into(),
    }
}

#[tokio::test]
async fn interrupted_run_resumes_without_redoing_what_still_holds() {
    let dir = tempfile::tempdir().unwrap();
    let world = FakeWorld::number_cubes();
    let task = TaskId::new("interrupted");
    let slot = HandleSlot::default();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(three()),
        InterruptOnThird(slot.clone()),
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    stack.memory = Box::new(RunDirStore::new(dir.path()));
    let mut engine = Engine::new(stack).with_origin(origin(7));
    *slot.lock().unwrap() = Some(engine.handle());
    let err = engine.run(task.clone(), "make 3 + 4").await.unwrap_err();
    assert_eq!(err.kind(), ace_core::ErrorKind::Cancelled);
    drop(engine);
    let store = RunDirStore::new(dir.path());
    let journal = store.load(&task).await.unwrap();
    assert!(
        matches!(journal.last(), Some(Record::Interrupted { reason }) if reason == "SIGTERM"),
        "{:?}",
        journal.last()
    );

    // A fresh run may not reuse the task's name.
    let fresh = |planner: ScriptedPlanner| {
        let mut stack = fake_stack(
            &world,
            planner,
            ace_core::approve::AutoApprover,
            RecordingArm::new(Some(world.clone())),
            cfg(),
        );
        stack.memory = Box::new(RunDirStore::new(dir.path()));
        stack
    };
    let err = Engine::new(fresh(ScriptedPlanner::new(three())))
        .run(task.clone(), "again")
        .await
        .unwrap_err();
    assert!(err.to_string().contains("already exists"), "{err}");
    // Another seed is another world: refused, naming both.
    let err = Engine::new(fresh(ScriptedPlanner::default()))
        .with_origin(origin(8))
        .resume(task.clone())
        .await
        .unwrap_err();
    assert!(
        err.to_string().contains("seed 7") && err.to_string().contains("seed 8"),
        "{err}"
    );
    assert_eq!(
        store.load(&task).await.unwrap(),
        journal,
        "refusals write nothing"
    );

    // The same world, unchanged: steps 1 and 2 still hold, only step 3 runs.
    let mut engine = Engine::new(fresh(ScriptedPlanner::default())).with_origin(origin(7));
    let mut events = engine.subscribe();
    let s = engine.resume(task.clone()).await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    let mut all = Vec::new();
    while let Ok(e) = events.try_recv() {
        all.push(e);
    }
    assert_eq!(steps_started(&all), ["s3"]);
    assert!(recheck_reopened(&all).is_empty());
    let mem = Memory::replay_checked(&store.load(&task).await.unwrap()).unwrap();
    assert_eq!(mem.live.interruptions, 1);
    assert_eq!(mem.live.origin, Some(origin(7)));
}

#[tokio::test]
async fn a_task_killed_before_its_plan_resumes_by_planning() {
    let dir = tempfile::tempdir().unwrap();
    let task = TaskId::new("unplanned");
    let store = RunDirStore::new(dir.path());
    store
        .append(
            &task,
            &Record::TaskStarted {
                instruction: "make 3 + 4".into(),
                max_dialogue_turns: 20,
                origin: None,
            },
        )
        .await
        .unwrap();
    drop(store);
    let world = FakeWorld::number_cubes();
    let mut stack = fake_stack(
        &world,
        ScriptedPlanner::new(three()),
        ace_core::approve::AutoApprover,
        RecordingArm::new(Some(world.clone())),
        cfg(),
    );
    stack.memory = Box::new(RunDirStore::new(dir.path()));
    let s = Engine::new(stack).resume(task).await.unwrap();
    assert!(s.success(), "{:?}", s.status);
    assert_eq!(s.steps_done, 3, "not `0 of 0 steps`");
    assert!(world.in_zone("cube_4", "slot 3"));
}
