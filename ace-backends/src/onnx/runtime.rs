//! The one ONNX Runtime of the process: which library is loaded, and the `ort` environment.
//!
//! `ort` (feature `load-dynamic`) opens `libonnxruntime` at run time and allows one environment
//! per process, so every ONNX backend shares the [`Runtime`] that [`runtime`] creates on first
//! use. The library is, in order: the backend config's `runtime_library`, the environment
//! variable `ORT_DYLIB_PATH`, or the `ORT_DYLIB_PATH` this crate was compiled with (the
//! workspace's `.cargo/config.toml` points it at what `cargo xtask setup` installs).
//!
//! `ort` panics when it cannot load the library; here the file is checked first and the load
//! runs under `catch_unwind`, so a missing or broken library is an [`Error`], never a panic,
//! and a failed attempt leaves nothing behind (a later call with a good path still works).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use ace_core::{Error, Result};

/// The environment variable naming the ONNX Runtime library.
pub const DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// How to get the library when none is found.
const HOW_TO_INSTALL: &str = "run `cargo xtask setup` (or tools/setup-onnxruntime.sh), set ORT_DYLIB_PATH to libonnxruntime.so, or set `runtime_library` in the backend's config";

/// The loaded ONNX Runtime: the library's path and the process's `ort` environment.
#[derive(Debug)]
pub struct Runtime {
    library: PathBuf,
    environment: ort::environment::Environment,
}

impl Runtime {
    /// The library file the runtime was loaded from.
    pub fn library(&self) -> &Path {
        &self.library
    }

    /// The `ort` environment sessions are created in.
    pub fn environment(&self) -> &ort::environment::Environment {
        &self.environment
    }
}

static RUNTIME: Mutex<Option<Arc<Runtime>>> = Mutex::new(None);

/// Where a candidate library path came from (for error messages).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    Config,
    Env,
    Compiled,
}

impl Source {
    fn describe(self) -> &'static str {
        match self {
            Source::Config => "the config's `runtime_library`",
            Source::Env => "the environment variable ORT_DYLIB_PATH",
            Source::Compiled => "ORT_DYLIB_PATH at build time",
        }
    }
}

/// The library to load: `configured`, else `$ORT_DYLIB_PATH`, else the compile-time path.
fn choose(configured: Option<&Path>) -> Result<(PathBuf, Source)> {
    if let Some(p) = configured {
        return Ok((p.to_path_buf(), Source::Config));
    }
    if let Some(p) = std::env::var_os(DYLIB_ENV).filter(|p| !p.is_empty()) {
        return Ok((PathBuf::from(p), Source::Env));
    }
    if let Some(p) = option_env!("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok((PathBuf::from(p), Source::Compiled));
    }
    Err(Error::config(format!(
        "no ONNX Runtime library is configured: {HOW_TO_INSTALL}"
    ))
    .with_operation("onnx runtime"))
}

/// The process's ONNX Runtime, loaded on first use (see the module docs for the search order).
///
/// `configured` is a backend's `runtime_library`. It must exist even when the runtime is
/// already loaded, and then it must be the same file: one process loads one library.
///
/// # Errors
/// [`ace_core::ErrorKind::ConfigInvalid`] naming the path tried when the library is missing,
/// cannot be loaded, is too old, or differs from the one already loaded.
pub fn runtime(configured: Option<&Path>) -> Result<Arc<Runtime>> {
    let (path, source) = choose(configured)?;
    check_file(&path, source)?;
    let mut slot = RUNTIME.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(rt) = slot.as_ref() {
        if source == Source::Config && !same_file(&path, &rt.library) {
            return Err(Error::config(format!(
                "ONNX Runtime is already loaded from `{}`; one process can load one library, and `runtime_library` names `{}`",
                rt.library.display(),
                path.display()
            ))
            .with_operation("onnx runtime"));
        }
        return Ok(rt.clone());
    }
    let rt = Arc::new(load(&path, source)?);
    tracing::info!(library = %path.display(), "loaded ONNX Runtime");
    *slot = Some(rt.clone());
    Ok(rt)
}

/// The runtime if one is loaded already (nothing is loaded by this call).
pub fn loaded() -> Option<Arc<Runtime>> {
    RUNTIME.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

fn check_file(path: &Path, source: Source) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(Error::config(format!(
            "the ONNX Runtime library `{}` (from {}) is not a file; {HOW_TO_INSTALL}",
            path.display(),
            source.describe()
        ))
        .with_operation("onnx runtime")),
        Err(e) => Err(Error::config(format!(
            "the ONNX Runtime library `{}` (from {}) cannot be read ({e}); {HOW_TO_INSTALL}",
            path.display(),
            source.describe()
        ))
        .with_operation("onnx runtime")),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

fn load(path: &Path, source: Source) -> Result<Runtime> {
    let fail = |what: String| {
        Error::config(format!(
            "cannot load the ONNX Runtime library `{}` (from {}): {what}; {HOW_TO_INSTALL}",
            path.display(),
            source.describe()
        ))
        .with_operation("onnx runtime")
    };
    let attempt = catch_unwind(AssertUnwindSafe(|| {
        ort::init_from(path)
            .map_err(|e| e.to_string())?
            .with_name("ace")
            .with_telemetry(false)
            .build()
            .map_err(|e| e.to_string())
    }));
    match attempt {
        Ok(Ok(environment)) => Ok(Runtime {
            library: path.to_path_buf(),
            environment,
        }),
        Ok(Err(e)) => Err(fail(e)),
        Err(panic) => Err(fail(ace_core::spawn::panic_message(&*panic))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_configured_library_names_the_path_and_the_fix() {
        let e = runtime(Some(Path::new("/nonexistent/ace/libonnxruntime.so"))).unwrap_err();
        let s = e.to_string();
        assert_eq!(e.kind(), ace_core::ErrorKind::ConfigInvalid);
        assert!(s.contains("/nonexistent/ace/libonnxruntime.so"), "{s}");
        assert!(s.contains("runtime_library"), "{s}");
        assert!(s.contains("cargo xtask setup"), "{s}");
    }

    #[test]
    fn a_configured_path_wins_over_the_environment() {
        let (p, s) = choose(Some(Path::new("/x/lib.so"))).unwrap();
        assert_eq!((p.as_path(), s), (Path::new("/x/lib.so"), Source::Config));
    }
}
