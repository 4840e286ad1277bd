//! The workspace's cross-crate end-to-end tests live beside this file (`sim_e2e.rs`,
//! `sim_loop.rs`, `sim_verify_truth.rs`, `rules_engine.rs`): a stack file parsed, validated and
//! built by the registry, run by the engine over the MuJoCo world or the testkit's fake one,
//! journaled, resumed, and judged by the simulator's ground truth. Per-crate tests stay in each
//! crate's `tests/`; the tests that drive the `ace` binary are in `ace-cli/tests/`.
