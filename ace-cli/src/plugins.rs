//! The plugin host: loads `[plugins] libraries = [...]` with libloading, checks each library's
//! metadata against this build, runs its registration into a scratch registry and merges that
//! into the real one only when every library succeeded. Libraries are never unloaded.
//!
//! The ABI itself (metadata layout, the checks, the export macro) is `ace_core::plugin`.

use std::path::{Path, PathBuf};

use ace_core::plugin::{
    self, METADATA_SYMBOL, PluginInfo, PluginMetadata, REGISTER_SYMBOL, RawRegistrar, RegisterFn,
};
use ace_core::{Registry, Slot, StackConfig};

/// A library that loaded: where, what it says it is, and the kinds it adds per slot.
#[derive(Debug, Clone)]
pub struct LoadedPlugin {
    /// The resolved path.
    pub path: PathBuf,
    /// Its metadata.
    pub info: PluginInfo,
    /// Kinds it registered, per slot (only slots with any).
    pub kinds: Vec<(Slot, Vec<String>)>,
}

/// Why a library was refused.
#[derive(Debug)]
pub struct Refusal {
    /// The resolved path.
    pub path: PathBuf,
    /// The reason, for people.
    pub reason: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "plugin {} refused: {}", self.path.display(), self.reason)
    }
}

impl std::error::Error for Refusal {}

/// Loads, checks and registers one library into a fresh scratch registry.
pub fn open(path: &Path) -> Result<(LoadedPlugin, Registry), Refusal> {
    let refuse = |reason: String| Refusal {
        path: path.to_path_buf(),
        reason,
    };
    if !path.is_file() {
        return Err(refuse(format!(
            "no such file (paths in [plugins] libraries are relative to the config file; build the plugin with `cargo build` and point at its {}ace_… {} file)",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        )));
    }
    // SAFETY: loading runs the library's ELF/Mach-O initialisers. ACE plugins are Rust cdylibs,
    // which have none unless a dependency adds one; loading is the one step taken on trust
    // (see docs/custom-backends.md). The library is never unloaded (forgotten below), so every
    // pointer into it stays valid for the life of the process.
    let lib = unsafe { libloading::Library::new(path) }
        .map_err(|e| refuse(format!("cannot load the library: {e}")))?;
    let lib = Box::leak(Box::new(lib));
    // SAFETY: the symbol, if present, is the `PluginMetadata` static that `export_plugin!`
    // writes; we only take its address here.
    let meta: *const PluginMetadata = unsafe {
        lib.get::<*const PluginMetadata>(METADATA_SYMBOL.as_bytes())
            .map(|s| *s)
            .map_err(|_| {
                refuse(format!(
                    "not an ACE plugin: it exports no `{METADATA_SYMBOL}` symbol (write `ace_core::export_plugin!(register);` in the plugin)"
                ))
            })?
    };
    if meta.is_null() {
        return Err(refuse(format!("`{METADATA_SYMBOL}` is null")));
    }
    // SAFETY: every ABI version keeps `abi_version: u32` as the first field of a repr(C) struct,
    // so reading the first u32 is valid whatever version wrote it.
    let abi = unsafe { *meta.cast::<u32>() };
    if abi != plugin::ABI_VERSION {
        return Err(refuse(format!(
            "plugin ABI version {abi}, but this ace speaks {}; rebuild the plugin against this ace-core",
            plugin::ABI_VERSION
        )));
    }
    // SAFETY: the ABI version matches, so the static has this layout and its strings are
    // NUL-terminated literals.
    let info = unsafe { (*meta).decode() };
    plugin::check(&info).map_err(|e| refuse(e.to_string()))?;
    // SAFETY: the metadata matched: the symbol is the `RegisterFn` that `export_plugin!` writes.
    let register: RegisterFn = unsafe {
        lib.get::<RegisterFn>(REGISTER_SYMBOL.as_bytes())
            .map(|s| *s)
            .map_err(|_| {
                refuse(format!(
                    "it has metadata but no `{REGISTER_SYMBOL}` entry point"
                ))
            })?
    };
    let mut raw = RawRegistrar::new(tracing::dispatcher::get_default(|d| d.clone()));
    // SAFETY: the plugin was built by the same compiler against the same ace-core (checked), and
    // `raw` is a live registrar for the duration of the call. The entry point catches panics.
    let status = unsafe { register(&mut raw) };
    let message = raw.message().map(str::to_string);
    match status {
        plugin::STATUS_OK => {}
        plugin::STATUS_PANIC => {
            return Err(refuse(format!(
                "its registration panicked: {}; nothing it registered was kept",
                message.unwrap_or_default()
            )));
        }
        plugin::STATUS_ERROR => {
            return Err(refuse(format!(
                "its registration failed: {}; nothing it registered was kept",
                message.unwrap_or_default()
            )));
        }
        other => return Err(refuse(format!("its registration returned status {other}"))),
    }
    let registry = raw.into_registry();
    let kinds = Slot::ALL
        .iter()
        .map(|&s| (s, registry.kinds(s)))
        .filter(|(_, k)| !k.is_empty())
        .collect();
    Ok((
        LoadedPlugin {
            path: path.to_path_buf(),
            info,
            kinds,
        },
        registry,
    ))
}

/// The libraries a stack file names, resolved against its directory.
pub fn libraries(cfg: &StackConfig) -> Vec<PathBuf> {
    cfg.plugins
        .libraries
        .iter()
        .map(|p| cfg.resolve(p))
        .collect()
}

/// Loads every library of `[plugins]` into `registry`: all or nothing. The first refusal (or a
/// kind that clashes with one already registered) is the error and `registry` is unchanged.
pub fn load(cfg: &StackConfig, registry: &mut Registry) -> anyhow::Result<Vec<LoadedPlugin>> {
    let mut loaded = Vec::new();
    let mut scratch = Registry::empty();
    for path in libraries(cfg) {
        let (p, r) = open(&path).map_err(|e| anyhow::anyhow!("{}: {e}", cfg.source))?;
        scratch.merge(r).map_err(|e| {
            anyhow::anyhow!("{}: plugin {} refused: {e}", cfg.source, path.display())
        })?;
        loaded.push(p);
    }
    // Check the clash against the host's kinds before moving anything.
    if let Some((slot, k)) = registry.clash(&scratch) {
        let who = loaded
            .iter()
            .find(|p| p.kinds.iter().any(|(s, ks)| *s == slot && ks.contains(&k)))
            .map(|p| p.path.display().to_string())
            .unwrap_or_default();
        anyhow::bail!(
            "{}: plugin {who} refused: [{slot}] kind \"{k}\" is already registered; a plugin may add kinds, not replace them",
            cfg.source
        );
    }
    registry.merge(scratch)?;
    for p in &loaded {
        tracing::info!(
            path = %p.path.display(),
            plugin = %p.info.name,
            version = %p.info.version,
            ace_core = %p.info.ace_core_version,
            rustc = %p.info.rustc_version,
            target = %p.info.target,
            "loaded plugin"
        );
    }
    Ok(loaded)
}

/// `ace plugins list`: what each library provides, or why it was refused. Returns whether all
/// loaded.
pub(crate) fn list(cfg: &StackConfig) -> bool {
    let libs = libraries(cfg);
    if libs.is_empty() {
        println!("{}: no [plugins] libraries", cfg.source);
        return true;
    }
    let mut ok = true;
    for path in libs {
        match open(&path) {
            Ok((p, _)) => {
                println!("{}", path.display());
                println!(
                    "  plugin   {} {} (ace-core {}, {}, {}, {})",
                    p.info.name,
                    p.info.version,
                    p.info.ace_core_version,
                    p.info.rustc_version,
                    p.info.target,
                    p.info.features
                );
                if p.kinds.is_empty() {
                    println!("  kinds    none");
                }
                for (slot, kinds) in &p.kinds {
                    println!("  [{slot}] {}", kinds.join(", "));
                }
            }
            Err(e) => {
                ok = false;
                println!("{}", path.display());
                println!("  refused  {}", e.reason);
            }
        }
    }
    ok
}
