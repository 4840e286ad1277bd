//! custom-backend's `colour-cubes` grounder and `reach-ik` policy as a dynamic plugin:
//!
//! ```toml
//! [plugins]
//! libraries = ["path/to/libace_example_plugin.so"]
//! ```
//!
//! The plugin exports the very function the static build (`custom-backend`'s `main.rs`) calls:
//! kinds are registered once. No `unsafe` here: `export_plugin!` writes the metadata static and
//! the registration entry point, which catches panics and guards every factory and backend
//! registered.
#![forbid(unsafe_code)]

ace_core::export_plugin!(custom_backend::register);
