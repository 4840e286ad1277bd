//! Argument parsing and dispatch.

use std::path::PathBuf;
use std::process::ExitCode;

use ace_core::{Registry, Slot, StackConfig};
use anyhow::Context;
use clap::{Args, Parser, Subcommand};

/// ACE: agentic, closed-loop tabletop manipulation.
#[derive(Debug, Parser)]
#[command(name = "ace", version, about)]
pub struct Cli {
    /// More log output on stderr (-v, -vv); `ACE_LOG` (or else `RUST_LOG`) overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Print only results: no per-transition lines, no progress bar, warnings and errors only.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an instruction end to end on the configured stack.
    Run(RunArgs),
    /// The real SO-101 on its serial bus: scan, status, calibrate, teleop.
    #[cfg(feature = "so101")]
    #[command(subcommand)]
    Arm(crate::arm::ArmCommand),
    /// The real SO-101 (this build lacks it: says how to get it).
    #[cfg(not(feature = "so101"))]
    #[command(hide = true)]
    Arm {
        /// Whatever followed `ace arm`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        rest: Vec<String>,
    },
    /// The stack's camera: list devices, show a frame, record, print a board, calibrate.
    #[command(subcommand)]
    Camera(crate::camera::CameraCommand),
    /// Serve the stack's grounder and tracker to other machines (the remote perception
    /// protocol).
    #[cfg(feature = "remote")]
    #[command(subcommand)]
    Perception(crate::perception::PerceptionCommand),
    /// Record demonstrations as a LeRobot dataset: generic pick-and-place primitives in
    /// simulation (the stack's policy as the expert), or a leader arm teleoperating the follower.
    #[cfg(feature = "record")]
    Record(crate::record::RecordArgs),
    /// Run the paper's evaluation protocol in simulation.
    Bench(crate::bench::BenchArgs),
    /// Calibrated auto-approval: fit it on past runs' journals.
    #[command(subcommand)]
    Approval(crate::approval::ApprovalCommand),
    /// Compare bench runs on one HTML page: each run's `--json` file a row and a bar beside
    /// the paper's, with failures by stage and every trial.
    Report {
        /// Directory for index.html and its charts.
        #[arg(short, long)]
        out: PathBuf,
        /// `ace bench --json` files (one task).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Score the configured grounder against the simulator's segmentation on seeded random
    /// scenes (mask IoU, identity accuracy, calibration).
    #[cfg(feature = "sim")]
    Eval(crate::eval::EvalArgs),
    /// LeRobot Diffusion Policy checkpoints: info, bench.
    #[cfg(feature = "candle")]
    #[command(subcommand)]
    Policy(crate::policy::PolicyCommand),
    /// Open the verification console on a finished or killed run: its timeline, masks,
    /// overlays, outcomes, decisions and dialogue (Ctrl-C ends it).
    Ui {
        /// The task's run directory (holding journal.jsonl), e.g. runs/run-…
        run_dir: PathBuf,
        #[command(flatten)]
        serve: ServeArgs,
    },
    /// Check every part of a stack without moving anything (the arm's port, servos and
    /// calibration; the camera, a frame and its calibration; models; servers) and say what to
    /// fix. Exit 1 when a check fails.
    Doctor {
        /// The stack file.
        #[arg(short, long)]
        config: PathBuf,
        /// One JSON document on stdout instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Validate a stack file without running it.
    Check {
        /// The stack file.
        config: PathBuf,
    },
    /// List the backend kinds this build knows, per slot.
    Kinds,
    /// Dynamic plugins (`[plugins] libraries = [...]`).
    #[command(subcommand)]
    Plugins(PluginsCommand),
    /// Capture one frame from the configured camera and write it as PNG files (RGB, depth and
    /// a coloured segmentation where the camera has them), so a person can look.
    Render {
        /// The stack file.
        #[arg(short, long)]
        config: PathBuf,
        /// Directory for rgb.png, depth.png and segmentation.png.
        #[arg(short, long, default_value = "render")]
        out: PathBuf,
        /// Seed (the simulator's layout).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// `ace plugins …`.
#[derive(Debug, Subcommand)]
enum PluginsCommand {
    /// Show what each library of a stack's `[plugins]` provides (kinds per slot), or why it
    /// was refused.
    List {
        /// The stack file.
        #[arg(short, long)]
        config: PathBuf,
    },
}

impl Command {
    /// The stack file of a command that builds a stack: its `[plugins]` load first.
    fn stack_file(&self) -> Option<&PathBuf> {
        match self {
            Command::Run(args) => Some(&args.config),
            Command::Bench(args) => Some(&args.config),
            #[cfg(feature = "sim")]
            Command::Eval(args) => Some(&args.config),
            #[cfg(feature = "record")]
            Command::Record(args) => Some(&args.config),
            Command::Check { config }
            | Command::Render { config, .. }
            | Command::Doctor { config, .. } => Some(config),
            Command::Kinds
            | Command::Plugins(_)
            | Command::Ui { .. }
            | Command::Report { .. }
            | Command::Approval(_) => None,
            #[cfg(feature = "so101")]
            Command::Arm(_) => None,
            #[cfg(not(feature = "so101"))]
            Command::Arm { .. } => None,
            #[cfg(feature = "candle")]
            Command::Policy(_) => None,
            Command::Camera(_) => None,
            #[cfg(feature = "remote")]
            Command::Perception(_) => None,
        }
    }
}

/// `ace run` arguments.
#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// The stack file.
    #[arg(short, long)]
    pub(crate) config: PathBuf,
    /// The instruction, e.g. "make an equation that equals 7".
    #[arg(required_unless_present = "resume")]
    pub(crate) instruction: Option<String>,
    /// Seed for the simulator and noisy backends (default 0; a resumed task keeps its own).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Override `[approval] kind` (auto, terminal, oracle, …).
    #[arg(long)]
    pub(crate) approval: Option<String>,
    /// Name of a new task (its run directory; an existing one is refused: use --resume);
    /// default: the time, the process id and the seed.
    #[arg(long)]
    pub(crate) task: Option<String>,
    /// Resume the named task from its journal: the scene is observed afresh and every done
    /// step re-verified before the rest of the workflow runs.
    #[arg(long, conflicts_with = "instruction")]
    pub(crate) resume: Option<String>,
    /// Write the run summary as JSON to this file (`-` for stdout).
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
    /// Serve the verification console (a web page: the mask over the camera view, approve,
    /// correct, reject, talk to the planner, pause and stop) and review there
    /// (`[approval] kind = "web"` unless `--approval` says otherwise).
    #[arg(long)]
    pub(crate) ui: bool,
    #[command(flatten)]
    pub(crate) serve: ServeArgs,
    /// Set from the global `-q`.
    #[arg(skip)]
    pub(crate) quiet: bool,
}

/// Where the console is served (`ace run --ui`, `ace ui`).
#[derive(Debug, Args)]
pub(crate) struct ServeArgs {
    /// The console's address (default `127.0.0.1`, or `[approval] bind`); anything but loopback
    /// also needs `--ui-allow-remote`.
    #[arg(long, value_name = "IP")]
    pub(crate) ui_bind: Option<std::net::IpAddr>,
    /// The console's port (default any free one, or `[approval] port`).
    #[arg(long, value_name = "PORT")]
    pub(crate) ui_port: Option<u16>,
    /// Allow a console address other machines can reach: whoever learns the printed URL can
    /// approve masks and move the arm, and plain HTTP carries it readably (docs/console.md).
    #[arg(long)]
    pub(crate) ui_allow_remote: bool,
}

/// Parses a stack file and applies the registry's validation.
pub(crate) fn load_config(path: &PathBuf, registry: &Registry) -> anyhow::Result<StackConfig> {
    let cfg = StackConfig::from_file(path)?;
    if let Some(why) = crate::features::lacking(&cfg, registry) {
        anyhow::bail!("{}: {why}", path.display());
    }
    registry
        .validate(&cfg)
        .with_context(|| format!("{} is not a valid stack", path.display()))?;
    Ok(cfg)
}

pub(crate) async fn dispatch(cli: Cli, mut registry: Registry) -> anyhow::Result<ExitCode> {
    let quiet = cli.quiet;
    // Plugin kinds must exist before the stack is validated.
    if let Some(path) = cli.command.stack_file() {
        match StackConfig::from_file(path) {
            Ok(cfg) => {
                crate::plugins::load(&cfg, &mut registry)?;
            }
            // The doctor reports a broken file as its first failed check.
            Err(_) if matches!(cli.command, Command::Doctor { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    match cli.command {
        Command::Plugins(PluginsCommand::List { config }) => {
            let cfg = StackConfig::from_file(&config)?;
            Ok(if crate::plugins::list(&cfg) {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Check { config } => {
            let cfg = load_config(&config, &registry)?;
            // Everything `ace run` checks before it moves anything: the factories too (keys
            // from the environment, model files); building connects nothing.
            registry
                .build(&cfg, &ace_core::BuildContext::new(cfg.base_dir.clone(), 0))
                .with_context(|| format!("{} does not build", config.display()))?;
            println!("{}: ok", config.display());
            for slot in Slot::ALL {
                println!("  [{slot}] kind = \"{}\"", cfg.slot(slot).kind);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Kinds => {
            for slot in Slot::ALL {
                println!("[{slot}] {}", registry.kinds(slot).join(", "));
            }
            let missing = crate::features::missing(&registry);
            if !missing.is_empty() {
                println!("\nnot in this build (cargo feature of ace-cli):");
                for (slot, kind, feature) in missing {
                    println!(
                        "  [{slot}] {kind}: `{feature}` ({})",
                        crate::features::build_command(feature)
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(mut args) => {
            args.quiet = quiet;
            crate::run::run(args, registry).await
        }
        Command::Ui { run_dir, serve } => crate::console::look_back(&run_dir, &serve).await,
        Command::Report { out, runs } => crate::bench::report_from_files(&out, &runs),
        Command::Approval(cmd) => crate::approval::approval(cmd).await,
        Command::Bench(mut args) => {
            args.quiet = quiet;
            crate::bench::bench(args, registry).await
        }
        #[cfg(feature = "sim")]
        Command::Eval(args) => crate::eval::eval(args, registry).await,
        #[cfg(feature = "record")]
        Command::Record(args) => crate::record::record(args, registry).await,
        #[cfg(feature = "so101")]
        Command::Arm(cmd) => crate::arm::arm(cmd, registry).await,
        #[cfg(not(feature = "so101"))]
        Command::Arm { .. } => Err(anyhow::anyhow!(
            "`ace arm` drives a real SO-101 over its serial bus, which needs the cargo feature `so101`; this ace was built without it. Build it with: {}",
            crate::features::build_command("so101")
        )),
        #[cfg(feature = "candle")]
        Command::Policy(cmd) => crate::policy::policy(cmd),
        Command::Camera(cmd) => crate::camera::camera(cmd, registry).await,
        Command::Doctor { config, json } => crate::doctor::doctor(&config, json, &registry).await,
        #[cfg(feature = "remote")]
        Command::Perception(cmd) => crate::perception::perception(cmd, registry).await,
        Command::Render { config, out, seed } => {
            let cfg = load_config(&config, &registry)?;
            crate::render::render(&cfg, &registry, &out, seed).await?;
            Ok(ExitCode::SUCCESS)
        }
    }
}
