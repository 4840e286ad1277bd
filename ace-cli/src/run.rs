//! `ace run`: build the stack from its file, run the engine, print transitions and a summary.

use std::io::Write;
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use ace_core::memory::RunOrigin;
use ace_core::{BuildContext, Engine, Registry, RunSummary, Slot, TaskId};
use anyhow::Context;

use crate::cli::{RunArgs, load_config};

/// What `ace run --json` writes: the summary and, in simulation, what the ground truth says.
#[derive(Debug, serde::Serialize)]
struct RunReport<'a> {
    #[serde(flatten)]
    summary: &'a RunSummary,
    /// Whether the run counts as a success: the engine's verdict and, in simulation, the truth.
    success: bool,
    ground_truth: Option<crate::bench::trial::GroundTruth>,
}

/// The seed a task was started with, read from its journal (`None` for a new task).
async fn journaled_seed(
    registry: &Registry,
    cfg: &ace_core::StackConfig,
    task: &TaskId,
) -> anyhow::Result<Option<u64>> {
    let ctx = BuildContext::new(cfg.base_dir.clone(), 0);
    let store = registry.build_memory(cfg.slot(Slot::Memory), &ctx)?;
    let records = store.load(task).await?;
    Ok(ace_core::Memory::replay(&records)
        .live
        .origin
        .map(|o| o.seed))
}

pub(crate) async fn run(args: RunArgs, mut registry: Registry) -> anyhow::Result<ExitCode> {
    let mut cfg = load_config(&args.config, &registry)?;
    // `--ui` reviews on the console unless `--approval` names another approver (then the page
    // only shows the run, takes messages and stops the arm).
    let approval = match (&args.approval, args.ui) {
        (Some(kind), _) => Some(kind.clone()),
        (None, true) => Some("web".to_string()),
        (None, false) => None,
    };
    if let Some(kind) = &approval {
        let keys = if cfg.slot(Slot::Approval).kind == *kind {
            cfg.slot(Slot::Approval).keys.clone()
        } else {
            toml::Table::new()
        };
        cfg.set_slot(Slot::Approval, kind.clone(), keys);
        registry.validate(&cfg).context("--approval")?;
    }
    let resume = args.resume.as_deref().map(TaskId::new);
    // A resumed task keeps its seed: the simulator's layout and seeded backends depend on it.
    let seed = match (&resume, args.seed) {
        (Some(task), None) => journaled_seed(&registry, &cfg, task).await?.unwrap_or(0),
        (_, seed) => seed.unwrap_or(0),
    };
    let origin = RunOrigin {
        seed,
        stack: cfg.fingerprint(),
    };
    let json_stdout = args.json.as_ref().is_some_and(|p| p.as_os_str() == "-");
    let task = match &resume {
        Some(task) => task.clone(),
        None => TaskId::new(args.task.clone().unwrap_or_else(|| default_task_id(seed))),
    };
    let dir = run_dir(&cfg, &task);
    // The person's approver: `[approval]`, or the one a calibrated approver asks.
    let (person, person_keys) = asked_approver(&cfg);
    // The terminal reviewer's pictures go in the run directory (review/) unless the stack
    // file says where.
    let terminal = person == "terminal";
    if let Some(d) = &dir
        && terminal
        && !person_keys.contains_key("overlay_dir")
    {
        let review = std::path::absolute(d.join("review")).unwrap_or_else(|_| d.join("review"));
        set_asked_key(
            &mut cfg,
            "overlay_dir",
            toml::Value::String(review.to_string_lossy().into_owned()),
        );
    }
    let web = person == "web";
    let console = (args.ui || web).then(ace_console::Console::new);
    let console_opts = match &console {
        Some(_) => Some(crate::console::options(
            web.then_some(&person_keys),
            &args.serve,
        )?),
        None => None,
    };
    if let Some(c) = &console {
        ace_console::register_with(&mut registry, c.clone());
    }
    let messages = ace_backends::approvers::MessageSlot::default();
    if terminal {
        ace_backends::approvers::register_with_messages(&mut registry, messages.clone());
    }
    let ctx = BuildContext::new(cfg.base_dir.clone(), seed);
    let stack = registry.build(&cfg, &ctx)?;
    let sim = ace_backends::sim::sim_world(&ctx, "ace run").ok();
    let mut engine = Engine::new(stack).with_origin(origin);
    let handle = engine.handle();
    let _ = messages.set(handle.clone());
    let mut events = engine.subscribe();
    let mut scorer_events = engine.subscribe();
    let collected = tokio::spawn(async move {
        let mut v = Vec::new();
        while let Some(e) = crate::events::next(&mut scorer_events).await {
            v.push(e);
        }
        v
    });
    let quiet = args.quiet;
    let recorder = dir
        .as_ref()
        .map(|d| crate::events::record(engine.subscribe(), d.join(ace_console::EVENTS_FILE)));
    let mut served = None;
    let mut follower = None;
    let mut viewer = None;
    if let (Some(c), Some(opts)) = (&console, console_opts) {
        served = Some(crate::console::serve(c, opts, json_stdout).await?);
        c.attach(handle.clone());
        if let Some(d) = &dir {
            c.set_run_dir(d.clone());
        }
        c.push(ace_console::Push::Hello {
            task: task.to_string(),
            mode: "live",
            artifacts: Vec::new(),
        });
        follower = Some(c.follow(engine.subscribe(), engine.store(), task.clone()));
        // The executing step live, about three pictures a second.
        viewer = Some(c.follow_view(engine.watch_view(), std::time::Duration::from_millis(300)));
    }
    // A spinner says the run is alive while a step executes; lines go above it. Without a
    // terminal (pipes, CI) plain lines only. `--json -` keeps stdout for the JSON alone.
    // No spinner while a person answers prompts at this terminal: its redraws would hide them.
    let spinner = (!quiet
        && !json_stdout
        && !terminal
        && std::io::IsTerminal::is_terminal(&std::io::stdout()))
    .then(|| {
        let pb = indicatif::ProgressBar::new_spinner();
        pb.enable_steady_tick(std::time::Duration::from_millis(120));
        pb
    });
    let printer = tokio::spawn(async move {
        while let Some(e) = crate::events::next(&mut events).await {
            if quiet {
                continue;
            }
            if let Some(line) = crate::print::line(&e) {
                match &spinner {
                    Some(pb) => {
                        pb.println(line);
                        pb.set_message(crate::print::waiting_for(&e));
                    }
                    None if json_stdout => eprintln!("{line}"),
                    None => println!("{line}"),
                }
            }
        }
        if let Some(pb) = spinner {
            pb.finish_and_clear();
        }
    });
    let cancel = handle.clone();
    let caught = crate::signals::watch(move |_, name| {
        eprintln!("\ninterrupted by {name}: stopping the arm");
        cancel.interrupt(name);
    })
    .context("cannot install the signal handlers")?;
    let result = match &resume {
        Some(task) => engine.resume(task.clone()).await,
        None => {
            let instruction = args.instruction.clone().unwrap_or_default();
            engine.run(task.clone(), instruction).await
        }
    };
    let store = engine.store();
    drop(engine);
    let _ = printer.await;
    let events = collected.await.unwrap_or_default();
    if let Some(r) = recorder {
        let _ = r.await;
    }
    // The page sees the run's end before the server goes.
    if let Some(f) = follower {
        let _ = f.await;
    }
    if let Some(v) = viewer {
        // Its engine is gone, so it has ended or is about to.
        v.abort();
    }
    if let Some(s) = served {
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        let _ = tokio::time::timeout(std::time::Duration::from_secs(2), s.shutdown()).await;
    }
    // A signal exits as the shells expect (128 + its number); a stop pressed on the console as
    // SIGINT's 130: both are "interrupted, resumable".
    let stopped = caught
        .exit_code()
        .or(handle.token().is_cancelled().then_some(130));
    if let (Err(e), Some(code)) = (&result, stopped)
        && e.kind() == ace_core::ErrorKind::Cancelled
    {
        let why = if caught.signal().is_some() {
            "interrupted"
        } else {
            "stopped from the console"
        };
        eprintln!(
            "arm stopped; task {task} was {why}. Continue it with: ace run --config {} --resume {task}",
            args.config.display()
        );
        return Ok(ExitCode::from(code));
    }
    let summary = result?;
    let out = |line: String| {
        if json_stdout {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    };
    print_summary(&summary, &out);
    if let Some(dir) = &dir {
        out(format!(
            "run dir    {} (journal, masks/, overlays/, appearance/)",
            dir.display()
        ));
    }
    // In simulation the task is judged against the ground truth too.
    let ground_truth = match sim {
        Some(world) => {
            let truth = world.truth().await?;
            let mem = ace_core::Memory::replay(&store.load(&summary.task_id).await?);
            let checks = crate::bench::tasks::builtin();
            crate::bench::tasks::judge(&checks, &events, &mem, &truth, summary.success())
        }
        None => None,
    };
    if let Some(g) = &ground_truth {
        if let Some(score) = g.score {
            out(format!(
                "score      {score} / 20 (fine-grained, {})",
                g.asked
            ));
        }
        out(format!(
            "truth      the scene {} the instruction",
            if g.satisfied {
                "satisfies"
            } else {
                "does NOT satisfy"
            }
        ));
        if !g.agrees {
            eprintln!(
                "warning: the engine's verdict ({:?}) disagrees with the simulator's ground truth",
                summary.status
            );
        }
    }
    let success = summary.success() && ground_truth.as_ref().is_none_or(|g| g.satisfied);
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&RunReport {
            summary: &summary,
            success,
            ground_truth,
        })?;
        if json_stdout {
            println!("{json}");
        } else {
            std::fs::File::create(path)
                .and_then(|mut f| f.write_all(json.as_bytes()))
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(if success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// A task id no other run picks: the time to the microsecond, the process id and the seed.
fn default_task_id(seed: u64) -> String {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    format!(
        "run-{}-{:06}-p{}-s{seed}",
        now.as_secs(),
        now.subsec_micros(),
        std::process::id()
    )
}

/// The task's run directory, for a `run-dir` memory: `[memory] path` resolved against the
/// stack file's folder, with `dir/..` steps taken out (the journal's artifact paths are
/// relative to it).
fn run_dir(cfg: &ace_core::StackConfig, task: &ace_core::TaskId) -> Option<std::path::PathBuf> {
    let slot = cfg.slot(ace_core::Slot::Memory);
    if slot.kind != "run-dir" {
        return None;
    }
    let path = slot
        .keys
        .get("path")
        .and_then(|v| v.as_str())
        .unwrap_or("runs");
    let mut out = std::path::PathBuf::new();
    for c in cfg.base_dir.join(path).join(task.as_str()).components() {
        match c {
            std::path::Component::ParentDir if out.file_name().is_some() => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    Some(out)
}

fn print_summary(s: &RunSummary, out: &impl Fn(String)) {
    out(format!("--- summary: {}", s.task_id));
    out(format!(
        "status     {}",
        match &s.status {
            ace_core::TaskStatus::Running => "running (not finished)".to_string(),
            ace_core::TaskStatus::Succeeded => "succeeded".to_string(),
            ace_core::TaskStatus::Aborted { reason } => format!("aborted: {reason}"),
        }
    ));
    out(format!(
        "steps      {} done of {} planned",
        s.steps_done, s.steps_planned
    ));
    out(format!(
        "recovery   {} retries, {} repairs, {} replans; reviews: {} approved, {} corrected, {} rejected",
        s.retries, s.repairs, s.replans, s.approvals, s.corrections, s.rejections
    ));
    out(format!("control    {} ticks", s.ticks));
    out(format!("wall       {:.2} s", s.wall.as_secs_f64()));
    let stages: Vec<String> = s
        .stage_time
        .iter()
        .map(|(k, v)| format!("{k} {:.2}s", v.as_secs_f64()))
        .collect();
    out(format!("stages     {}", stages.join(", ")));
}

/// The kind and keys of the approver that asks a person: `[approval]` itself, or for
/// `kind = "calibrated"` its `[approval.ask]` table.
fn asked_approver(cfg: &ace_core::StackConfig) -> (String, toml::Table) {
    let slot = cfg.slot(Slot::Approval);
    if slot.kind == ace_core::approve::CALIBRATED
        && let Ok(ask) = slot
            .decode::<ace_core::approve::CalibratedConfig>()
            .and_then(|c| c.ask_slot())
    {
        return ask;
    }
    (slot.kind.clone(), slot.keys.clone())
}

/// Sets `key` on the approver that asks a person (see [`asked_approver`]).
fn set_asked_key(cfg: &mut ace_core::StackConfig, key: &str, value: toml::Value) {
    let slot = cfg.slot(Slot::Approval);
    let (kind, mut keys) = (slot.kind.clone(), slot.keys.clone());
    match keys.get_mut("ask") {
        Some(toml::Value::Table(ask)) if kind == ace_core::approve::CALIBRATED => {
            ask.insert(key.into(), value);
        }
        _ => {
            keys.insert(key.into(), value);
        }
    }
    cfg.set_slot(Slot::Approval, kind, keys);
}
