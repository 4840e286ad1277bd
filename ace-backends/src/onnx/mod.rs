//! ONNX Runtime backends: `[policy] kind = "onnx"` (a mask-conditioned policy exported to
//! ONNX) and `[grounder] kind = "onnx-sam"` (a SAM-family point-prompt segmenter).
//!
//! ONNX Runtime is loaded at run time (crate `ort`, feature `load-dynamic`) from the PyPI
//! wheel's `libonnxruntime.so`, which `cargo xtask setup` installs (tools/setup-onnxruntime.sh);
//! see [`runtime`] for where it is looked for. Building a backend does no I/O: the runtime and
//! the models load when the engine connects the stack (`Grounder::connect`; the policy on first use or with `load()`), on a blocking thread, and every inference
//! runs there too. Errors name the file and, for a model without the configured input or
//! output, list what the model has. See docs/onnx.md.

pub(crate) mod frame_key;
pub mod model;
mod policy;
pub mod runtime;
mod sam;
pub mod sam_crop_check;
pub mod sam_geometry;
pub mod sam_resize;

use ace_core::{Error, Registry, Result};

pub use policy::{OnnxPolicy, OnnxPolicyConfig};
pub use sam::{MaskSelection, OnnxSamConfig, OnnxSamGrounder, SAM_PIXEL_MEAN, SAM_PIXEL_STD};

/// Registers `[policy] kind = "onnx"` and `[grounder] kind = "onnx-sam"`.
pub fn register(registry: &mut Registry) {
    registry.policy("onnx", |mut cfg: OnnxPolicyConfig, ctx| {
        cfg.model = ctx.resolve(&cfg.model);
        cfg.runtime_library = cfg.runtime_library.map(|p| ctx.resolve(p));
        Ok(Box::new(OnnxPolicy::new(cfg)?))
    });
    registry.grounder("onnx-sam", |mut cfg: OnnxSamConfig, ctx| {
        cfg.encoder = ctx.resolve(&cfg.encoder);
        cfg.decoder = ctx.resolve(&cfg.decoder);
        cfg.runtime_library = cfg.runtime_library.map(|p| ctx.resolve(p));
        Ok(Box::new(OnnxSamGrounder::new(cfg)?))
    });
}

/// Runs `f` on tokio's blocking pool (model loading and inference block for milliseconds to
/// seconds); a panic inside becomes a backend error.
pub(crate) async fn blocking<T, F>(what: &'static str, f: F) -> Result<T>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    tokio::task::spawn_blocking(f).await.map_err(|e| {
        let why = if e.is_panic() {
            ace_core::spawn::panic_message(&*e.into_panic())
        } else {
            "the task was cancelled".to_string()
        };
        Error::backend(format!("{what}: inference failed: {why}"))
    })
}
