//! custom-backend's `colour-cubes` grounder and `reach-ik` policy as a dynamic plugin:
//!
//! ```toml
//! [plugins]
//! libraries = ["path/to/libace_example_plugin.so"]
//! ```
//!
//! No `unsafe` here: `export_plugin!` writes the metadata static and the panic-catching
//! registration entry point.
#![forbid(unsafe_code)]

use ace_core::plugin::PluginRegistrar;
use custom_backend::{ColourCubesConfig, ColourCubesGrounder, ReachIkConfig, ReachIkPolicy};

fn register(r: &mut PluginRegistrar<'_>) -> ace_core::Result<()> {
    r.grounder("colour-cubes", |cfg: ColourCubesConfig, _ctx| {
        Ok(Box::new(ColourCubesGrounder::new(cfg)?))
    });
    r.policy("reach-ik", |cfg: ReachIkConfig, _ctx| {
        Ok(Box::new(ReachIkPolicy::new(cfg)?))
    });
    tracing::info!("ace-example-plugin registered colour-cubes and reach-ik");
    Ok(())
}

ace_core::export_plugin!(register);
