//! A plugin "built by another compiler": the registration behind the C entry point passes Rust
//! types, whose layout only the same toolchain guarantees, so the host must refuse it and never
//! call its entry point.

use ace_core::plugin::{PluginMetadata, RawRegistrar};

/// Metadata naming another rustc.
#[unsafe(no_mangle)]
pub static ACE_PLUGIN_METADATA: PluginMetadata = PluginMetadata {
    rustc_version: c"rustc 0.0.0-other (another toolchain)".as_ptr(),
    ..PluginMetadata::current("ace-plugin-test-wrong-toolchain\0", "0.1.0\0")
};

/// Must never run: the host refuses the metadata first.
///
/// # Safety
/// None needed; it aborts.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ace_plugin_register(_: *mut RawRegistrar) -> u32 {
    eprintln!("wrong-toolchain: ace_plugin_register was called; the host should have refused");
    std::process::abort()
}
