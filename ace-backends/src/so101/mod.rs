//! `[arm] kind = "so101"`: a real SO-101 over a Feetech STS3215 serial bus.
//!
//! Layers, bottom up:
//! - [`protocol`], [`control_table`]: the sans-io wire format and the memory map;
//! - [`transport`]: a serial port (`serialport`), behind a trait;
//! - [`bus`]: ping / read / write / sync read / sync write with deadlines, retries, resync;
//! - [`driver`]: the SO-101's sequences (handshake, EPROM check, configure, torque, state);
//! - [`calibration`], [`normalize`], [`workspace`]: LeRobot's files and units, and the
//!   workspace box (on the one arm model, `crate::kinematics`);
//! - [`controller`]: safety (ranges, step, workspace, status bits, watchdog) and the blocking
//!   arm;
//! - [`arm`]: the async `ace_core::Arm` on a thread that owns the bus;
//! - [`tools`]: scan, status, calibrate and teleop for the CLI.
//!
//! Units at the `Arm` trait: radians for joints 1–5 (LeRobot's degrees about the middle of the
//! calibrated range), the gripper 0 closed … 1 open (LeRobot's 0..100 / 100).

pub mod arm;
pub mod bus;
pub mod calibration;
pub mod config;
pub mod control_table;
pub mod controller;
pub mod driver;
pub mod normalize;
pub mod protocol;
pub mod tools;
pub mod transport;
pub mod workspace;

pub use arm::So101Arm;
pub use config::So101Config;

use ace_core::Registry;

/// Registers `[arm] kind = "so101"`.
pub fn register(registry: &mut Registry) {
    registry.arm("so101", |cfg: So101Config, ctx| {
        Ok(Box::new(So101Arm::from_config(cfg, ctx)?))
    });
}
