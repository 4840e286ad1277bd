//! The SO-101 driver's workspace check: a box for the wrist and the jaw tip, on the one arm
//! model (`crate::kinematics`).
//!
//! Assumption (unverified on hardware): LeRobot's degrees (0 = middle of the calibrated range)
//! equal the description's joint angles. The `new_calib` description was made for that
//! convention, but a given arm's calibration may be off by a few degrees, so the workspace
//! limits should keep a margin.

use crate::kinematics::{ToolFrame, pan_radius, tool_point, wrist_point};

/// The safe box for the tool and wrist points.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Check the workspace at all (default true).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Lowest allowed z of the tool and wrist points, metres above the base's bottom (the
    /// table). Default 0.0: the fingertip may touch the table plane, never go through it.
    #[serde(default)]
    pub min_z_m: f64,
    /// Largest allowed horizontal distance of the tool from the shoulder_pan axis, metres.
    /// Default 0.45 (the arm reaches about 0.35 m; a tighter value fences a table).
    #[serde(default = "default_radius")]
    pub max_radius_m: f64,
}

fn yes() -> bool {
    true
}

fn default_radius() -> f64 {
    0.45
}

impl Default for Workspace {
    fn default() -> Self {
        Workspace {
            enabled: true,
            min_z_m: 0.0,
            max_radius_m: default_radius(),
        }
    }
}

impl Workspace {
    /// How far (metres) the arm at `q` is outside the box; 0 inside.
    pub fn violation(&self, q: &[f64; 5]) -> f64 {
        if !self.enabled {
            return 0.0;
        }
        let tool = tool_point(q, ToolFrame::JawTip);
        let wrist = wrist_point(q);
        let below = |z: f64| (self.min_z_m - z).max(0.0);
        below(tool.z) + below(wrist.z) + (pan_radius(&tool) - self.max_radius_m).max(0.0)
    }

    /// The point on the segment `current → target` farthest toward `target` that is no more
    /// outside the box than `current` is (bisection, 1/1024 of the step). A move that leaves
    /// the box is shortened to its edge; a move back into it is always allowed.
    pub fn limit(&self, current: &[f64; 5], target: &[f64; 5]) -> [f64; 5] {
        let allowed = self.violation(current) + 1e-9;
        if self.violation(target) <= allowed {
            return *target;
        }
        let at = |t: f64| -> [f64; 5] {
            std::array::from_fn(|i| current[i] + (target[i] - current[i]) * t)
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..10 {
            let mid = (lo + hi) / 2.0;
            if self.violation(&at(mid)) <= allowed {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        at(lo)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workspace_limits_a_dive_into_the_table() {
        let ws = Workspace::default();
        let start = [0.0; 5];
        assert_eq!(ws.violation(&start), 0.0);
        // A pose that goes below the table by bending the wrist and elbow down.
        let dive = [0.0, 1.2, -0.2, 1.6, 0.0];
        let z = tool_point(&dive, ToolFrame::JawTip).z;
        assert!(
            z < 0.0,
            "test pose should reach below the table, tool z = {z}"
        );
        let got = ws.limit(&start, &dive);
        assert!(ws.violation(&got) <= 1e-9);
        assert!(tool_point(&got, ToolFrame::JawTip).z > -1e-3);
        assert_ne!(got, start);
    }

    #[test]
    fn workspace_fences_the_radius() {
        let ws = Workspace {
            max_radius_m: 0.2,
            ..Workspace::default()
        };
        // Stretched out straight ahead the jaw tip is 0.35 m from the pan axis.
        assert!(ws.violation(&[0.0; 5]) > 0.1);
        assert_eq!(
            Workspace {
                enabled: false,
                ..ws
            }
            .violation(&[0.0; 5]),
            0.0
        );
    }
}
