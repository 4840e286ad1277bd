//! The pick-and-place primitive as a joint trajectory: approach, descend, close, lift, carry,
//! lower, open, retreat, rest — IK waypoints interpolated at the control rate.

use nalgebra::{Point3, Vector3};
use serde::Deserialize;

use crate::kinematics::{self, ARM_JOINTS, IkTarget};
use ace_core::JointCommand;

/// Timing and geometry of the primitive.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Height above the object's centre of the pre-grasp and retreat poses, metres.
    pub approach_height: f64,
    /// How high the object is lifted before it is carried, metres.
    pub lift_height: f64,
    /// Extra height when releasing (the object drops this far), metres.
    pub release_clearance: f64,
    /// Seconds per phase: approach, descend, close, lift, carry, lower, open, retreat, rest.
    pub phase_s: [f64; 9],
    /// Joint pose to end at (out of the camera's way), radians.
    pub rest_pose: [f64; ARM_JOINTS],
    /// How far towards the moving jaw the object is centred when grasping, metres (the fixed
    /// jaw has no clearance of its own).
    pub grasp_offset: f64,
    /// How far the gripper opens to let go, 0 (closed) to 1 (fully open). Wide enough to free
    /// the object, no wider: the moving jaw swings out as it opens, and a full swing knocks
    /// objects standing next to the place.
    pub release_open: f64,
    /// How far the gripper opens for the approach and descent, 0 to 1. Wide enough for the
    /// object and the estimate's error, no wider: while it closes, the moving jaw of a fully
    /// open gripper sweeps through the space beside the object, and a neighbour standing
    /// there (even 5 cm away) stops the jaw before it reaches the object.
    pub grasp_open: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            approach_height: 0.06,
            lift_height: 0.10,
            release_clearance: 0.004,
            phase_s: [1.5, 1.0, 1.0, 1.0, 1.5, 1.0, 0.4, 0.8, 1.0],
            rest_pose: [1.9, -1.0, 1.2, 1.0, 0.0],
            grasp_offset: 0.006,
            release_open: 0.5,
            grasp_open: 0.5,
        }
    }
}

/// Names of the phases, in order.
pub const PHASES: [&str; 9] = [
    "approach", "descend", "close", "lift", "carry", "lower", "open", "retreat", "rest",
];

/// A planned primitive: every command, and where each phase starts.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// One command per control tick.
    pub commands: Vec<JointCommand>,
    /// Index in `commands` where each phase begins.
    pub phase_start: [usize; 9],
    /// The largest IK position error along the way, metres.
    pub worst_ik_error: f64,
}

fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

fn lerp(a: &[f64; ARM_JOINTS], b: &[f64; ARM_JOINTS], t: f64) -> [f64; ARM_JOINTS] {
    let mut q = *a;
    for i in 0..ARM_JOINTS {
        q[i] = a[i] + (b[i] - a[i]) * t;
    }
    q
}

struct Builder {
    out: Vec<JointCommand>,
    q: [f64; ARM_JOINTS],
    gripper: f64,
    dt: f64,
    worst: f64,
}

impl Builder {
    fn ticks(&self, secs: f64) -> usize {
        (secs / self.dt).round().max(1.0) as usize
    }

    fn joint_move(&mut self, to: [f64; ARM_JOINTS], secs: f64, gripper_to: f64) {
        let n = self.ticks(secs);
        let (from, g0) = (self.q, self.gripper);
        for k in 1..=n {
            let t = smoothstep(k as f64 / n as f64);
            let q = lerp(&from, &to, t);
            let g = g0 + (gripper_to - g0) * t;
            self.out.push(JointCommand {
                positions: q.to_vec(),
                gripper: Some(g),
            });
        }
        self.q = to;
        self.gripper = gripper_to;
    }

    /// A straight Cartesian segment through IK waypoints, each warm-started from the last.
    fn cartesian(
        &mut self,
        from: Point3<f64>,
        to: Point3<f64>,
        secs: f64,
        target: &dyn Fn(Point3<f64>) -> IkTarget,
    ) {
        let waypoints = 8;
        let n = self.ticks(secs);
        let mut qs = vec![self.q];
        let mut seed = self.q;
        for k in 1..=waypoints {
            let p = from + (to - from) * (k as f64 / waypoints as f64);
            let s = kinematics::solve(&target(p), &seed);
            self.worst = self.worst.max(s.position_error);
            seed = s.q;
            qs.push(s.q);
        }
        for k in 1..=n {
            let t = smoothstep(k as f64 / n as f64) * waypoints as f64;
            let i = (t.floor() as usize).min(waypoints - 1);
            let q = lerp(&qs[i], &qs[i + 1], t - i as f64);
            self.out.push(JointCommand {
                positions: q.to_vec(),
                gripper: Some(self.gripper),
            });
        }
        self.q = qs[waypoints];
    }

    fn ik(&mut self, t: &IkTarget, seed: &[f64; ARM_JOINTS]) -> [f64; ARM_JOINTS] {
        let s = kinematics::solve(t, seed);
        self.worst = self.worst.max(s.position_error);
        s.q
    }
}

pub use crate::kinematics::closing_direction;

/// The lowest height the object is carried at, metres: a held cube then clears cubes standing
/// on the table.
const MIN_LIFT_M: f64 = 0.04;

/// How high above `p` to carry: `lift_height`, or lower where the arm cannot reach that high
/// there (near the base and at the far edge the reachable column is short), down to
/// [`MIN_LIFT_M`] in 1 cm steps: the first height whose IK lands within 2 mm.
fn reachable_lift(
    cfg: &MotionConfig,
    p: Point3<f64>,
    target: &dyn Fn(Point3<f64>) -> IkTarget,
) -> f64 {
    let mut h = cfg.lift_height;
    while h > MIN_LIFT_M {
        let t = target(p + Vector3::z() * h);
        if kinematics::solve(&t, &kinematics::seed_towards(&t.position)).position_error <= 0.002 {
            return h;
        }
        h -= 0.01;
    }
    h.max(MIN_LIFT_M.min(cfg.lift_height))
}

/// Plans the whole primitive from the current joints to the rest pose.
pub fn plan(
    cfg: &MotionConfig,
    start: &[f64; ARM_JOINTS],
    start_gripper: f64,
    pick: Point3<f64>,
    yaw: f64,
    place: Point3<f64>,
    dt: f64,
) -> Trajectory {
    let closing = closing_direction(pick, yaw);
    let grasp_t = |p: Point3<f64>, w: f64| IkTarget {
        position: p,
        down_weight: w,
        closing_dir: Some(closing),
        tool_offset: cfg.grasp_offset,
    };
    let carry_t = |p: Point3<f64>, w: f64| IkTarget {
        position: p,
        down_weight: w,
        closing_dir: None,
        tool_offset: 0.0,
    };
    let mut b = Builder {
        out: Vec::new(),
        q: *start,
        gripper: start_gripper,
        dt,
        worst: 0.0,
    };
    let mut starts = [0usize; 9];
    let [
        t_app,
        t_desc,
        t_close,
        t_lift,
        t_carry,
        t_lower,
        t_open,
        t_retreat,
        t_rest,
    ] = cfg.phase_s;

    let above_pick = pick + Vector3::z() * cfg.approach_height;
    starts[0] = b.out.len();
    let q_pre = b.ik(
        &grasp_t(above_pick, 0.1),
        &kinematics::seed_towards(&above_pick),
    );
    b.joint_move(q_pre, t_app, cfg.grasp_open);
    starts[1] = b.out.len();
    b.cartesian(above_pick, pick, t_desc, &|p| grasp_t(p, 0.5));
    starts[2] = b.out.len();
    // Close, then hold closed for the rest of the time so the grip settles.
    let q = b.q;
    b.joint_move(q, t_close * 0.4, 0.0);
    b.joint_move(q, t_close * 0.6, 0.0);
    starts[3] = b.out.len();
    let lifted = pick + Vector3::z() * reachable_lift(cfg, pick, &|p| carry_t(p, 0.02));
    b.cartesian(pick, lifted, t_lift, &|p| carry_t(p, 0.02));
    starts[4] = b.out.len();
    let release = place + Vector3::z() * cfg.release_clearance;
    let above_place = release + Vector3::z() * reachable_lift(cfg, release, &|p| carry_t(p, 0.02));
    // Straight down over the last 2 cm only: higher up the arm cannot point its tool straight
    // down everywhere (10 cm up, the solver gave up ~20 mm of position for it).
    const UPRIGHT_BELOW_M: f64 = 0.02;
    let lower_t = |p: Point3<f64>| {
        let h = (p.z - release.z).max(0.0);
        let top = (above_place.z - release.z).max(UPRIGHT_BELOW_M + 1e-6);
        let f = ((h - UPRIGHT_BELOW_M) / (top - UPRIGHT_BELOW_M)).clamp(0.0, 1.0);
        carry_t(p, 0.3 + (0.02 - 0.3) * f)
    };
    let seed = {
        let mut s = kinematics::seed_towards(&above_place);
        s[1..].copy_from_slice(&b.q[1..]);
        s
    };
    let q_above = b.ik(&carry_t(above_place, 0.02), &seed);
    b.joint_move(q_above, t_carry, 0.0);
    starts[5] = b.out.len();
    b.cartesian(above_place, release, t_lower, &lower_t);
    starts[6] = b.out.len();
    let q = b.q;
    b.joint_move(q, t_open, cfg.release_open);
    starts[7] = b.out.len();
    b.cartesian(
        release,
        release + Vector3::z() * cfg.approach_height,
        t_retreat,
        &|p| carry_t(p, 0.1),
    );
    starts[8] = b.out.len();
    b.joint_move(cfg.rest_pose, t_rest, 1.0);
    Trajectory {
        commands: b.out,
        phase_start: starts,
        worst_ik_error: b.worst,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two bench placements whose 10 cm carry height was out of reach above the place (a
    /// 20 mm IK miss aborted them): carried lower, they land within millimetres.
    #[test]
    fn carries_lower_where_the_arm_cannot_reach_high() {
        let cfg = MotionConfig::default();
        for (pick, place) in [
            ((0.109, 0.217), (0.097, -0.088)),
            ((0.205, 0.092), (0.194, 0.180)),
        ] {
            let t = plan(
                &cfg,
                &cfg.rest_pose,
                1.0,
                Point3::new(pick.0, pick.1, 0.0127),
                0.0,
                Point3::new(place.0, place.1, 0.0127),
                0.02,
            );
            assert!(
                t.worst_ik_error < 0.005,
                "{pick:?} → {place:?}: {}",
                t.worst_ik_error
            );
        }
        // Where the full height is reachable it is kept, and the primitive lands within
        // millimetres all over the zones.
        let carry = |p| IkTarget {
            position: p,
            down_weight: 0.02,
            closing_dir: None,
            tool_offset: 0.0,
        };
        let p = Point3::new(0.2, 0.0, 0.0127);
        assert_eq!(reachable_lift(&cfg, p, &carry), cfg.lift_height);
        for (x, y) in [
            (0.22, -0.09),
            (0.22, 0.09),
            (0.14, 0.14),
            (0.1, -0.1),
            (0.2, -0.18),
        ] {
            let t = plan(
                &cfg,
                &cfg.rest_pose,
                1.0,
                Point3::new(0.18, 0.0, 0.0127),
                0.3,
                Point3::new(x, y, 0.0127),
                0.02,
            );
            assert!(t.worst_ik_error < 0.005, "({x}, {y}): {}", t.worst_ik_error);
        }
    }
}
