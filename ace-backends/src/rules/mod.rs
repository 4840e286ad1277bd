//! `[planner] kind = "rules"`: the built-in planner for the paper's two task families.

use ace_core::Registry;

/// Registers `[planner] kind = "rules"`.
pub fn register(registry: &mut Registry) {
    let _ = registry;
}
