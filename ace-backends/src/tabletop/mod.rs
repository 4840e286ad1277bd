//! `[grounder] kind = "tabletop"` (#15, in progress): perception from the camera's pixels
//! alone. Object proposals come from depth against the calibrated table plane ([`proposals`]),
//! identities from a small calibrated classifier on each proposal's crop ([`classifier`],
//! [`crops`]), zones from their measured rectangles on the table; nothing here reads the
//! simulator.

pub mod classifier;
pub mod crops;
mod grounder;
pub mod proposals;
mod tracker;

pub use grounder::{TabletopConfig, TabletopGrounder, ZoneSpec};
pub use tracker::{TabletopTracker, TabletopTrackerConfig};

use ace_core::Registry;

/// Registers `[grounder] kind = "tabletop"` and `[tracker] kind = "tabletop"`.
pub fn register(registry: &mut Registry) {
    registry.grounder("tabletop", |mut cfg: TabletopConfig, ctx| {
        cfg.classifier = ctx.resolve(&cfg.classifier);
        cfg.runtime_library = cfg.runtime_library.map(|p| ctx.resolve(p));
        Ok(Box::new(TabletopGrounder::new(cfg)?))
    });
    registry.tracker("tabletop", |cfg: TabletopTrackerConfig, _ctx| {
        Ok(Box::new(TabletopTracker::new(cfg)?))
    });
}
