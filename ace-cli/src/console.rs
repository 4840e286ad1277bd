//! The verification console from the command line: `ace run --ui` serves it for a live run,
//! `ace ui <run-dir>` on a finished or killed one.

use std::process::ExitCode;

use ace_console::{Console, ServeOptions, Served, WebConfig};
use anyhow::Context;

use crate::cli::ServeArgs;

/// Where to serve: the flags, else `[approval]`'s keys when its kind is `web`, else loopback
/// on any free port.
pub(crate) fn options(
    approval: Option<&toml::Table>,
    args: &ServeArgs,
) -> anyhow::Result<ServeOptions> {
    let web: WebConfig = match approval {
        Some(keys) => keys
            .clone()
            .try_into()
            .context("[approval] kind = \"web\" keys (bind, port, allow_remote)")?,
        None => WebConfig::default(),
    };
    let bind = match args.ui_bind {
        Some(ip) => ip,
        None => web
            .bind
            .parse()
            .with_context(|| format!("[approval] bind = \"{}\" is not an IP address", web.bind))?,
    };
    Ok(ServeOptions {
        bind,
        port: args.ui_port.unwrap_or(web.port),
        allow_remote: args.ui_allow_remote || web.allow_remote,
    })
}

/// Serves `console` and says where, on stderr when stdout is kept for JSON.
pub(crate) async fn serve(
    console: &Console,
    opts: ServeOptions,
    to_stderr: bool,
) -> anyhow::Result<Served> {
    let remote = !opts.bind.is_loopback();
    let served = console.serve(opts).await?;
    let line = format!(
        "console    {}  (open it in a browser; the token in it is the key)",
        served.url
    );
    if to_stderr {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
    if remote {
        eprintln!(
            "warning: the console is reachable from other machines on {}; whoever learns the URL can approve masks and move the arm, and plain HTTP carries the token readably",
            served.addr
        );
    }
    Ok(served)
}

/// `ace ui <run-dir>`: serves the run's record until interrupted.
pub(crate) async fn look_back(
    run_dir: &std::path::Path,
    args: &ServeArgs,
) -> anyhow::Result<ExitCode> {
    let console = Console::look_back(run_dir)
        .await
        .map_err(anyhow::Error::msg)?;
    let served = serve(&console, options(None, args)?, false).await?;
    let stop = std::sync::Arc::new(tokio::sync::Notify::new());
    let on_signal = stop.clone();
    let _caught = crate::signals::watch(move |_, _| on_signal.notify_one())
        .context("cannot install the signal handlers")?;
    stop.notified().await;
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), served.shutdown()).await;
    Ok(ExitCode::SUCCESS)
}
