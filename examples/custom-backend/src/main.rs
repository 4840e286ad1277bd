//! The lab's own `ace`: every built-in backend plus this package's, e.g.
//!
//! ```sh
//! cargo run --manifest-path examples/Cargo.toml -p custom-backend --release -- \
//!     run --config examples/custom-backend/configs/colour-cubes.toml \
//!     "put the cubes smaller than 4 on the left and the others on the right"
//! ```

fn main() -> std::process::ExitCode {
    ace_cli::run_with(custom_backend::register)
}
