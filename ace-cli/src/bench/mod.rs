//! `ace bench`: the paper's evaluation protocol in simulation.
//!
//! N trials with seeded layouts and paraphrased instructions; success by the ground truth, the
//! 20-point fine-grained score for formula assembly, grounding accuracy, and the secondary
//! metrics; `--approval auto | oracle` is the paper's human-verification ablation.

pub mod bank;
mod html;
pub mod probe;
mod report;
pub mod score;
mod sweep;
pub mod tasks;
pub mod trial;

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{ExitCode, Stdio};
use std::sync::{Arc, Mutex};

use ace_core::{Registry, Slot, StackConfig};
use anyhow::Context;
use clap::Args;

use bank::{Bank, Task};
use trial::TrialRecord;

/// `ace bench` arguments.
#[derive(Debug, Args, Clone)]
pub(crate) struct BenchArgs {
    /// The stack file (a simulated arm: the metrics read ground truth).
    #[arg(short, long)]
    pub(crate) config: PathBuf,
    /// Which task family.
    #[arg(long, value_enum)]
    pub(crate) task: Task,
    /// How many trials.
    #[arg(long, default_value_t = 10)]
    pub(crate) trials: usize,
    /// Seed of the whole run (each trial's layout, phrasing and noise derive from it).
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Override `[approval] kind`: `auto` (no human), `oracle` (simulated human), or
    /// `calibrated` (the simulated human asked only below `--approval-threshold`).
    #[arg(long)]
    pub(crate) approval: Option<String>,
    /// With `--approval calibrated` or `--sweep`: the fit file from `ace approval fit`
    /// (without one, the estimate is the grounder's score).
    #[arg(long, value_name = "FILE")]
    pub(crate) approval_fit: Option<PathBuf>,
    /// With `--approval calibrated`: the threshold (default: the fit's own).
    #[arg(long, value_name = "P")]
    pub(crate) approval_threshold: Option<f64>,
    /// The approval-efficiency curve: run the bench once per point, each `auto` (never ask),
    /// `oracle` (always ask) or a threshold for the calibrated approver asking the oracle;
    /// reports SR / GA against the fraction of reviews a person was asked about.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "POINTS",
        conflicts_with_all = ["approval", "report"]
    )]
    pub(crate) sweep: Vec<String>,
    /// The phrasing bank (default: `bench/phrasings.toml` beside the stack file, as in
    /// `configs/`).
    #[arg(long)]
    pub(crate) phrasings: Option<PathBuf>,
    /// Write every trial's record and the aggregate as JSON here (`-`: to stdout, alone; the
    /// table then goes to stderr).
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
    /// Trials run in parallel, each in its own process.
    #[arg(long, default_value_t = 1)]
    pub(crate) jobs: usize,
    /// Score the tracker frame by frame against the simulator's labels (IoU, frames lost
    /// while the object showed, identity switches); each tracked frame costs one more render.
    #[arg(long)]
    pub(crate) score_tracker: bool,
    /// Write an HTML report into this (new or empty) directory: the table beside the
    /// paper's, SR / GA charts with intervals, failures by stage, every trial's overlays.
    #[arg(long, value_name = "DIR")]
    pub(crate) report: Option<PathBuf>,
    /// Set from the global `-q`: no progress bar.
    #[arg(skip)]
    pub(crate) quiet: bool,
    /// Run only this trial and print its record as one JSON line (what `--jobs` children do).
    #[arg(long, hide = true)]
    pub(crate) only: Option<usize>,
}

fn bench_config(args: &BenchArgs, registry: &Registry) -> anyhow::Result<StackConfig> {
    let mut cfg = crate::cli::load_config(&args.config, registry)?;
    match args.approval.as_deref() {
        Some(ace_core::approve::CALIBRATED) => cfg.set_slot(
            Slot::Approval,
            ace_core::approve::CALIBRATED,
            calibrated_keys(args)?,
        ),
        Some(kind) => cfg.set_slot(Slot::Approval, kind, toml::Table::new()),
        None => {}
    }
    // Thousands of masks per run are not worth a PNG each, unless a report shows them: then
    // each trial keeps a run directory under the report's trials/.
    cfg.engine.save_frames = false;
    if let Some(dir) = &args.report {
        cfg.engine.save_frames = true;
        let trials = std::path::absolute(dir.join("trials"))
            .with_context(|| format!("--report {}", dir.display()))?;
        let mut keys = toml::Table::new();
        keys.insert(
            "path".into(),
            toml::Value::String(trials.to_string_lossy().into_owned()),
        );
        cfg.set_slot(Slot::Memory, "run-dir", keys);
    }
    registry.validate(&cfg).context("bench stack")?;
    Ok(cfg)
}

/// `[approval]` keys of the calibrated approver the bench runs: the simulated human asked,
/// the fit and threshold from the command line.
fn calibrated_keys(args: &BenchArgs) -> anyhow::Result<toml::Table> {
    let mut keys = toml::Table::new();
    let mut ask = toml::Table::new();
    ask.insert("kind".into(), toml::Value::String("oracle".into()));
    keys.insert("ask".into(), toml::Value::Table(ask));
    if let Some(f) = &args.approval_fit {
        let f =
            std::path::absolute(f).with_context(|| format!("--approval-fit {}", f.display()))?;
        keys.insert(
            "fit".into(),
            toml::Value::String(f.to_string_lossy().into_owned()),
        );
    }
    if let Some(t) = args.approval_threshold {
        keys.insert("threshold".into(), toml::Value::Float(t));
    }
    Ok(keys)
}

/// The phrasing bank's path: the one given, else `bench/phrasings.toml` beside the stack file
/// (so `ace bench` finds it from any directory).
fn phrasings(args: &BenchArgs) -> PathBuf {
    args.phrasings.clone().unwrap_or_else(|| {
        args.config
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join("bench/phrasings.toml")
    })
}

/// What the bench cannot run: no trials, or an approver that waits for a person.
fn check_args(args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.trials > 0, "--trials must be at least 1");
    anyhow::ensure!(args.jobs > 0, "--jobs must be at least 1");
    anyhow::ensure!(
        args.approval.as_deref() == Some(ace_core::approve::CALIBRATED)
            || (args.approval_fit.is_none() && args.approval_threshold.is_none())
            || !args.sweep.is_empty(),
        "--approval-fit and --approval-threshold go with --approval calibrated or --sweep"
    );
    for p in &args.sweep {
        anyhow::ensure!(
            p == "auto"
                || p == "oracle"
                || p.parse::<f64>().is_ok_and(|t| (0.0..=1.0).contains(&t)),
            "--sweep {p}: give `auto`, `oracle` or a threshold in [0, 1]"
        );
    }
    if let Some(kind) = &args.approval {
        anyhow::ensure!(
            kind != "terminal" && kind != "web",
            "ace bench runs unattended: --approval {kind} would wait for a person at every mask; use auto (no human) or oracle (the simulated human)"
        );
    }
    Ok(())
}

pub(crate) async fn bench(args: BenchArgs, registry: Registry) -> anyhow::Result<ExitCode> {
    check_args(&args)?;
    if let (Some(dir), None) = (&args.report, args.only) {
        let used = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some());
        anyhow::ensure!(
            !used,
            "--report {}: the directory is not empty; give a new one (a report keeps its trials' run directories there)",
            dir.display()
        );
    }
    let phrasings = phrasings(&args);
    let bank = Bank::load(&phrasings)?;
    let cfg = bench_config(&args, &registry)?;
    // A signal interrupts the running trial (its arm stops) and is forwarded to every trial
    // process; the bench then exits with 128 + the signal.
    let engine = trial::HandleSlot::default();
    let children: Children = Arc::default();
    let caught = {
        let (engine, children) = (engine.clone(), children.clone());
        crate::signals::watch(move |num, name| {
            eprintln!("\ninterrupted by {name}: stopping the trials");
            if let Some(h) = engine.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
                h.interrupt(name);
            }
            for pid in children.lock().unwrap_or_else(|p| p.into_inner()).iter() {
                // SAFETY: kill(2) on the pid of a child this process spawned and still waits for.
                unsafe {
                    libc::kill(*pid as libc::pid_t, num);
                }
            }
        })
        .context("cannot install the signal handlers")?
    };
    let interrupted = || caught.exit_code().map(ExitCode::from);
    if let Some(i) = args.only {
        let ep = bank::draw(&bank, args.task, args.seed, i);
        let rec = trial::run_trial(
            &cfg,
            &registry,
            args.task,
            i,
            &ep,
            &engine,
            args.score_tracker,
        )
        .await;
        if let Some(code) = interrupted() {
            return Ok(code);
        }
        println!("{}", serde_json::to_string(&rec?)?);
        return Ok(ExitCode::SUCCESS);
    }
    if !args.sweep.is_empty() {
        return sweep::run(&args, &registry, &bank, &engine, &children, &caught).await;
    }
    let Some(records) =
        run_trials(&args, &cfg, &registry, &bank, &engine, &children, &caught).await?
    else {
        return Ok(interrupted().unwrap_or(ExitCode::FAILURE));
    };
    let noise = cfg
        .slot(Slot::Grounder)
        .keys
        .get("noise")
        .map(|v| v.to_string())
        .unwrap_or_else(|| "none".into());
    let approval = cfg.slot(Slot::Approval).kind.clone();
    let agg = report::aggregate(args.task, &records);
    let table = report::markdown(args.task, &approval, &noise, &agg, &records);
    // `--json -`: stdout is the JSON alone; the table goes to stderr.
    let json_to_stdout = args.json.as_deref() == Some(std::path::Path::new("-"));
    if json_to_stdout {
        eprintln!("{table}");
    } else {
        println!("{table}");
    }
    let json = serde_json::json!({
        "task": args.task,
        "trials": args.trials,
        "seed": args.seed,
        "config": args.config,
        "approval": approval,
        "noise": noise,
        "aggregate": agg,
        "records": records,
    });
    if let Some(dir) = &args.report {
        let setting = format!("approval {approval}, grounder noise {noise}");
        html::write(
            dir,
            args.task,
            &[html::Run {
                setting,
                aggregate: &agg,
                records: &records,
                trials: Some(std::path::Path::new("trials")),
            }],
        )?;
        std::fs::write(dir.join("bench.json"), serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", dir.join("bench.json").display()))?;
        let line = format!("report: {}", dir.join("index.html").display());
        if json_to_stdout {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    }
    if let Some(path) = &args.json {
        write_json(path, &json, "records")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `--json PATH`: the document to the file (saying where, as `what: PATH`), or with `-` to
/// stdout alone.
fn write_json(path: &std::path::Path, json: &serde_json::Value, what: &str) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(json)?;
    if path == std::path::Path::new("-") {
        println!("{text}");
    } else {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
        println!("{what}: {}", path.display());
    }
    Ok(())
}

/// Runs the trials of one bench (in this process, or `--jobs` child processes); `None` when
/// a signal interrupted them.
async fn run_trials(
    args: &BenchArgs,
    cfg: &StackConfig,
    registry: &Registry,
    bank: &Bank,
    engine: &trial::HandleSlot,
    children: &Children,
    caught: &crate::signals::Caught,
) -> anyhow::Result<Option<Vec<TrialRecord>>> {
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(args.trials as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {task} [{bar:30}] {pos}/{len} trials, {elapsed} elapsed, ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(format!("{:?}", args.task));
    let records: Vec<TrialRecord> = if args.jobs <= 1 {
        let mut out = Vec::new();
        for i in 0..args.trials {
            let ep = bank::draw(bank, args.task, args.seed, i);
            let rec =
                trial::run_trial(cfg, registry, args.task, i, &ep, engine, args.score_tracker)
                    .await;
            if caught.signal().is_some() {
                bar.finish_and_clear();
                return Ok(None);
            }
            out.push(rec.with_context(|| format!("trial {i}"))?);
            bar.inc(1);
        }
        out
    } else {
        let (a, b, c, ch) = (args.clone(), bar.clone(), caught.clone(), children.clone());
        let r = tokio::task::spawn_blocking(move || parallel(&a, &b, &ch, &c))
            .await
            .context("the trial runner failed")?;
        if caught.signal().is_some() {
            bar.finish_and_clear();
            return Ok(None);
        }
        r?
    };
    bar.finish_and_clear();
    Ok(Some(records))
}

/// `ace report`: one page comparing bench runs from their `--json` files (each run a row and a
/// bar beside the paper's), written into `out`.
pub(crate) fn report_from_files(
    out: &std::path::Path,
    files: &[PathBuf],
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        !files.is_empty(),
        "give at least one `ace bench --json` file"
    );
    #[derive(serde::Deserialize)]
    struct Saved {
        task: Task,
        approval: String,
        noise: String,
        config: PathBuf,
        records: Vec<TrialRecord>,
    }
    let mut saved = Vec::new();
    for f in files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let s: Saved = serde_json::from_str(&text)
            .with_context(|| format!("{} is not the JSON of `ace bench --json`", f.display()))?;
        saved.push((f, s));
    }
    let task = saved[0].1.task;
    if let Some((f, s)) = saved.iter().find(|(_, s)| s.task != task) {
        anyhow::bail!(
            "{} is a {:?} run and {} a {task:?} run: a page compares runs of one task",
            f.display(),
            s.task,
            saved[0].0.display()
        );
    }
    let aggregates: Vec<report::Aggregate> = saved
        .iter()
        .map(|(_, s)| report::aggregate(task, &s.records))
        .collect();
    // A run saved by `--report DIR` (DIR/bench.json beside DIR/trials) into that same DIR shows
    // its overlays.
    let same_dir = |f: &PathBuf| {
        f.parent()
            .and_then(|p| p.canonicalize().ok())
            .zip(out.canonicalize().ok())
            .is_some_and(|(a, b)| a == b)
    };
    let runs: Vec<html::Run> = saved
        .iter()
        .zip(&aggregates)
        .map(|((f, s), a)| html::Run {
            setting: format!(
                "{}, approval {}, grounder noise {}",
                s.config.display(),
                s.approval,
                s.noise
            ),
            aggregate: a,
            records: &s.records,
            trials: same_dir(f).then(|| std::path::Path::new("trials")),
        })
        .collect();
    html::write(out, task, &runs)?;
    println!("report: {}", out.join("index.html").display());
    Ok(ExitCode::SUCCESS)
}

/// The pids of the trial processes running now.
type Children = Arc<Mutex<Vec<u32>>>;

/// Runs trials in child processes of this same binary, `jobs` at a time; starts no new one
/// once a signal was caught.
fn parallel(
    args: &BenchArgs,
    bar: &indicatif::ProgressBar,
    children: &Children,
    caught: &crate::signals::Caught,
) -> anyhow::Result<Vec<TrialRecord>> {
    let exe =
        std::env::current_exe().context("cannot find the ace binary to run trials in parallel")?;
    let next = Arc::new(Mutex::new(0usize));
    let results = Arc::new(Mutex::new(Vec::new()));
    let errors = Arc::new(Mutex::new(Vec::new()));
    std::thread::scope(|scope| {
        for _ in 0..args.jobs {
            let (next, results, errors, exe, bar) = (
                next.clone(),
                results.clone(),
                errors.clone(),
                exe.clone(),
                bar.clone(),
            );
            scope.spawn(move || {
                loop {
                    let i = {
                        let mut n = next.lock().unwrap();
                        if *n >= args.trials || caught.signal().is_some() {
                            return;
                        }
                        *n += 1;
                        *n - 1
                    };
                    let mut cmd = std::process::Command::new(&exe);
                    cmd.arg("bench")
                        .arg("--config")
                        .arg(&args.config)
                        .arg("--task")
                        .arg(format!("{:?}", args.task).to_lowercase());
                    cmd.arg("--seed")
                        .arg(args.seed.to_string())
                        .arg("--phrasings")
                        .arg(phrasings(args))
                        .arg("--only")
                        .arg(i.to_string());
                    if let Some(a) = &args.approval {
                        cmd.arg("--approval").arg(a);
                    }
                    if let Some(f) = &args.approval_fit {
                        cmd.arg("--approval-fit").arg(f);
                    }
                    if let Some(t) = args.approval_threshold {
                        cmd.arg("--approval-threshold").arg(t.to_string());
                    }
                    if args.score_tracker {
                        cmd.arg("--score-tracker");
                    }
                    if let Some(dir) = &args.report {
                        cmd.arg("--report").arg(dir);
                    }
                    let out = cmd
                        .stdout(Stdio::piped())
                        .stderr(Stdio::piped())
                        .spawn()
                        .and_then(|child| {
                            let pid = child.id();
                            children.lock().unwrap().push(pid);
                            let out = child.wait_with_output();
                            children.lock().unwrap().retain(|p| *p != pid);
                            out
                        });
                    match out {
                        Ok(o) if o.status.success() => {
                            let line = o
                                .stdout
                                .lines()
                                .map_while(Result::ok)
                                .find(|l| l.starts_with('{'));
                            match line.map(|l| serde_json::from_str::<TrialRecord>(&l)) {
                                Some(Ok(r)) => results.lock().unwrap().push(r),
                                _ => errors
                                    .lock()
                                    .unwrap()
                                    .push(format!("trial {i}: no record in the child's output")),
                            }
                        }
                        Ok(o) => errors.lock().unwrap().push(format!(
                            "trial {i}: {}",
                            String::from_utf8_lossy(&o.stderr).trim()
                        )),
                        Err(e) => errors
                            .lock()
                            .unwrap()
                            .push(format!("trial {i}: cannot start {}: {e}", exe.display())),
                    }
                    bar.inc(1);
                }
            });
        }
    });
    let errors = errors.lock().unwrap();
    anyhow::ensure!(errors.is_empty(), "{}", errors.join("\n"));
    let mut r = results.lock().unwrap().clone();
    r.sort_by_key(|t| t.index);
    Ok(r)
}
