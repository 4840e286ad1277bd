//! `[grounder] kind = "tabletop"` (in progress, #15): perception from the camera's pixels alone.
//! Object proposals come from depth against the calibrated table plane ([`proposals`]); nothing
//! here reads the simulator.

pub mod proposals;
