//! The arm's blocking core: connect, observe, a safety-clamped send, stop, and the watchdog.
//!
//! [`super::arm::So101Arm`] runs one of these on its own thread; the CLI tools (teleop) drive
//! one directly. Safety lives here, so every path to the motors gets it:
//!
//! 1. joint ranges: the calibrated range, the description's range and `limits_deg`, whichever
//!    is tightest;
//! 2. a step limit per command (`max_step_deg`, `max_gripper_step`) from the position read in
//!    the same cycle;
//! 3. the workspace box through forward kinematics: a move leaving it is shortened to its
//!    edge;
//! 4. servo status bits read every cycle: a fault holds the arm where it is, turns torque
//!    off and is a [`ErrorKind::HardwareFault`] naming the joint;
//! 5. the watchdog: no command for `watchdog_ms` → goals = present positions (the arm holds).
//!
//! Any error after connect trips the arm: goals held where possible, torque off, Lock cleared,
//! port closed. Later calls are [`ErrorKind::NotReady`] until `connect` succeeds again.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ace_core::{Error, ErrorKind, JointCommand, JointLimits, JointState, Result};

use super::bus::BusOptions;
use super::calibration::{Calibration, CalibrationSource, GRIPPER, MOTORS, Role};
use super::config::{OnMismatch, So101Config};
use super::driver::{Driver, MotorState, ServoIdentity, status_fault};
use super::normalize::{gripper_to_raw, radians_to_raw, raw_to_gripper, raw_to_radians};
use super::workspace::Workspace;

/// The joint ranges of the SO-101 description (radians), shoulder_pan … wrist_roll.
pub const DESCRIPTION_RANGES: [(f64, f64); 5] = [
    (-1.91986, 1.91986),
    (-1.74533, 1.74533),
    (-1.69, 1.69),
    (-1.65806, 1.65806),
    (-2.74385, 2.84121),
];

/// Encoder ticks per radian in LeRobot's degree mode (4095 ticks per 360°).
const TICKS_PER_RAD: f64 = 4095.0 / std::f64::consts::TAU;

/// The joint limits reported in `ArmInfo`: the description's ranges narrowed by `limits_deg`,
/// and the step limit. Known before connect; the calibrated range narrows them further at
/// connect (see [`Controller::limits`]).
pub fn info_limits(cfg: &So101Config) -> Vec<JointLimits> {
    MOTORS[..5]
        .iter()
        .zip(DESCRIPTION_RANGES)
        .map(|((name, _), (lo, hi))| {
            let (mut min, mut max) = (lo, hi);
            if let Some([a, b]) = cfg.limits_deg.get(*name) {
                min = min.max(a.to_radians());
                max = max.min(b.to_radians());
            }
            JointLimits {
                name: name.to_string(),
                min,
                max,
                max_step: Some(cfg.max_step_deg.to_radians()),
            }
        })
        .collect()
}

struct Connected {
    driver: Driver,
    calibration: Calibration,
    limits: Vec<JointLimits>,
    since: Instant,
    last_command: Instant,
    holding: bool,
}

/// The SO-101 follower's blocking control core.
pub struct Controller {
    cfg: So101Config,
    calibration: CalibrationSource,
    info_limits: Vec<JointLimits>,
    workspace: Workspace,
    connected: Option<Connected>,
    tripped: Option<String>,
    identities: Vec<ServoIdentity>,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("port", &self.cfg.port)
            .field("connected", &self.connected.is_some())
            .field("tripped", &self.tripped)
            .finish()
    }
}

impl Controller {
    /// A controller for a validated config. `calibration` is where the calibration comes
    /// from, already resolved against the config file's directory. No I/O.
    pub fn new(cfg: So101Config, calibration: CalibrationSource) -> Result<Self> {
        cfg.validate()?;
        Ok(Controller {
            info_limits: info_limits(&cfg),
            workspace: cfg.workspace,
            cfg,
            calibration,
            connected: None,
            tripped: None,
            identities: Vec::new(),
        })
    }

    /// The config.
    pub fn config(&self) -> &So101Config {
        &self.cfg
    }

    /// The limits in force: after connect, narrowed by the calibrated ranges.
    pub fn limits(&self) -> &[JointLimits] {
        self.connected
            .as_ref()
            .map_or(&self.info_limits, |c| &c.limits)
    }

    /// Whether the arm is connected (and not tripped).
    pub fn is_connected(&self) -> bool {
        self.connected.is_some()
    }

    /// The servos found by the last handshake.
    pub fn identities(&self) -> &[ServoIdentity] {
        &self.identities
    }

    /// The calibration file this controller uses (located on demand).
    pub fn calibration_path(&self) -> Result<PathBuf> {
        self.calibration
            .locate(Role::Follower, &|k| std::env::var(k).ok())
    }

    /// Opens the port, checks the servos and the calibration, configures and enables torque.
    /// Idempotent. On failure torque is off and the port closed.
    pub fn connect(&mut self) -> Result<()> {
        if self.connected.is_some() {
            return Ok(());
        }
        let path = self.calibration_path()?;
        let calibration = Calibration::load(&path)?;
        let limits = calibrated_limits(&self.info_limits, &calibration)?;
        let options = BusOptions {
            timeout: self.cfg.timeout(),
            retries: self.cfg.retries,
        };
        let mut driver = Driver::open(&self.cfg.port, self.cfg.baudrate, options)?;
        match self.bring_up(&mut driver, &calibration, &path) {
            Ok(()) => {
                let now = Instant::now();
                self.connected = Some(Connected {
                    limits,
                    driver,
                    calibration,
                    since: now,
                    last_command: now,
                    holding: false,
                });
                self.tripped = None;
                Ok(())
            }
            Err(e) => {
                let _ = driver.disable_torque();
                Err(e)
            }
        }
    }

    fn bring_up(
        &mut self,
        d: &mut Driver,
        cal: &Calibration,
        path: &std::path::Path,
    ) -> Result<()> {
        self.identities = d.handshake()?;
        d.disable_torque()?;
        let mismatches = d.verify_calibration(cal)?;
        if !mismatches.is_empty() {
            match self.cfg.on_mismatch {
                OnMismatch::Fail => {
                    return Err(Error::config(format!(
                        "the motors' EPROM differs from {}: {}; recalibrate, or set `on_mismatch = \"write\"` to write the file to the motors",
                        path.display(),
                        mismatches
                            .iter()
                            .map(|m| m.to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                    .with_operation("Arm::connect")
                    .with_context("joint", mismatches[0].joint));
                }
                OnMismatch::Write => {
                    tracing::warn!(file = %path.display(), n = mismatches.len(), "writing calibration file to the motors");
                    d.write_calibration(cal)?;
                }
            }
        }
        let (pid, g) = (self.cfg.pid, self.cfg.gripper);
        d.configure(
            (pid.p, pid.i, pid.d),
            (g.max_torque, g.protection_current, g.overload_torque),
        )?;
        let state = d.read_state()?;
        if let Some(e) = status_fault(&state, "Arm::connect") {
            return Err(e);
        }
        d.enable_torque_holding()
    }

    fn ready(&mut self, op: &'static str) -> Result<&mut Connected> {
        let tripped = self.tripped.clone();
        self.connected.as_mut().ok_or_else(|| {
            let why = match tripped {
                Some(t) => format!("the arm was stopped after an error ({t}); connect again"),
                None => "not connected; call connect first".to_string(),
            };
            Error::new(ErrorKind::NotReady, why).with_operation(op)
        })
    }

    /// Turns torque off and closes the port after an error; returns the error.
    fn trip(&mut self, err: Error, state: Option<&[MotorState; 6]>) -> Error {
        if let Some(mut c) = self.connected.take() {
            if let Some(s) = state {
                // Back off first: stop pushing toward the last goal.
                let _ = c.driver.hold(s);
            }
            if let Err(e) = c.driver.disable_torque() {
                tracing::error!(error = %e, "torque off after an error failed");
            }
        }
        self.tripped = Some(err.to_string());
        err
    }

    /// Reads the state block; a status fault trips the arm.
    fn read_checked(&mut self, op: &'static str) -> Result<[MotorState; 6]> {
        let c = self.ready(op)?;
        match c.driver.read_state() {
            Ok(state) => match status_fault(&state, op) {
                None => Ok(state),
                Some(e) => Err(self.trip(e, Some(&state))),
            },
            Err(e) => Err(self.trip(e, None)),
        }
    }

    fn joint_state(c: &Connected, state: &[MotorState; 6]) -> JointState {
        let cal = &c.calibration.motors;
        JointState {
            positions: (0..5)
                .map(|i| raw_to_radians(state[i].position, &cal[i]))
                .collect(),
            gripper: Some(raw_to_gripper(state[GRIPPER].position, &cal[GRIPPER])),
            velocities: Some(
                (0..5)
                    .map(|i| f64::from(state[i].velocity) / TICKS_PER_RAD)
                    .collect(),
            ),
            timestamp: c.since.elapsed(),
        }
    }

    /// The raw state of every servo (status bits checked).
    pub fn read_motors(&mut self) -> Result<[MotorState; 6]> {
        self.read_checked("so101::read_motors")
    }

    /// The current joint state.
    pub fn observe(&mut self) -> Result<JointState> {
        let state = self.read_checked("Arm::observe")?;
        let c = self.ready("Arm::observe")?;
        Ok(Self::joint_state(c, &state))
    }

    /// Clamps `cmd` (range, step, workspace) against the position read now, sends it, and
    /// returns what was sent, in radians. The servo receives it rounded to a tick (0.088°).
    pub fn send(&mut self, cmd: &JointCommand) -> Result<JointCommand> {
        let op = "Arm::send";
        self.ready(op)?;
        if cmd.positions.len() != 5 {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                format!(
                    "command has {} joint positions, the SO-101 has 5; nothing was sent",
                    cmd.positions.len()
                ),
            )
            .with_operation(op));
        }
        if let Some(i) = cmd.positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                "command holds a non-finite position; nothing was sent",
            )
            .with_operation(op)
            .with_context("joint", MOTORS[i].0));
        }
        if cmd.gripper.is_some_and(|g| !g.is_finite()) {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                "non-finite gripper target; nothing was sent",
            )
            .with_operation(op)
            .with_context("joint", "gripper"));
        }
        let state = self.read_checked(op)?;
        let ws = self.workspace;
        let step = self.cfg.max_gripper_step;
        let c = self.ready(op)?;
        let now = Self::joint_state(c, &state);
        let current: [f64; 5] = std::array::from_fn(|i| now.positions[i]);
        // A reading that is not a number (a calibration with a zero range, a garbled reply)
        // leaves the step limit meaningless: refuse to move rather than jump.
        if let Some(i) = (0..5)
            .find(|&i| !current[i].is_finite())
            .or_else(|| now.gripper.is_some_and(|g| !g.is_finite()).then_some(5))
        {
            return Err(Error::new(
                ErrorKind::HardwareFault,
                format!("joint {i} reads a non-finite position; nothing was sent"),
            )
            .with_operation(op));
        }
        let clamped: [f64; 5] =
            std::array::from_fn(|i| c.limits[i].clamp(current[i], cmd.positions[i]));
        let target = ws.limit(&current, &clamped);
        let gripper = cmd.gripper.map(|g| {
            let cur = now.gripper.unwrap_or(g);
            let step = if step.is_finite() { step.abs() } else { 0.0 };
            g.clamp(0.0, 1.0)
                .clamp(cur - step, cur + step)
                .clamp(0.0, 1.0)
        });
        let cal = c.calibration.motors;
        let mut goals: Vec<(u8, i32)> = (0..5)
            .map(|i| (cal[i].id, radians_to_raw(target[i], &cal[i])))
            .collect();
        if let Some(g) = gripper {
            goals.push((cal[GRIPPER].id, gripper_to_raw(g, &cal[GRIPPER])));
        }
        if let Err(e) = c.driver.write_goals(&goals) {
            return Err(self.trip(e, Some(&state)));
        }
        c.last_command = Instant::now();
        c.holding = false;
        Ok(JointCommand {
            positions: target.to_vec(),
            gripper,
        })
    }

    /// Torque off, Lock cleared, port closed. Idempotent; Ok when never connected or tripped.
    pub fn stop(&mut self) -> Result<()> {
        self.tripped = None;
        match self.connected.take() {
            None => Ok(()),
            Some(mut c) => c
                .driver
                .disable_torque()
                .map_err(|e| e.with_operation("Arm::stop")),
        }
    }

    /// Called when no request arrived for a while: after `watchdog_ms` without a command,
    /// hold the arm where it is (once per silence). Status bits are checked on every call, so
    /// a fault while idle trips the arm and is returned by the next call.
    pub fn idle(&mut self) {
        let Some(c) = self.connected.as_ref() else {
            return;
        };
        let due = self.cfg.watchdog_ms > 0
            && !c.holding
            && c.last_command.elapsed() >= Duration::from_millis(self.cfg.watchdog_ms);
        let Ok(state) = self.read_checked("so101::watchdog") else {
            return;
        };
        if due && let Some(c) = self.connected.as_mut() {
            match c.driver.hold(&state) {
                Ok(()) => {
                    c.holding = true;
                    tracing::info!(
                        "so101 watchdog: no command for {} ms, holding",
                        self.cfg.watchdog_ms
                    );
                }
                Err(e) => {
                    let _ = self.trip(e, None);
                }
            }
        }
    }

    /// Whether the watchdog is holding the arm (no command since it fired).
    pub fn is_holding(&self) -> bool {
        self.connected.as_ref().is_some_and(|c| c.holding)
    }

    /// Why the arm was last stopped after an error, if it was.
    pub fn tripped(&self) -> Option<&str> {
        self.tripped.as_deref()
    }
}

impl Drop for Controller {
    /// Torque off even when the owner panics or forgets `stop`.
    fn drop(&mut self) {
        if let Some(mut c) = self.connected.take() {
            let _ = c.driver.disable_torque();
        }
    }
}

/// The info limits narrowed to the calibrated range of each joint. An empty intersection
/// means the calibration cannot be this arm's: a config error.
fn calibrated_limits(info: &[JointLimits], cal: &Calibration) -> Result<Vec<JointLimits>> {
    info.iter()
        .zip(&cal.motors)
        .map(|(l, m)| {
            let lo = raw_to_radians(m.range_min, m);
            let hi = raw_to_radians(m.range_max, m);
            let (min, max) = (l.min.max(lo), l.max.min(hi));
            if min >= max {
                return Err(Error::config(format!(
                    "{}: calibrated range {:.1}..{:.1}° does not overlap the allowed {:.1}..{:.1}°",
                    l.name,
                    lo.to_degrees(),
                    hi.to_degrees(),
                    l.min.to_degrees(),
                    l.max.to_degrees()
                ))
                .with_context("joint", &l.name));
            }
            Ok(JointLimits {
                min,
                max,
                ..l.clone()
            })
        })
        .collect()
}
