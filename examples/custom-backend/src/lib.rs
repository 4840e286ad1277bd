//! An ACE backend package written outside the ace workspace, as a lab would write one:
//!
//! - [`ColourCubesGrounder`] (`[grounder] kind = "colour-cubes"`) finds cubes and zones by
//!   colour on the RGB frame;
//! - [`ReachIkPolicy`] (`[policy] kind = "reach-ik"`) turns the goal mask into a reach-checked
//!   IK pick-and-place.
//!
//! [`register`] adds both to a [`Registry`]; `src/main.rs` builds the lab's own `ace` binary
//! with them, and the `ace-example-plugin` package exports the same backends as a dynamic
//! plugin.
#![deny(missing_docs)]

mod grounder;
mod policy;

use ace_core::Registry;

pub use grounder::{ColourCubesConfig, ColourCubesGrounder, CubeColour, ZoneColour};
pub use policy::{ReachIkConfig, ReachIkPolicy};

/// Registers `[grounder] kind = "colour-cubes"` and `[policy] kind = "reach-ik"`.
pub fn register(registry: &mut Registry) {
    registry.grounder("colour-cubes", |cfg: ColourCubesConfig, _ctx| {
        Ok(Box::new(ColourCubesGrounder::new(cfg)?))
    });
    registry.policy("reach-ik", |cfg: ReachIkConfig, _ctx| {
        Ok(Box::new(ReachIkPolicy::new(cfg)?))
    });
}
