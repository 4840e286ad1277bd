//! SO-101 kinematics: forward kinematics of the official joint origins and a damped
//! least-squares inverse kinematics for a top-down grasp pose.
//!
//! The chain (body offsets and orientations, joint axes, ranges) is the official SO-101
//! description's (TheRobotStudio/SO-ARM100, `so101_new_calib`), the same values the project's
//! MJCF uses. It is the one model of the arm: the `mask-ik` policy (which must not peek into
//! the simulator) solves its IK on it, the layout generator checks reach with it, and the real
//! arm's workspace check (`so101::workspace`) bounds its wrist and jaw tip with it. Points on
//! the gripper are named [`ToolFrame`]s; tests check the chain against MuJoCo's sites of the
//! same names (`mujoco::world`) and against the description's published gripperframe.

use std::f64::consts::FRAC_1_SQRT_2;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3, Vector5};

/// Number of arm joints (the gripper is separate).
pub const ARM_JOINTS: usize = 5;

/// One link: the child body's pose in its parent, then a rotation about local z by the joint.
#[derive(Debug, Clone, Copy)]
struct Link {
    pos: [f64; 3],
    /// (w, x, y, z)
    quat: [f64; 4],
}

const LINKS: [Link; ARM_JOINTS] = [
    Link {
        pos: [0.0388353, -8.97657e-09, 0.0624],
        quat: [0.0, 0.0, -1.0, 0.0],
    },
    Link {
        pos: [-0.0303992, -0.0182778, -0.0542],
        quat: [0.5, -0.5, -0.5, -0.5],
    },
    Link {
        pos: [-0.11257, -0.028, 0.0],
        quat: [FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2],
    },
    Link {
        pos: [-0.1349, 0.0052, 0.0],
        quat: [FRAC_1_SQRT_2, 0.0, 0.0, -FRAC_1_SQRT_2],
    },
    Link {
        pos: [0.0, -0.0611, 0.0181],
        quat: [0.0172091, -0.0172091, 0.706897, 0.706897],
    },
];

/// x of the shoulder (pan) axis in the base frame.
pub const SHOULDER_X: f64 = 0.0388353;

/// The grasp point between the pads, in the gripper (wrist_roll) frame.
pub const GRASP_CENTER: [f64; 3] = [0.0046, 0.0, -0.095];

/// The official description's `gripperframe` (the fixed jaw's tip), in the gripper frame.
pub const JAW_TIP: [f64; 3] = [-0.0079, -0.000218121, -0.0981274];

/// A named point on the gripper, each a site of the same name in the MJCF.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToolFrame {
    /// `grasp_center`: the centre of a 25 mm cube held between the pads, where IK aims.
    GraspCenter,
    /// `gripperframe`: the fixed jaw's tip, the lowest point of the gripper pointing down,
    /// which the workspace check keeps above the table.
    JawTip,
}

impl ToolFrame {
    /// The point in the gripper (wrist_roll) frame.
    pub fn in_gripper(self) -> Point3<f64> {
        Point3::from(match self {
            ToolFrame::GraspCenter => GRASP_CENTER,
            ToolFrame::JawTip => JAW_TIP,
        })
    }

    /// The site's name in the MJCF.
    pub fn site(self) -> &'static str {
        match self {
            ToolFrame::GraspCenter => "grasp_center",
            ToolFrame::JawTip => "gripperframe",
        }
    }
}

/// Joint names in command order, as LeRobot names the SO-101's motors 1–5.
pub const JOINT_NAMES: [&str; ARM_JOINTS] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
];

/// Joint ranges in radians (zero = middle of the range).
pub const JOINT_RANGES: [(f64, f64); ARM_JOINTS] = [
    (-1.91986, 1.91986),
    (-1.74533, 1.74533),
    (-1.69, 1.69),
    (-1.65806, 1.65806),
    (-2.74385, 2.84121),
];

/// Gripper joint range in radians: closed at the low end.
pub const GRIPPER_RANGE: (f64, f64) = (-0.17453, 1.74533);

fn link_pose(l: &Link) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        l.quat[0], l.quat[1], l.quat[2], l.quat[3],
    ));
    Isometry3::from_parts(Translation3::new(l.pos[0], l.pos[1], l.pos[2]), q)
}

/// The pose of the gripper frame (wrist_roll body) in the arm's base frame.
pub fn gripper_pose(q: &[f64; ARM_JOINTS]) -> Isometry3<f64> {
    let mut t = Isometry3::identity();
    for (l, &qi) in LINKS.iter().zip(q) {
        t = t * link_pose(l) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), qi);
    }
    t
}

/// The grasp point in the base frame.
pub fn grasp_point(q: &[f64; ARM_JOINTS]) -> Point3<f64> {
    tool_point(q, ToolFrame::GraspCenter)
}

/// A named point of the gripper in the base frame.
pub fn tool_point(q: &[f64; ARM_JOINTS], frame: ToolFrame) -> Point3<f64> {
    gripper_pose(q) * frame.in_gripper()
}

/// The wrist_flex axis' origin (the wrist link's frame) in the base frame.
pub fn wrist_point(q: &[f64; ARM_JOINTS]) -> Point3<f64> {
    let mut t = Isometry3::identity();
    for (l, &qi) in LINKS.iter().zip(q).take(4) {
        t = t * link_pose(l) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), qi);
    }
    Point3::from(t.translation.vector)
}

/// Horizontal distance of a point from the shoulder_pan axis (which stands 3.9 cm in front of
/// the base frame's origin).
pub fn pan_radius(p: &Point3<f64>) -> f64 {
    (p.x - LINKS[0].pos[0]).hypot(p.y - LINKS[0].pos[1])
}

/// What the inverse kinematics aims for.
#[derive(Debug, Clone, Copy)]
pub struct IkTarget {
    /// Where the grasp point should be (base frame).
    pub position: Point3<f64>,
    /// Weight of pointing the approach axis (gripper −z) straight down; 0 ignores orientation.
    pub down_weight: f64,
    /// Desired closing direction (gripper +x) in the horizontal plane, e.g. a cube face normal;
    /// `None` leaves the roll free.
    pub closing_dir: Option<Vector3<f64>>,
    /// Shift of the tool point from the grasp centre towards the moving jaw, metres. The fixed
    /// jaw does not move, so an open gripper centres an object best a few mm towards the
    /// moving jaw; the closing jaw then pushes it onto the fixed pad.
    pub tool_offset: f64,
}

/// How well a solution meets its target.
#[derive(Debug, Clone, Copy)]
pub struct IkSolution {
    /// Joint angles, radians.
    pub q: [f64; ARM_JOINTS],
    /// Remaining position error, metres.
    pub position_error: f64,
    /// Angle between the approach axis and straight down, radians.
    pub tilt: f64,
}

const LAMBDA2: f64 = 1e-4;
const MAX_STEP: f64 = 0.2;
const ITERATIONS: usize = 200;

fn tool(t: &IkTarget) -> Point3<f64> {
    Point3::new(
        GRASP_CENTER[0] + t.tool_offset,
        GRASP_CENTER[1],
        GRASP_CENTER[2],
    )
}

fn residual(q: &[f64; ARM_JOINTS], t: &IkTarget) -> Vec<f64> {
    let pose = gripper_pose(q);
    let p = pose * tool(t);
    let e = t.position - p;
    let mut r = vec![e.x, e.y, e.z];
    if t.down_weight > 0.0 {
        // Approach axis is gripper −z; want it along world −z.
        let a = pose.rotation * -Vector3::z();
        let d = a - (-Vector3::z());
        r.extend([-d.x * t.down_weight, -d.y * t.down_weight]);
    }
    if let Some(c) = t.closing_dir {
        let x = pose.rotation * Vector3::x();
        let a = pose.rotation * -Vector3::z();
        // Only the component orthogonal to the approach axis fixes roll.
        let c = (c - a * c.dot(&a)).try_normalize(1e-9).unwrap_or(c);
        // Either sign of the closing direction grips the same faces.
        let c = if x.dot(&c) < 0.0 { -c } else { c };
        let d = c - x;
        r.extend([d.x * 0.3, d.y * 0.3, d.z * 0.3]);
    }
    r
}

/// Damped least squares with a numerical Jacobian, joint-limit clamping and freezing of joints
/// that a step would push past their limit. Starts from `seed`.
pub fn solve(target: &IkTarget, seed: &[f64; ARM_JOINTS]) -> IkSolution {
    let mut q = *seed;
    let n = ARM_JOINTS;
    for _ in 0..ITERATIONS {
        let r = residual(&q, target);
        let pos_err = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        if pos_err < 1e-5 && r[3..].iter().all(|v| v.abs() < 1e-4) {
            break;
        }
        let m = r.len();
        // J = -d r / d q  (so that dq = J^T (J J^T + λ²I)^-1 r reduces r).
        let h = 1e-6;
        let mut jac = nalgebra::DMatrix::<f64>::zeros(m, n);
        for j in 0..n {
            let mut qp = q;
            qp[j] += h;
            let rp = residual(&qp, target);
            for i in 0..m {
                jac[(i, j)] = -(rp[i] - r[i]) / h;
            }
        }
        let rv = nalgebra::DVector::from_vec(r);
        let mut free = [true; ARM_JOINTS];
        let mut dq = dls(&jac, &rv, &free);
        // Freeze joints at a limit that the step pushes further, then solve again.
        let mut changed = false;
        for j in 0..n {
            let (lo, hi) = JOINT_RANGES[j];
            if (q[j] <= lo + 1e-9 && dq[j] < 0.0) || (q[j] >= hi - 1e-9 && dq[j] > 0.0) {
                free[j] = false;
                changed = true;
            }
        }
        if changed {
            dq = dls(&jac, &rv, &free);
        }
        let scale = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let k = if scale > MAX_STEP {
            MAX_STEP / scale
        } else {
            1.0
        };
        for j in 0..n {
            let (lo, hi) = JOINT_RANGES[j];
            q[j] = (q[j] + k * dq[j]).clamp(lo, hi);
        }
    }
    let pose = gripper_pose(&q);
    let p = pose * tool(target);
    let a = pose.rotation * -Vector3::z();
    IkSolution {
        q,
        position_error: (target.position - p).norm(),
        tilt: a.dot(&-Vector3::z()).clamp(-1.0, 1.0).acos(),
    }
}

fn dls(
    jac: &nalgebra::DMatrix<f64>,
    r: &nalgebra::DVector<f64>,
    free: &[bool; ARM_JOINTS],
) -> Vector5<f64> {
    let mut j = jac.clone();
    for (c, f) in free.iter().enumerate() {
        if !f {
            j.column_mut(c).fill(0.0);
        }
    }
    let m = j.nrows();
    let jjt = &j * j.transpose() + nalgebra::DMatrix::<f64>::identity(m, m) * LAMBDA2;
    let y = jjt
        .lu()
        .solve(r)
        .unwrap_or_else(|| nalgebra::DVector::zeros(m));
    let dq = j.transpose() * y;
    Vector5::from_iterator(dq.iter().copied())
}

/// The jaws close along the cube face normal nearest the radial direction from the shoulder:
/// a square's faces repeat every 90°, and the radial choice keeps the wrist roll small.
pub fn closing_direction(pick: Point3<f64>, yaw: f64) -> Vector3<f64> {
    let radial = pick.y.atan2(pick.x - SHOULDER_X);
    let quarter = std::f64::consts::FRAC_PI_2;
    let best = (0..4)
        .map(|k| yaw + k as f64 * quarter)
        .min_by(|a, b| {
            let d = |v: f64| {
                // Distance modulo 180°: closing either way grips the same two faces.
                let x = (v - radial).rem_euclid(std::f64::consts::PI);
                x.min(std::f64::consts::PI - x)
            };
            d(*a).total_cmp(&d(*b))
        })
        .unwrap_or(yaw);
    Vector3::new(best.cos(), best.sin(), 0.0)
}

/// How far the arm misses a top-down grasp of an object centred at `centre` (rotated `yaw`
/// about z), metres: the larger IK position error of the grasp and of the approach point
/// `approach` above it, with the jaws along [`closing_direction`]. Layouts use it so every
/// object starts where the arm can pick it.
pub fn top_down_reach_error(centre: Point3<f64>, yaw: f64, approach: f64) -> f64 {
    let closing = closing_direction(centre, yaw);
    let target = |p: Point3<f64>| IkTarget {
        position: p,
        down_weight: 1.0,
        closing_dir: Some(closing),
        tool_offset: 0.006,
    };
    let above = solve(
        &target(centre + Vector3::z() * approach),
        &seed_towards(&centre),
    );
    let at = solve(&target(centre), &above.q);
    above.position_error.max(at.position_error)
}

/// A seed for IK towards `p`: pan pointed at the target, the rest at a folded-over pose.
pub fn seed_towards(p: &Point3<f64>) -> [f64; ARM_JOINTS] {
    // The pan joint's axis points down (world −z), so positive pan turns towards −y.
    let pan = -(p.y).atan2(p.x - SHOULDER_X);
    [
        pan.clamp(JOINT_RANGES[0].0, JOINT_RANGES[0].1),
        -1.2,
        1.0,
        1.2,
        0.0,
    ]
}

/// The rotation of the gripper frame, for tests and diagnostics.
pub fn gripper_rotation(q: &[f64; ARM_JOINTS]) -> Matrix3<f64> {
    gripper_pose(q).rotation.to_rotation_matrix().into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_pose_matches_the_official_gripperframe() {
        // The official gripperframe site at q = 0 sits at (0.391, 0, 0.226).
        let site = tool_point(&[0.0; 5], ToolFrame::JawTip);
        assert!(
            (site - Point3::new(0.3914, 0.0, 0.2265)).norm() < 2e-3,
            "{site}"
        );
    }

    /// The description's joint origins as its URDF writes them (xyz, then roll-pitch-yaw, then
    /// a turn about local z), with its rounded π: the quaternions of [`LINKS`] are their
    /// conversion, and the chain must agree with the file everywhere, not just at zero.
    #[test]
    #[allow(clippy::approx_constant)]
    fn the_chain_is_the_descriptions_urdf() {
        let origins: [([f64; 3], [f64; 3]); 5] = [
            (
                [0.0388353, -8.97657e-9, 0.0624],
                [3.14159, 4.18253e-17, -3.14159],
            ),
            ([-0.0303992, -0.0182778, -0.0542], [-1.5708, -1.5708, 0.0]),
            (
                [-0.11257, -0.028, 1.73763e-16],
                [-3.63608e-16, 8.74301e-16, 1.5708],
            ),
            (
                [-0.1349, 0.0052, 3.62355e-17],
                [4.02456e-15, 8.67362e-16, -1.5708],
            ),
            ([5.55112e-17, -0.0611, 0.0181], [1.5708, 0.0486795, 3.14159]),
        ];
        let urdf = |q: &[f64; 5]| {
            let mut t = Isometry3::identity();
            for ((xyz, rpy), &qi) in origins.iter().zip(q) {
                t =
                    t * Isometry3::from_parts(
                        Translation3::new(xyz[0], xyz[1], xyz[2]),
                        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                    ) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), qi);
            }
            t
        };
        let mut rng = crate::rng::SeededRng::new(7);
        for _ in 0..200 {
            let q: [f64; 5] =
                std::array::from_fn(|i| rng.range(JOINT_RANGES[i].0, JOINT_RANGES[i].1));
            for frame in [ToolFrame::GraspCenter, ToolFrame::JawTip] {
                let d = (urdf(&q) * frame.in_gripper() - tool_point(&q, frame)).norm();
                assert!(d < 2e-5, "{frame:?} at {q:?}: {d}");
            }
        }
    }

    #[test]
    fn pan_turns_about_the_shoulder_axis() {
        let a = tool_point(&[0.0; 5], ToolFrame::JawTip);
        let b = tool_point(
            &[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0],
            ToolFrame::JawTip,
        );
        assert!((pan_radius(&a) - pan_radius(&b)).abs() < 1e-9);
        assert!((a.z - b.z).abs() < 1e-9);
        // The wrist does not move with wrist flex or roll.
        let w = wrist_point(&[0.3, -0.5, 0.7, 0.0, 0.0]);
        assert!((w - wrist_point(&[0.3, -0.5, 0.7, 1.1, -2.0])).norm() < 1e-12);
    }

    #[test]
    fn ik_reaches_top_down_across_the_table() {
        for (x, y) in [
            (0.17, 0.17),
            (0.22, -0.09),
            (0.22, 0.0),
            (0.15, -0.17),
            (0.25, 0.05),
        ] {
            let target = IkTarget {
                position: Point3::new(x, y, 0.0125),
                down_weight: 0.5,
                closing_dir: None,
                tool_offset: 0.0,
            };
            let s = solve(&target, &seed_towards(&target.position));
            assert!(
                s.position_error < 2e-3,
                "({x}, {y}): error {}",
                s.position_error
            );
            assert!(s.tilt < 0.15, "({x}, {y}): tilt {}", s.tilt);
        }
    }
}
