//! `[arm] kind = "so101"`: the typed config.
//!
//! ```toml
//! [arm]
//! kind = "so101"
//! port = "/dev/ttyACM0"          # required: the bus adapter
//! calibration = "my_follower"    # required: a LeRobot id (searched like LeRobot) or a .json path
//! # Everything below is optional; the values shown are the defaults.
//! baudrate = 1000000
//! max_step_deg = 5.0             # largest change per command per arm joint (max_relative_target)
//! max_gripper_step = 0.25        # largest change per command of the gripper opening (0..1)
//! watchdog_ms = 500              # hold the arm when no command came for this long (0 = off)
//! control_period_ms = 33         # ArmInfo::control_period (30 Hz, LeRobot's recording rate)
//! timeout_ms = 30                # per bus attempt
//! retries = 2                    # further attempts after a timeout or a corrupt reply
//! on_mismatch = "fail"           # motor EPROM differs from the file: "fail" or "write" the file
//! limits_deg = { wrist_roll = [-150.0, 150.0] }   # tighter joint ranges, degrees
//! workspace = { enabled = true, min_z_m = 0.0, max_radius_m = 0.45 }
//! pid = { p = 16, i = 0, d = 32 }
//! gripper = { max_torque = 500, protection_current = 250, overload_torque = 25 }
//! ```

use std::collections::BTreeMap;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use ace_core::{Error, Result};

use super::calibration::MOTORS;
use super::workspace::Workspace;

/// What to do when the motors' EPROM disagrees with the calibration file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnMismatch {
    /// Refuse to connect, naming every differing value (the default: the file may belong to
    /// another arm, and writing it would lose this arm's calibration).
    #[default]
    Fail,
    /// Write the file's values to the motors (LeRobot's answer to its prompt).
    Write,
}

/// Position-loop gains written in `configure` (LeRobot's `position_p/i/d_coefficient`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pid {
    /// P coefficient (LeRobot: 16; the factory's 32 makes the arm shake).
    #[serde(default = "p16")]
    pub p: u8,
    /// I coefficient (LeRobot: 0).
    #[serde(default)]
    pub i: u8,
    /// D coefficient (LeRobot: 32).
    #[serde(default = "d32")]
    pub d: u8,
}

fn p16() -> u8 {
    16
}
fn d32() -> u8 {
    32
}

impl Default for Pid {
    fn default() -> Self {
        Pid { p: 16, i: 0, d: 32 }
    }
}

/// Gripper protection written in `configure`, so a grasp cannot burn the gripper servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperProtection {
    /// `Max_Torque_Limit` (LeRobot: 500 = 50 %).
    #[serde(default = "t500")]
    pub max_torque: u16,
    /// `Protection_Current` (LeRobot: 250).
    #[serde(default = "c250")]
    pub protection_current: u16,
    /// `Overload_Torque` (LeRobot: 25 %).
    #[serde(default = "o25")]
    pub overload_torque: u8,
}

fn t500() -> u16 {
    500
}
fn c250() -> u16 {
    250
}
fn o25() -> u8 {
    25
}

impl Default for GripperProtection {
    fn default() -> Self {
        GripperProtection {
            max_torque: 500,
            protection_current: 250,
            overload_torque: 25,
        }
    }
}

/// `[arm] kind = "so101"`. See the module docs for every key and its default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct So101Config {
    /// Serial port of the bus adapter, e.g. `/dev/ttyACM0`.
    pub port: String,
    /// A LeRobot calibration id (searched in LeRobot's folders) or a path to a `.json` file;
    /// a relative path is relative to the config file.
    pub calibration: String,
    /// Bus speed; the STS3215 factory rate is 1 000 000.
    #[serde(default = "default_baudrate")]
    pub baudrate: u32,
    /// Largest change of an arm joint per command, degrees (LeRobot's `max_relative_target`,
    /// on by default here). Must be positive.
    #[serde(default = "default_max_step")]
    pub max_step_deg: f64,
    /// Largest change of the gripper opening per command, in 0..1 units.
    #[serde(default = "default_gripper_step")]
    pub max_gripper_step: f64,
    /// When no command arrived for this long, hold the arm where it is; 0 turns it off.
    #[serde(default = "default_watchdog")]
    pub watchdog_ms: u64,
    /// The control period reported in `ArmInfo`.
    #[serde(default = "default_period")]
    pub control_period_ms: u64,
    /// Deadline of one bus attempt.
    #[serde(default = "default_timeout")]
    pub timeout_ms: u64,
    /// Further attempts after a timeout or a corrupt reply.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// What to do when the motors' EPROM disagrees with the calibration file.
    #[serde(default)]
    pub on_mismatch: OnMismatch,
    /// Tighter joint ranges than the calibration's, `[min, max]` degrees per joint name.
    #[serde(default)]
    pub limits_deg: BTreeMap<String, [f64; 2]>,
    /// The box the tool must stay in (checked through forward kinematics).
    #[serde(default)]
    pub workspace: Workspace,
    /// Position-loop gains.
    #[serde(default)]
    pub pid: Pid,
    /// Gripper torque and current limits.
    #[serde(default)]
    pub gripper: GripperProtection,
}

fn default_baudrate() -> u32 {
    1_000_000
}
fn default_max_step() -> f64 {
    5.0
}
fn default_gripper_step() -> f64 {
    0.25
}
fn default_watchdog() -> u64 {
    500
}
fn default_period() -> u64 {
    33
}
fn default_timeout() -> u64 {
    30
}
fn default_retries() -> u32 {
    2
}

impl So101Config {
    /// A config with every default: the given port and calibration.
    pub fn new(port: impl Into<String>, calibration: impl Into<String>) -> Self {
        So101Config {
            port: port.into(),
            calibration: calibration.into(),
            baudrate: default_baudrate(),
            max_step_deg: default_max_step(),
            max_gripper_step: default_gripper_step(),
            watchdog_ms: default_watchdog(),
            control_period_ms: default_period(),
            timeout_ms: default_timeout(),
            retries: default_retries(),
            on_mismatch: OnMismatch::Fail,
            limits_deg: BTreeMap::new(),
            workspace: Workspace::default(),
            pid: Pid::default(),
            gripper: GripperProtection::default(),
        }
    }

    /// Checks values serde cannot: positive steps, known joint names, ordered ranges.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |key: &str, why: String| Err(Error::config(format!("[arm] so101: `{key}`: {why}")));
        if self.port.is_empty() {
            return bad("port", "must not be empty".into());
        }
        if !(self.max_step_deg.is_finite() && self.max_step_deg > 0.0) {
            return bad(
                "max_step_deg",
                format!("{} must be a positive number of degrees", self.max_step_deg),
            );
        }
        if !(self.max_gripper_step.is_finite() && self.max_gripper_step > 0.0) {
            return bad(
                "max_gripper_step",
                format!("{} must be positive", self.max_gripper_step),
            );
        }
        if self.timeout_ms == 0 {
            return bad("timeout_ms", "must be at least 1".into());
        }
        if super::control_table::baud_rate_index(self.baudrate).is_none() {
            return bad(
                "baudrate",
                format!(
                    "{} is not an STS3215 rate (1000000, 500000, 250000, 128000, 115200, 57600, 38400, 19200)",
                    self.baudrate
                ),
            );
        }
        for (name, [lo, hi]) in &self.limits_deg {
            if !MOTORS[..5].iter().any(|(n, _)| n == name) {
                return bad(
                    &format!("limits_deg.{name}"),
                    format!(
                        "unknown joint; arm joints are {}",
                        MOTORS[..5]
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
            }
            if lo >= hi || lo.is_nan() || hi.is_nan() {
                return bad(
                    &format!("limits_deg.{name}"),
                    format!("min {lo} must be below max {hi}"),
                );
            }
        }
        let ws = &self.workspace;
        if !(ws.max_radius_m.is_finite() && ws.max_radius_m > 0.0 && ws.min_z_m.is_finite()) {
            return bad(
                "workspace",
                "max_radius_m must be positive and min_z_m finite".into(),
            );
        }
        Ok(())
    }

    /// The bus deadline per attempt.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_unknown_keys() {
        let c: So101Config =
            serde_json::from_str(r#"{"port": "/dev/x", "calibration": "arm"}"#).unwrap();
        assert_eq!(c, So101Config::new("/dev/x", "arm"));
        assert_eq!(c.baudrate, 1_000_000);
        c.validate().unwrap();
        let e = serde_json::from_str::<So101Config>(
            r#"{"port": "/dev/x", "calibration": "arm", "max_step": 3}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
    }

    #[test]
    fn validation_names_the_key() {
        let mut c = So101Config::new("/dev/x", "arm");
        c.max_step_deg = 0.0;
        assert!(c.validate().unwrap_err().message().contains("max_step_deg"));
        let mut c = So101Config::new("/dev/x", "arm");
        c.limits_deg.insert("gripper".into(), [0.0, 1.0]);
        assert!(
            c.validate()
                .unwrap_err()
                .message()
                .contains("limits_deg.gripper")
        );
        let mut c = So101Config::new("/dev/x", "arm");
        c.baudrate = 1_234_567;
        assert!(c.validate().is_err());
    }
}
