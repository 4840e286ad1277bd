//! The `ace` command line, and [`run_with`] for labs that build their own `ace` binary with
//! extra backends:
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     ace_cli::run_with(|registry| {
//!         // registry.grounder("my-sam", |cfg: MyConfig, ctx| Ok(Box::new(MySam::new(cfg)?)));
//!         let _ = registry;
//!     })
//! }
//! ```
#![deny(missing_docs)]

#[cfg(feature = "so101")]
mod approval;
mod arm;
pub mod bench;
mod camera;
mod cli;
mod console;
mod doctor;
#[cfg(feature = "sim")]
mod eval;
mod events;
mod features;
#[cfg(feature = "remote")]
mod perception;
pub mod plugins;
#[cfg(feature = "candle")]
mod policy;
mod print;
#[cfg(feature = "record")]
mod record;
#[cfg(all(feature = "record", feature = "so101"))]
mod record_noise;
mod record_teleop;
mod render;
mod run;
mod signals;

use std::process::ExitCode;

use ace_core::Registry;

pub use cli::Cli;

/// `docs/custom-backends.md`, whose code blocks are compiled as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../docs/custom-backends.md")]
pub struct CustomBackendsDoc;

/// The registry of everything this build of `ace` knows: ace-core's own kinds and the enabled
/// cargo features of ace-backends.
pub fn builtin_registry() -> Registry {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    ace_console::register(&mut r);
    r
}

/// Runs the `ace` command line with the built-in backends plus whatever `register` adds.
pub fn run_with(register: impl FnOnce(&mut Registry)) -> ExitCode {
    use clap::Parser;
    // `ace … | head` must end quietly: the default SIGPIPE action ends the process when the
    // reader goes away, instead of Rust's ignored SIGPIPE turning every later print into a
    // panic.
    // SAFETY: setting a signal's disposition to the default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    init_tracing(cli.verbose);
    let mut registry = builtin_registry();
    register(&mut registry);
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(2);
        }
    };
    match rt.block_on(cli::dispatch(cli, registry)) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", sentence(&e));
            ExitCode::from(2)
        }
    }
}

/// An error chain as one sentence for a person: each cause once, ace's own errors by their
/// message and context (their kind is for programs, their source is the next cause), and a
/// cause already said by the one before it (an OS error a message quoted) left out.
pub(crate) fn sentence(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = match cause.downcast_ref::<ace_core::Error>() {
            Some(ace) => {
                let mut t = ace.message().to_string();
                let ctx: Vec<String> = ace
                    .context()
                    .iter()
                    .map(|(k, v)| format!("{k}: {v}"))
                    .collect();
                if !ctx.is_empty() {
                    t.push_str(&format!(" ({})", ctx.join(", ")));
                }
                t
            }
            None => cause.to_string(),
        };
        let said = parts.last().is_some_and(|p: &String| p.contains(&text));
        if !text.is_empty() && !said {
            parts.push(text);
        }
    }
    parts.join(": ")
}

fn init_tracing(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info,ace_core=debug",
        _ => "debug",
    };
    // `ACE_LOG`, else the `RUST_LOG` Rust users expect, else the verbosity's default.
    let filter = tracing_subscriber::EnvFilter::try_from_env("ACE_LOG")
        .or_else(|_| tracing_subscriber::EnvFilter::try_from_default_env())
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // Colours only for a person at a terminal: escape codes in a pipe or a log file are noise.
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr())
        && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .try_init();
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_error_is_one_sentence_with_the_os_error_said_once() {
        let io = std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            "Permission denied (os error 13)",
        );
        let ace = ace_core::Error::backend("cannot create runs/x").with_source(io);
        let e = anyhow::Error::new(ace).context("cannot start the task");
        let s = super::sentence(&e);
        assert_eq!(
            s,
            "cannot start the task: cannot create runs/x: Permission denied (os error 13)"
        );
        assert_eq!(s.matches("os error 13").count(), 1);
        assert!(!s.contains("backend"), "the kind is for programs: {s}");
    }
}
