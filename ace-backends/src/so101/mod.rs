//! `[arm] kind = "so101"`: a real SO-101 over a Feetech STS3215 serial bus.

pub mod control_table;
pub mod protocol;

use ace_core::Registry;

/// Registers `[arm] kind = "so101"`.
pub fn register(registry: &mut Registry) {
    let _ = registry;
}
