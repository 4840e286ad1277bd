//! `[policy] kind = "mask-ik"`: a task-agnostic, mask-conditioned geometric controller.
//!
//! It sees only what a learned vision-action policy would: the goal mask, the depth map, the
//! camera model and the joint state. The pick region's top face gives the object's centre,
//! height and yaw; the place footprint gives where that centre goes; inverse kinematics on the
//! SO-101's own kinematic model turns the primitive into joint commands, emitted as action
//! chunks. Until the jaws close, each chunk re-reads the tracked mask and re-plans if the
//! object moved.

pub mod geometry;
pub mod motion;
mod policy;

use ace_core::Registry;

pub use policy::{MaskIkConfig, MaskIkPolicy};

/// Registers `[policy] kind = "mask-ik"`.
pub fn register(registry: &mut Registry) {
    registry.policy("mask-ik", |cfg: MaskIkConfig, _| {
        Ok(Box::new(MaskIkPolicy::new(cfg)))
    });
    registry.check_kind(
        ace_core::Slot::Policy,
        "mask-ik",
        |cfg: &MaskIkConfig, stack| cfg.check(&stack.source),
    );
}
