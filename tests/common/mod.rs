//! What the simulator says the tasks left on the table (the tests' ground truth).

use ace_backends::sim::SimTruth;
use ace_backends::sim_oracle::names::canonical_zone;
use ace_core::{Slot, StackConfig};

/// A config of `configs/`, journaling in memory and saving no frames.
pub fn config(name: &str) -> StackConfig {
    let path = format!("{}/../configs/{name}", env!("CARGO_MANIFEST_DIR"));
    let mut cfg = StackConfig::from_file(path).unwrap();
    cfg.set_slot(Slot::Memory, "in-memory", toml::Table::new());
    cfg.engine.save_frames = false;
    cfg
}

/// The symbols of the cubes standing in `zone`.
pub fn symbol_in(truth: &SimTruth, zone: &str) -> Vec<String> {
    let z = truth
        .zones
        .iter()
        .find(|z| canonical_zone(&z.name) == canonical_zone(zone))
        .unwrap();
    truth
        .objects
        .iter()
        .filter(|o| !o.held && z.contains(o.position))
        .map(|o| o.symbol.clone())
        .collect()
}

/// The value of the equation in slots 1–3, if they hold one.
pub fn equation(truth: &SimTruth) -> Option<i64> {
    let s: Vec<Vec<String>> = (1..=3)
        .map(|k| symbol_in(truth, &format!("slot {k}")))
        .collect();
    let (a, op, b) = (s[0].first()?, s[1].first()?, s[2].first()?);
    let (a, b): (i64, i64) = (a.parse().ok()?, b.parse().ok()?);
    match op.as_str() {
        "+" => Some(a + b),
        "-" => Some(a - b),
        _ => None,
    }
}
