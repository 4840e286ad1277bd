//! Joint space: states, commands, action chunks and the limits an arm enforces.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// What an arm reports: arm joint angles in radians and the gripper opening.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct JointState {
    /// Arm joint positions in radians, in [`ArmInfo::joints`](crate::traits::ArmInfo) order.
    pub positions: Vec<f64>,
    /// Gripper opening, 0 closed … 1 open, when the arm has one.
    pub gripper: Option<f64>,
    /// Joint velocities in rad/s, when measured.
    pub velocities: Option<Vec<f64>>,
    /// Time since the arm connected.
    pub timestamp: Duration,
}

/// A position target for every arm joint, plus the gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct JointCommand {
    /// Target arm joint positions in radians.
    pub positions: Vec<f64>,
    /// Target gripper opening, 0 closed … 1 open; `None` keeps it as it is.
    pub gripper: Option<f64>,
}

impl JointCommand {
    /// A command that holds the given state.
    pub fn hold(state: &JointState) -> Self {
        JointCommand {
            positions: state.positions.clone(),
            gripper: state.gripper,
        }
    }
}

/// A sequence of commands a policy proposes, executed receding-horizon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ActionChunk {
    /// The commands, first to execute first.
    pub actions: Vec<JointCommand>,
    /// Time between consecutive commands.
    pub dt: Duration,
    /// The policy believes the primitive is complete once this chunk has run.
    pub done_hint: bool,
}

/// One joint's name and limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// The joint's name (LeRobot's, for the SO-101: `shoulder_pan` … `wrist_roll`).
    pub name: String,
    /// Lowest position, radians.
    pub min: f64,
    /// Highest position, radians.
    pub max: f64,
    /// Largest change per command, radians (LeRobot's `max_relative_target`); `None` for no limit.
    pub max_step: Option<f64>,
}

impl JointLimits {
    /// Clamps `target` into the range and within `max_step` of `current`.
    ///
    /// Garbage never panics: a non-finite target holds `current`; a non-finite `current`
    /// skips the step limit; NaN or inverted bounds and a NaN or negative step are ignored.
    /// Only when both `current` and `target` are non-finite is the result NaN, which arms
    /// refuse to send.
    pub fn clamp(&self, current: f64, target: f64) -> f64 {
        let target = if target.is_finite() { target } else { current };
        if !target.is_finite() {
            return f64::NAN;
        }
        let (lo, hi) = (self.min.min(self.max), self.max.max(self.min));
        let mut t = target.max(lo).min(hi);
        if let Some(step) = self.max_step.filter(|s| s.is_finite() && *s >= 0.0)
            && current.is_finite()
        {
            t = t.max(current - step).min(current + step);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_applies_range_then_step() {
        let l = JointLimits {
            name: "j".into(),
            min: -1.0,
            max: 1.0,
            max_step: Some(0.1),
        };
        assert_eq!(l.clamp(0.0, 5.0), 0.1);
        assert_eq!(l.clamp(0.95, 5.0), 1.0);
        assert_eq!(l.clamp(0.0, -0.05), -0.05);
        // Garbage does not panic.
        assert_eq!(l.clamp(0.5, f64::NAN), 0.5);
        assert_eq!(l.clamp(f64::NAN, 0.7), 0.7);
        assert!(l.clamp(f64::NAN, f64::INFINITY).is_nan());
        let odd = JointLimits {
            name: "j".into(),
            min: f64::NAN,
            max: 1.0,
            max_step: Some(-1.0),
        };
        assert_eq!(odd.clamp(0.0, 5.0), 1.0);
    }
}
