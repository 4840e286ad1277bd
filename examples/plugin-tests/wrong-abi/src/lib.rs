//! A plugin that claims a future ABI version; the host must refuse it after reading only the
//! first field, and never call its entry point.

use ace_core::plugin::{PluginMetadata, RawRegistrar};

/// Metadata with ABI version 999.
#[unsafe(no_mangle)]
pub static ACE_PLUGIN_METADATA: PluginMetadata = PluginMetadata {
    abi_version: 999,
    ..PluginMetadata::current("ace-plugin-test-wrong-abi\0", "0.1.0\0")
};

/// Must never run: the host refuses the metadata first.
///
/// # Safety
/// None needed; it aborts.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ace_plugin_register(_: *mut RawRegistrar) -> u32 {
    eprintln!("wrong-abi: ace_plugin_register was called; the host should have refused");
    std::process::abort()
}
