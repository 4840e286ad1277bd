//! A plugin built against "another" ace-core version; the host must refuse it and never call
//! its entry point.

use ace_core::plugin::{PluginMetadata, RawRegistrar};

/// Metadata naming ace-core 0.0.1-other.
#[unsafe(no_mangle)]
pub static ACE_PLUGIN_METADATA: PluginMetadata = PluginMetadata {
    ace_core_version: c"0.0.1-other".as_ptr(),
    ..PluginMetadata::current("ace-plugin-test-wrong-version\0", "0.1.0\0")
};

/// Must never run: the host refuses the metadata first.
///
/// # Safety
/// None needed; it aborts.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ace_plugin_register(_: *mut RawRegistrar) -> u32 {
    eprintln!("wrong-version: ace_plugin_register was called; the host should have refused");
    std::process::abort()
}
