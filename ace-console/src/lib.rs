//! The verification console: a local web page, served by the program that runs the engine,
//! where a person sees the proposed mask over the camera view, approves, rejects with feedback
//! or corrects it by clicking (or painting), talks to the planner, and pauses or stops the arm.
//!
//! - [`Console`] holds what the page shows: every engine [`Event`](ace_core::Event), snapshots
//!   of the workflow and dialogue from the task's journal, and the reviews waiting for a person.
//! - [`WebApprover`] is the [`Approver`](ace_core::Approver) that puts a proposal on the page
//!   and waits for the first answer from any open tab (`[approval] kind = "web"`).
//! - [`Console::serve`] binds the page: loopback by default, every request carrying the
//!   session's random token, the `Host` (and, for changes, the `Origin`) checked against DNS
//!   rebinding, no state change by `GET`. See `docs/console.md` for the security model.
//! - [`Console::look_back`] opens the same page on a finished or killed run directory.
//!
//! The page (plain HTML, CSS and JavaScript) is embedded in the binary and fetches nothing from
//! outside; updates reach it by server-sent events.

#![deny(missing_docs)]

mod approver;
mod assets;
mod guard;
mod hub;
mod look_back;
mod server;

pub use approver::{WebApprover, WebConfig};
pub use hub::{Console, MarkView, Message, Push, ReviewView};
pub use look_back::EVENTS_FILE;
pub use server::{ServeError, ServeOptions, Served};

/// Registers `[approval] kind = "web"` with a console of its own (for checking stack files;
/// a program that serves the console registers its own [`Console`] with
/// [`register_with`]).
pub fn register(registry: &mut ace_core::Registry) {
    register_with(registry, Console::new());
}

/// Registers `[approval] kind = "web"` so that the approver it builds puts its reviews on
/// `console`.
pub fn register_with(registry: &mut ace_core::Registry, console: Console) {
    registry.approver("web", move |_cfg: WebConfig, _ctx| {
        Ok(Box::new(WebApprover::new(console.clone())))
    });
}
