//! The `ace` binary: the command line with every built-in backend.

fn main() -> std::process::ExitCode {
    ace_cli::run_with(|_| {})
}
