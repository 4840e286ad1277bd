//! A run really killed (SIGKILL, in a child process) after step 2 of 3 resumes at step 3 from its
//! run directory, with objects and dialogue intact.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use ace_core::memory::{Memory, RunDirStore};
use ace_core::testkit::{FakeWorld, RecordingArm, ScriptedPlanner, fake_stack, plan, step};
use ace_core::{
    Approver, BackendInfo, Engine, EngineConfig, EventKind, MemoryStore, Proposal, Record, TaskId,
    Verdict,
};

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
    let mut started = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let EventKind::StepStarted { .. } = e.kind {
            started.push(e.step_id.unwrap());
        }
    }
    assert_eq!(started, ["s3"], "only step 3 runs after resuming");
    assert!(world.in_zone("cube_4", "slot 3"));
    let cube3 = world.object("cube_3").unwrap();
    assert_eq!(
        (cube3.x, cube3.y),
        (34, 10),
        "steps 1 and 2 are not executed again"
    );
    let after = Memory::replay(&store.load(&task).await.unwrap());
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
