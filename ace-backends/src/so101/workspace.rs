//! Forward kinematics of the SO-101, for the workspace check.
//!
//! The chain is the official description's (TheRobotStudio SO-ARM100, `so101_new_calib`): each
//! revolute joint is a fixed origin (translation, then roll-pitch-yaw rotation) followed by a
//! rotation about its local z axis. The numbers below are the joint origins read from that
//! description. The base frame has z up, x forward, with z = 0 at the bottom of the base
//! (the table), and the tool point is the description's `gripperframe`.
//!
//! Assumption (unverified on hardware): LeRobot's degrees (0 = middle of the calibrated range)
//! equal the description's joint angles. The `new_calib` description was made for that
//! convention, but a given arm's calibration may be off by a few degrees, so the workspace
//! limits should keep a margin.

type Vec3 = [f64; 3];
type Mat3 = [[f64; 3]; 3];

/// `(xyz, rpy)` of each arm joint's origin in its parent link, base to wrist_roll.
// The description's own rounded numbers (3.14159, 1.5708), kept as written so the chain is
// the file's, not an idealised one.
#[allow(clippy::approx_constant)]
const JOINT_ORIGINS: [(Vec3, Vec3); 5] = [
    // shoulder_pan, in base_link
    (
        [0.038_835_3, -8.976_57e-9, 0.0624],
        [3.14159, 4.182_53e-17, -3.14159],
    ),
    // shoulder_lift, in shoulder_link
    (
        [-0.030_399_2, -0.018_277_8, -0.0542],
        [-1.5708, -1.5708, 0.0],
    ),
    // elbow_flex, in upper_arm_link
    (
        [-0.11257, -0.028, 1.737_63e-16],
        [-3.636_08e-16, 8.743_01e-16, 1.5708],
    ),
    // wrist_flex, in lower_arm_link
    (
        [-0.1349, 0.0052, 3.623_55e-17],
        [4.024_56e-15, 8.673_62e-16, -1.5708],
    ),
    // wrist_roll, in wrist_link
    (
        [5.551_12e-17, -0.0611, 0.0181],
        [1.5708, 0.048_679_5, 3.14159],
    ),
];

/// The fixed `gripperframe` in the gripper link.
#[allow(clippy::approx_constant)]
const TOOL_ORIGIN: (Vec3, Vec3) = ([-0.0079, -0.000_218_121, -0.098_127_4], [0.0, 3.14159, 0.0]);

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn apply(a: &Mat3, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn rot_z(t: f64) -> Mat3 {
    let (s, c) = t.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// URDF rpy: `Rz(yaw) · Ry(pitch) · Rx(roll)`.
fn rpy(r: &Vec3) -> Mat3 {
    let (sr, cr) = r[0].sin_cos();
    let (sp, cp) = r[1].sin_cos();
    let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
    let ry = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
    mul(&mul(&rot_z(r[2]), &ry), &rx)
}

/// Points of the arm at joint angles `q` (radians, shoulder_pan … wrist_roll), in metres in
/// the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPoints {
    /// The wrist_flex axis origin.
    pub wrist: [f64; 3],
    /// The tool point (`gripperframe`, the fixed jaw's tip).
    pub tool: [f64; 3],
}

/// Forward kinematics.
pub fn forward(q: &[f64; 5]) -> ArmPoints {
    let mut rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut pos = [0.0; 3];
    let mut wrist = pos;
    for (i, ((xyz, r), qi)) in JOINT_ORIGINS.iter().zip(q).enumerate() {
        let d = apply(&rot, xyz);
        pos = [pos[0] + d[0], pos[1] + d[1], pos[2] + d[2]];
        rot = mul(&mul(&rot, &rpy(r)), &rot_z(*qi));
        if i == 3 {
            wrist = pos;
        }
    }
    let d = apply(&rot, &TOOL_ORIGIN.0);
    let tool = [pos[0] + d[0], pos[1] + d[1], pos[2] + d[2]];
    ArmPoints { wrist, tool }
}

/// Horizontal distance of a point from the shoulder_pan axis (which stands 3.9 cm in front of
/// the base frame's origin).
pub fn radius(p: &[f64; 3]) -> f64 {
    let (ax, ay) = (JOINT_ORIGINS[0].0[0], JOINT_ORIGINS[0].0[1]);
    (p[0] - ax).hypot(p[1] - ay)
}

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
        let p = forward(q);
        let below = |z: f64| (self.min_z_m - z).max(0.0);
        let r = radius(&p.tool);
        below(p.tool[2]) + below(p.wrist[2]) + (r - self.max_radius_m).max(0.0)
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
    fn zero_pose_matches_the_description() {
        // Measured on the stock model: gripperframe at (0.391, 0, 0.226) m at q = 0.
        let p = forward(&[0.0; 5]);
        assert!((p.tool[0] - 0.391).abs() < 2e-3, "{:?}", p.tool);
        assert!(p.tool[1].abs() < 2e-3, "{:?}", p.tool);
        assert!((p.tool[2] - 0.226).abs() < 2e-3, "{:?}", p.tool);
    }

    #[test]
    fn pan_rotates_about_z() {
        let a = forward(&[0.0; 5]).tool;
        let b = forward(&[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]).tool;
        // The description rounds π to 3.14159, which tilts the pan axis by ~3 µrad.
        assert!((radius(&a) - radius(&b)).abs() < 1e-5);
        assert!((a[2] - b[2]).abs() < 1e-5);
    }

    #[test]
    fn workspace_limits_a_dive_into_the_table() {
        let ws = Workspace::default();
        let start = [0.0; 5];
        assert_eq!(ws.violation(&start), 0.0);
        // Find a pose that goes below the table by bending the wrist and elbow down.
        let dive = [0.0, 1.2, -0.2, 1.6, 0.0];
        let z = forward(&dive).tool[2];
        if z < 0.0 {
            let got = ws.limit(&start, &dive);
            assert!(ws.violation(&got) <= 1e-9);
            assert!(forward(&got).tool[2] > -1e-3);
            assert_ne!(got, start);
        } else {
            panic!("test pose should reach below the table, tool z = {z}");
        }
    }
}
