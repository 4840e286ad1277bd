//! The `VaPolicy` implementation.

use std::time::Duration;

use ace_core::{ActionChunk, BackendInfo, Channels, Error, PolicyInput, Result, VaPolicy};
use async_trait::async_trait;
use serde::Deserialize;

use super::geometry::{self, Targets};
use super::motion::{self, MotionConfig, Trajectory};
use crate::kinematics::ARM_JOINTS;

/// `[policy] kind = "mask-ik"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MaskIkConfig {
    /// Actions per chunk.
    pub chunk_len: usize,
    /// Height of the table surface in the world frame, metres.
    pub table_z: f64,
    /// Re-plan the approach when the object's estimated centre moved more than this, metres.
    pub replan_distance: f64,
    /// Refuse grasps whose IK misses the target by more than this, metres.
    pub max_ik_error: f64,
    /// Height of the objects handled, metres: used only with a camera without depth (an RGB
    /// camera with a calibration), where it locates them by their footprint on the table.
    pub object_height_m: Option<f64>,
    /// Timing and geometry of the primitive.
    pub motion: MotionConfig,
}

impl Default for MaskIkConfig {
    fn default() -> Self {
        MaskIkConfig {
            chunk_len: 16,
            table_z: 0.0,
            replan_distance: 0.01,
            max_ik_error: 0.02,
            object_height_m: None,
            motion: MotionConfig::default(),
        }
    }
}

impl MaskIkConfig {
    /// Ranges serde cannot check, each error naming the file and the key.
    pub fn check(&self, source: &str) -> Result<()> {
        let bad = |key: &str, want: &str, got: String| {
            Err(Error::config(format!(
                "{source}: [policy] {key} must be {want} (found {got})"
            )))
        };
        if self.chunk_len == 0 {
            return bad("chunk_len", "at least 1", "0".into());
        }
        for (key, v) in [
            ("replan_distance", self.replan_distance),
            ("max_ik_error", self.max_ik_error),
            ("motion.approach_height", self.motion.approach_height),
            ("motion.lift_height", self.motion.lift_height),
            ("motion.release_clearance", self.motion.release_clearance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, "a finite number ≥ 0 (metres)", v.to_string());
            }
        }
        if let Some(h) = self.object_height_m
            && !(h.is_finite() && h > 0.0 && h < 0.5)
        {
            return bad("object_height_m", "in (0, 0.5) metres", h.to_string());
        }
        if !self.table_z.is_finite() {
            return bad("table_z", "finite (metres)", self.table_z.to_string());
        }
        for (key, v) in [
            ("motion.release_open", self.motion.release_open),
            ("motion.grasp_open", self.motion.grasp_open),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return bad(key, "in (0, 1] (0 closed, 1 fully open)", v.to_string());
            }
        }
        if let Some(s) = self
            .motion
            .phase_s
            .iter()
            .find(|s| !(s.is_finite() && **s > 0.0))
        {
            return bad(
                "motion.phase_s",
                "nine durations > 0 (seconds)",
                s.to_string(),
            );
        }
        Ok(())
    }
}

/// The mask-conditioned geometric policy.
#[derive(Debug)]
pub struct MaskIkPolicy {
    cfg: MaskIkConfig,
    plan: Option<(Trajectory, Targets)>,
    cursor: usize,
}

impl MaskIkPolicy {
    /// A policy with its config.
    pub fn new(cfg: MaskIkConfig) -> Self {
        MaskIkPolicy {
            cfg,
            plan: None,
            cursor: 0,
        }
    }

    /// Pick and place targets from the frame: from depth when the camera has it, else from the
    /// footprint of an object of the configured height.
    fn estimate(&self, input: &PolicyInput<'_>) -> Result<Targets> {
        match (&input.frame.depth, self.cfg.object_height_m) {
            (Some(_), _) => geometry::targets(input.frame, input.mask, self.cfg.table_z),
            (None, Some(h)) => geometry::targets_rgb(input.frame, input.mask, self.cfg.table_z, h),
            (None, None) => Err(Error::unsupported(
                "mask-ik needs depth, or the objects' height for an RGB camera: enable depth on the camera or set [policy] object_height_m",
            )),
        }
    }

    fn replan(&mut self, input: &PolicyInput<'_>, targets: Targets) -> Result<()> {
        if input.joints.positions.len() != ARM_JOINTS {
            return Err(Error::unsupported(format!(
                "mask-ik drives the 5-joint SO-101; this arm has {} joints",
                input.joints.positions.len()
            )));
        }
        let mut q = [0.0; ARM_JOINTS];
        q.copy_from_slice(&input.joints.positions);
        let dt = input.arm.control_period.as_secs_f64().max(1e-3);
        let traj = motion::plan(
            &self.cfg.motion,
            &q,
            input.joints.gripper.unwrap_or(1.0),
            targets.pick,
            targets.yaw,
            targets.place,
            dt,
        );
        if traj.worst_ik_error > self.cfg.max_ik_error {
            return Err(Error::new(
                ace_core::ErrorKind::SafetyLimit,
                format!(
                    "the pick or place point is out of reach: IK misses by {:.0} mm (pick {:.3?}, place {:.3?})",
                    traj.worst_ik_error * 1000.0,
                    targets.pick.coords.as_slice(),
                    targets.place.coords.as_slice()
                ),
            )
            .with_operation("mask-ik"));
        }
        tracing::debug!(pick = ?targets.pick, place = ?targets.place, yaw = targets.yaw, ticks = traj.commands.len(), "mask-ik plan");
        self.plan = Some((traj, targets));
        self.cursor = 0;
        Ok(())
    }
}

#[async_trait]
impl VaPolicy for MaskIkPolicy {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "mask-ik",
            "mask + depth (or the objects' height) → 3-D targets → inverse kinematics",
            [],
        )
    }

    /// Depth when the camera has it; never colour (the mask says what and where).
    fn reads(&self) -> Channels {
        Channels::DEPTH
    }

    async fn reset(&mut self) -> Result<()> {
        self.plan = None;
        self.cursor = 0;
        Ok(())
    }

    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        match &self.plan {
            None => {
                let t = self.estimate(input)?;
                self.replan(input, t)?;
            }
            Some((traj, old)) => {
                self.cursor += input.executed;
                // During the approach the object may still move (nudged, or a better track).
                // Once the gripper descends it hides the object and partial views bias the
                // estimate, so only well-seen re-estimates count, and a failed re-plan keeps
                // the plan in hand.
                if self.cursor < traj.phase_start[1] {
                    let old = *old;
                    if let Ok(t) = self.estimate(input)
                        && t.support * 10 >= old.support * 8
                        && (t.pick - old.pick).norm() > self.cfg.replan_distance
                    {
                        let keep = self.plan.take();
                        let cursor = self.cursor;
                        let moved = Targets {
                            place: old.place,
                            ..t
                        };
                        if let Err(e) = self.replan(input, moved) {
                            tracing::warn!("mask-ik: keeping the current plan: {e}");
                            self.plan = keep;
                            self.cursor = cursor;
                        }
                    }
                }
            }
        }
        let (traj, _) = self
            .plan
            .as_ref()
            .ok_or_else(|| Error::unexpected("no plan"))?;
        let end = (self.cursor + self.cfg.chunk_len).min(traj.commands.len());
        let actions = traj.commands[self.cursor.min(end)..end].to_vec();
        Ok(ActionChunk {
            done_hint: end >= traj.commands.len(),
            actions,
            dt: input.arm.control_period.max(Duration::from_millis(1)),
        })
    }
}
