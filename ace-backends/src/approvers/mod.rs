//! `[approval] kind = "terminal"`: a person at the terminal verifies every mask.

mod terminal;

use ace_core::Registry;

pub use terminal::{MessageSlot, TerminalApprover, TerminalConfig, parse_answer};

/// Registers the terminal approver.
pub fn register(registry: &mut Registry) {
    registry.approver("terminal", |cfg: TerminalConfig, ctx| {
        Ok(Box::new(TerminalApprover::new(TerminalConfig {
            overlay_dir: ctx.resolve(&cfg.overlay_dir),
        })))
    });
}

/// Registers the terminal approver with messages at a review going to the engine `slot` will
/// hold (`m <text>`).
pub fn register_with_messages(registry: &mut Registry, slot: MessageSlot) {
    registry.approver("terminal", move |cfg: TerminalConfig, ctx| {
        Ok(Box::new(
            TerminalApprover::new(TerminalConfig {
                overlay_dir: ctx.resolve(&cfg.overlay_dir),
            })
            .with_messages(slot.clone()),
        ))
    });
}
