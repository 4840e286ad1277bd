//! `[policy] kind = "reach-ik"`: a mask-conditioned pick-and-place controller that checks the
//! lab's reach envelope before it moves.
//!
//! It reuses the public pieces of ace-backends' `mask-ik` (the mask + depth → 3-D targets
//! estimate and the IK trajectory of the primitive) and adds its own policy: it estimates the
//! targets once per primitive (no re-planning while moving), refuses targets outside a
//! configured reach ring or above a height with a safety-limit error *before* the first
//! command, and serves the trajectory in chunks of its own length.

use std::time::Duration;

use ace_backends::kinematics::ARM_JOINTS;
use ace_backends::mask_ik::geometry::{self, Targets};
use ace_backends::mask_ik::motion::{self, MotionConfig, Trajectory};
use ace_core::{ActionChunk, BackendInfo, Error, ErrorKind, PolicyInput, Result, VaPolicy};
use async_trait::async_trait;
use serde::Deserialize;

/// `[policy] kind = "reach-ik"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ReachIkConfig {
    /// Actions per chunk.
    pub chunk_len: usize,
    /// Height of the table surface in the world frame, metres.
    pub table_z: f64,
    /// Nearest and farthest horizontal distance of a target from the arm's base, metres.
    pub reach: [f64; 2],
    /// Highest target centre above the table, metres.
    pub max_height: f64,
    /// Refuse primitives whose IK misses a waypoint by more than this, metres.
    pub max_ik_error: f64,
}

impl Default for ReachIkConfig {
    fn default() -> Self {
        ReachIkConfig {
            chunk_len: 12,
            table_z: 0.0,
            reach: [0.08, 0.32],
            max_height: 0.10,
            max_ik_error: 0.02,
        }
    }
}

/// The policy.
#[derive(Debug)]
pub struct ReachIkPolicy {
    cfg: ReachIkConfig,
    motion: MotionConfig,
    plan: Option<Trajectory>,
    cursor: usize,
}

impl ReachIkPolicy {
    /// A policy with its config.
    pub fn new(cfg: ReachIkConfig) -> Result<Self> {
        if cfg.chunk_len == 0 {
            return Err(Error::config(
                "[policy] kind = \"reach-ik\": key `chunk_len`: expected at least 1",
            ));
        }
        if !(cfg.reach[0] >= 0.0 && cfg.reach[0] < cfg.reach[1]) {
            return Err(Error::config(
                "[policy] kind = \"reach-ik\": key `reach`: expected [near, far] with 0 <= near < far",
            ));
        }
        Ok(ReachIkPolicy {
            cfg,
            motion: MotionConfig::default(),
            plan: None,
            cursor: 0,
        })
    }

    /// Refuses a target outside the envelope, naming which and by how much.
    fn check_reach(&self, what: &str, p: [f64; 3]) -> Result<()> {
        let r = p[0].hypot(p[1]);
        let [near, far] = self.cfg.reach;
        let height = p[2] - self.cfg.table_z;
        if r < near || r > far || height > self.cfg.max_height {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                format!(
                    "the {what} target ({:.3}, {:.3}, {:.3}) m is outside the reach envelope \
                     ({near:.2}..{far:.2} m from the base, at most {:.2} m high)",
                    p[0], p[1], p[2], self.cfg.max_height
                ),
            )
            .with_operation("reach-ik"));
        }
        Ok(())
    }

    fn plan(&self, input: &PolicyInput<'_>, t: &Targets) -> Result<Trajectory> {
        if input.joints.positions.len() != ARM_JOINTS {
            return Err(Error::unsupported(format!(
                "reach-ik drives a {ARM_JOINTS}-joint SO-101; this arm has {} joints",
                input.joints.positions.len()
            )));
        }
        self.check_reach("pick", [t.pick.x, t.pick.y, t.pick.z])?;
        self.check_reach("place", [t.place.x, t.place.y, t.place.z])?;
        let mut q = [0.0; ARM_JOINTS];
        q.copy_from_slice(&input.joints.positions);
        let dt = input.arm.control_period.as_secs_f64().max(1e-3);
        let traj = motion::plan(
            &self.motion,
            &q,
            input.joints.gripper.unwrap_or(1.0),
            t.pick,
            t.yaw,
            t.place,
            dt,
        );
        if traj.worst_ik_error > self.cfg.max_ik_error {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                format!(
                    "IK misses the primitive by {:.0} mm (limit {:.0} mm)",
                    traj.worst_ik_error * 1000.0,
                    self.cfg.max_ik_error * 1000.0
                ),
            )
            .with_operation("reach-ik"));
        }
        Ok(traj)
    }
}

#[async_trait]
impl VaPolicy for ReachIkPolicy {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "reach-ik",
            "mask + depth → targets once per primitive, reach-checked, IK trajectory",
            [],
        )
    }

    async fn reset(&mut self) -> Result<()> {
        self.plan = None;
        self.cursor = 0;
        Ok(())
    }

    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        if self.plan.is_none() {
            let targets = geometry::targets(input.frame, input.mask, self.cfg.table_z)?;
            self.plan = Some(self.plan(input, &targets)?);
            self.cursor = 0;
        } else {
            self.cursor += input.executed;
        }
        let traj = self
            .plan
            .as_ref()
            .ok_or_else(|| Error::unexpected("reach-ik: no plan"))?;
        let end = (self.cursor + self.cfg.chunk_len).min(traj.commands.len());
        Ok(ActionChunk {
            actions: traj.commands[self.cursor.min(end)..end].to_vec(),
            dt: input.arm.control_period.max(Duration::from_millis(1)),
            done_hint: end >= traj.commands.len(),
        })
    }
}
