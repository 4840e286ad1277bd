//! `[grounder] kind = "sim-oracle"`, `[tracker] kind = "sim-oracle"` and
//! `[approval] kind = "oracle"`: stand-ins for a segmenter, a video tracker and a human, built on
//! the simulator's ground truth (so they need a simulated arm). The grounder's noise models a
//! real segmenter's mistakes; the oracle approver catches them the way a person would.

mod approver;
mod grounder;
/// How people name cubes and zones (moved to [`crate::names`]; kept here for old paths).
pub use crate::names;
mod tracker;

use ace_core::Registry;

pub use approver::{OracleApprover, OracleApproverConfig, OracleMode};
pub use grounder::{NoiseConfig, SimGrounderConfig, SimOracleGrounder, zone_region};
pub use tracker::{SimOracleTracker, SimTrackerConfig};

/// Registers the oracle grounder, tracker and approver.
pub fn register(registry: &mut Registry) {
    registry.grounder("sim-oracle", |cfg: SimGrounderConfig, ctx| {
        let world = crate::sim::sim_world(ctx, "[grounder] kind = \"sim-oracle\"")?;
        Ok(Box::new(SimOracleGrounder::new(world, cfg, ctx.seed())))
    });
    registry.tracker("sim-oracle", |cfg: SimTrackerConfig, _| {
        Ok(Box::new(SimOracleTracker::new(cfg)))
    });
    registry.approver("oracle", |cfg: OracleApproverConfig, ctx| {
        let world = crate::sim::sim_world(ctx, "[approval] kind = \"oracle\"")?;
        Ok(Box::new(OracleApprover::new(world, cfg)))
    });
}
