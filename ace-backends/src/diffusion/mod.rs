//! `[policy] kind = "diffusion"`: LeRobot 0.6 Diffusion Policy checkpoints in candle.
//!
//! A directory saved by LeRobot (`config.json`, `model.safetensors`, the pre- and
//! post-processor files) loads unchanged and runs what LeRobot's `modeling_diffusion.py`
//! runs: per camera a ResNet18 (BatchNorm or GroupNorm) + SpatialSoftmax + Linear encoder,
//! global conditioning over `n_obs_steps`, the FiLM-conditioned 1-D UNet, DDPM or DDIM
//! sampling, the observation queue (the first observation repeated) and the action queue.
//! Parity with LeRobot itself is tested on checkpoints made by
//! `tools/lerobot/make_diffusion_fixtures.py` (see `tests/diffusion_parity.rs`).

pub mod config;
pub mod conv1d;
pub mod conv2d;
pub mod encoder;
pub mod fixtures;
mod networks;
pub mod normalize;
#[cfg(feature = "onnx")]
mod onnx_networks;
pub mod policy;
pub mod resize;
pub mod resnet;
pub mod safetensors_header;
pub mod scheduler;
pub mod unet;
mod va;

use ace_core::Registry;

pub use config::{DiffusionConfig, SchedulerKind};
pub use networks::{Engine, OnnxEngine};
#[cfg(feature = "onnx")]
pub use onnx_networks::EXPORT_FORMAT;
pub use policy::{DiffusionPolicy, LoadOptions, Noise, Observation};
pub use va::{DiffusionVaConfig, DiffusionVaPolicy, EngineName, parse_device};

/// Registers `[policy] kind = "diffusion"`.
pub fn register(registry: &mut Registry) {
    registry.policy("diffusion", |cfg: DiffusionVaConfig, ctx| {
        Ok(Box::new(DiffusionVaPolicy::new(cfg, ctx)?))
    });
}
