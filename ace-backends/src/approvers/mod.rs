//! `[approval] kind = "terminal"`: a person at the terminal verifies every mask.

mod terminal;

use ace_core::Registry;

pub use terminal::{TerminalApprover, TerminalConfig, parse_answer};

/// Registers the terminal approver.
pub fn register(registry: &mut Registry) {
    registry.approver("terminal", |cfg: TerminalConfig, ctx| {
        Ok(Box::new(TerminalApprover::new(TerminalConfig {
            overlay_dir: ctx.resolve(&cfg.overlay_dir),
        })))
    });
}
