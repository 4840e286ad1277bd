//! A shared library that is not an ACE plugin: it exports a function but no metadata.

/// Something to export.
#[unsafe(no_mangle)]
pub extern "C" fn not_an_ace_plugin() -> u32 {
    7
}
