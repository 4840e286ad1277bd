//! `ace run`: build the stack from its file, run the engine, print transitions and a summary.

use std::io::Write;
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use ace_core::{BuildContext, Engine, Registry, RunSummary, Slot, TaskId};
use anyhow::Context;

use crate::cli::{RunArgs, load_config};

pub(crate) async fn run(args: RunArgs, registry: Registry) -> anyhow::Result<ExitCode> {
    let mut cfg = load_config(&args.config, &registry)?;
    if let Some(kind) = &args.approval {
        let keys = if cfg.slot(Slot::Approval).kind == *kind {
            cfg.slot(Slot::Approval).keys.clone()
        } else {
            toml::Table::new()
        };
        cfg.set_slot(Slot::Approval, kind.clone(), keys);
        registry.validate(&cfg).context("--approval")?;
    }
    let ctx = BuildContext::new(cfg.base_dir.clone(), args.seed);
    let stack = registry.build(&cfg, &ctx)?;
    let sim = ace_backends::sim::sim_world(&ctx, "ace run").ok();
    let mut engine = Engine::new(stack);
    let handle = engine.handle();
    let mut events = engine.subscribe();
    let mut scorer_events = engine.subscribe();
    let collected = tokio::spawn(async move {
        let mut v = Vec::new();
        while let Ok(e) = scorer_events.recv().await {
            v.push(e);
        }
        v
    });
    let quiet = args.quiet;
    // A spinner says the run is alive while a step executes; lines go above it. Without a
    // terminal (pipes, CI) plain lines only.
    let spinner = (!quiet && std::io::IsTerminal::is_terminal(&std::io::stdout())).then(|| {
        let pb = indicatif::ProgressBar::new_spinner();
        pb.enable_steady_tick(std::time::Duration::from_millis(120));
        pb
    });
    let printer = tokio::spawn(async move {
        while let Ok(e) = events.recv().await {
            if quiet {
                continue;
            }
            if let Some(line) = crate::print::line(&e) {
                match &spinner {
                    Some(pb) => {
                        pb.println(line);
                        pb.set_message(crate::print::waiting_for(&e));
                    }
                    None => println!("{line}"),
                }
            }
        }
        if let Some(pb) = spinner {
            pb.finish_and_clear();
        }
    });
    let cancel = handle.clone();
    tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            eprintln!("\ninterrupted: stopping the arm");
            cancel.cancel();
        }
    });
    let result = match &args.resume {
        Some(task) => engine.resume(TaskId::new(task)).await,
        None => {
            let task = args
                .task
                .clone()
                .unwrap_or_else(|| default_task_id(args.seed));
            let instruction = args.instruction.clone().unwrap_or_default();
            engine.run(TaskId::new(task), instruction).await
        }
    };
    let store = engine.store();
    drop(engine);
    let _ = printer.await;
    let events = collected.await.unwrap_or_default();
    let summary = result?;
    print_summary(&summary);
    // In simulation a formula episode also gets the paper's fine-grained score.
    if let (Some(world), Some(target)) = (
        sim,
        ace_backends::rules::formula_target(&summary.instruction),
    ) {
        let truth = world.truth().await?;
        let mem = ace_core::Memory::replay(&store.load(&summary.task_id).await?);
        let fgs = crate::bench::trial::formula_score(&events, &mem, &truth, target);
        println!(
            "score      {} / 20 (fine-grained, target {target})",
            fgs.total
        );
    }
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&summary)?;
        if path.as_os_str() == "-" {
            println!("{json}");
        } else {
            std::fs::File::create(path)
                .and_then(|mut f| f.write_all(json.as_bytes()))
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(if summary.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn default_task_id(seed: u64) -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("run-{secs}-s{seed}")
}

fn print_summary(s: &RunSummary) {
    println!("--- summary: {}", s.task_id);
    println!("status     {:?}", s.status);
    println!(
        "steps      {} done of {} planned",
        s.steps_done, s.steps_planned
    );
    println!(
        "recovery   {} retries, {} repairs, {} replans; reviews: {} approved, {} corrected, {} rejected",
        s.retries, s.repairs, s.replans, s.approvals, s.corrections, s.rejections
    );
    println!("control    {} ticks", s.ticks);
    println!("wall       {:.2} s", s.wall.as_secs_f64());
    let stages: Vec<String> = s
        .stage_time
        .iter()
        .map(|(k, v)| format!("{k} {:.2}s", v.as_secs_f64()))
        .collect();
    println!("stages     {}", stages.join(", "));
}
