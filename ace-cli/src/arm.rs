//! `ace arm …`: the real SO-101 on its serial bus (scan, status, calibrate, teleop).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ace_backends::so101::So101Config;
use ace_backends::so101::calibration::Role;
use ace_backends::so101::tools::{self, LeaderConfig, ScriptedCalibration, TeleopOptions};
use ace_core::{Registry, Slot, StackConfig};
use anyhow::Context;
use clap::Subcommand;

/// `ace arm` subcommands.
#[derive(Debug, Subcommand)]
pub(crate) enum ArmCommand {
    /// Ping ids 1–253 on a port: model numbers and firmware.
    Scan {
        /// Serial port, e.g. /dev/ttyACM0.
        #[arg(long)]
        port: String,
        /// Baud rate.
        #[arg(long, default_value_t = 1_000_000)]
        baudrate: u32,
    },
    /// Positions, load, temperature and voltage of the arm of a stack file.
    Status {
        /// A stack file with `[arm] kind = "so101"`.
        #[arg(short, long)]
        config: PathBuf,
    },
    /// LeRobot's calibration: centre → homing offsets → sweep ranges → write file and EPROM.
    Calibrate {
        /// Serial port.
        #[arg(long)]
        port: String,
        /// Calibration file path, or an id for LeRobot's folders.
        #[arg(long)]
        calibration: String,
        /// Calibrate a leader (teleoperation) arm instead of a follower.
        #[arg(long)]
        leader: bool,
        /// Non-interactive: the arm is already centred; record ranges for this many seconds.
        #[arg(long, value_parser = positive_seconds)]
        sweep_seconds: Option<f64>,
        /// Baud rate.
        #[arg(long, default_value_t = 1_000_000)]
        baudrate: u32,
    },
    /// Mirror a leader arm (torque off, read only) on the follower of a stack file.
    Teleop {
        /// A stack file with `[arm] kind = "so101"` (the follower).
        #[arg(short, long)]
        config: PathBuf,
        /// The leader's serial port.
        #[arg(long)]
        leader_port: String,
        /// The leader's calibration file or id.
        #[arg(long)]
        leader_calibration: String,
        /// Control rate, Hz.
        #[arg(long, default_value_t = 60.0, value_parser = positive_rate)]
        fps: f64,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long, value_parser = positive_seconds)]
        seconds: Option<f64>,
    },
}

fn follower(config: &PathBuf, registry: &Registry) -> anyhow::Result<So101Config> {
    let cfg: StackConfig = crate::cli::load_config(config, registry)?;
    let arm = cfg.slot(Slot::Arm);
    anyhow::ensure!(
        arm.kind == "so101",
        "{}: [arm] kind is \"{}\", not \"so101\"",
        config.display(),
        arm.kind
    );
    Ok(arm.decode::<So101Config>()?)
}

/// Interactive calibration: Enter when centred, Enter again when every joint was swept.
struct TerminalCalibration;

impl tools::CalibrationUi for TerminalCalibration {
    fn centred(&mut self) -> ace_core::Result<()> {
        println!("Move the arm to the middle of its range of motion, then press Enter.");
        let mut s = String::new();
        std::io::stdin()
            .read_line(&mut s)
            .map_err(|e| ace_core::Error::backend("stdin").with_source(e))?;
        println!(
            "Now move every joint except wrist_roll through its whole range; press Enter when done."
        );
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        std::thread::spawn(move || {
            let mut l = String::new();
            let _ = std::io::stdin().read_line(&mut l);
            s2.store(true, Ordering::SeqCst);
        });
        DONE.with(|d| *d.borrow_mut() = Some(stop));
        Ok(())
    }

    fn sweep(&mut self, p: &tools::SweepProgress) -> ace_core::Result<bool> {
        let done = DONE.with(|d| {
            d.borrow()
                .as_ref()
                .is_some_and(|s| s.load(Ordering::SeqCst))
        });
        if !done {
            print!("\r  min {:?}  max {:?}   ", p.min, p.max);
        }
        Ok(done)
    }
}

thread_local! {
    static DONE: std::cell::RefCell<Option<Arc<AtomicBool>>> = const { std::cell::RefCell::new(None) };
}

/// Runs an `ace arm` command; the bus work is blocking, so it runs off the async executor.
pub(crate) async fn arm(cmd: ArmCommand, registry: Registry) -> anyhow::Result<ExitCode> {
    let out = match cmd {
        ArmCommand::Scan { port, baudrate } => {
            tokio::task::spawn_blocking(move || {
                tools::scan(&port, baudrate, 1..=253).map(|r| r.to_string())
            })
            .await?
        }
        ArmCommand::Status { config } => {
            let cfg = follower(&config, &registry)?;
            tokio::task::spawn_blocking(move || tools::status(&cfg).map(|r| r.to_string())).await?
        }
        ArmCommand::Calibrate {
            port,
            calibration,
            leader,
            sweep_seconds,
            baudrate,
        } => {
            let role = if leader { Role::Leader } else { Role::Follower };
            tokio::task::spawn_blocking(move || {
                match sweep_seconds {
                    Some(s) => tools::calibrate(
                        &port,
                        baudrate,
                        &calibration,
                        role,
                        &mut ScriptedCalibration {
                            sweep_for: Duration::from_secs_f64(s),
                        },
                    ),
                    None => tools::calibrate(
                        &port,
                        baudrate,
                        &calibration,
                        role,
                        &mut TerminalCalibration,
                    ),
                }
                .map(|r| r.to_string())
            })
            .await?
        }
        ArmCommand::Teleop {
            config,
            leader_port,
            leader_calibration,
            fps,
            seconds,
        } => {
            let cfg = follower(&config, &registry)?;
            let leader = LeaderConfig::new(leader_port, leader_calibration);
            let options = TeleopOptions {
                fps,
                duration: seconds.map(Duration::from_secs_f64),
                ..TeleopOptions::default()
            };
            let stop = options.stop.clone();
            tokio::spawn(async move {
                if tokio::signal::ctrl_c().await.is_ok() {
                    stop.store(true, Ordering::SeqCst);
                }
            });
            tokio::task::spawn_blocking(move || {
                tools::teleop(&leader, &cfg, &options).map(|r| r.to_string())
            })
            .await?
        }
    };
    println!("{}", out.context("ace arm")?);
    Ok(ExitCode::SUCCESS)
}

/// A finite number of seconds above zero and at most a day.
fn positive_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 && v <= 86_400.0 {
        Ok(v)
    } else {
        Err(format!("expected seconds in (0, 86400], found {s}"))
    }
}

/// A finite rate in (0, 1000] per second.
fn positive_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 && v <= 1000.0 {
        Ok(v)
    } else {
        Err(format!(
            "expected a rate in (0, 1000] per second, found {s}"
        ))
    }
}
