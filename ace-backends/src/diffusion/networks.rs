//! The two networks of a Diffusion Policy — the per-camera observation encoders and the
//! denoising UNet — and the engine that runs them: candle on `model.safetensors`, or ONNX
//! Runtime on an export of the same checkpoint (`tools/lerobot/export_diffusion_onnx.py`).
//!
//! Everything around them (normalisers, queues, the scheduler, the noise) is the same code for
//! both engines, so they can differ only in the networks' arithmetic.

use std::path::PathBuf;

use ace_core::Result;
use candle_core::Tensor;

use super::encoder::RgbEncoder;
use super::policy::tensor_err;
use super::unet::Unet1d;

/// Which engine runs the networks.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Engine {
    /// candle on the checkpoint's `model.safetensors` (pure Rust; CPU, CUDA or Metal).
    #[default]
    Candle,
    /// ONNX Runtime on the export written by `tools/lerobot/export_diffusion_onnx.py` (needs
    /// the `onnx` feature; CPU).
    Onnx(OnnxEngine),
}

impl Engine {
    /// `"candle"` or `"onnx"`.
    pub fn name(&self) -> &'static str {
        match self {
            Engine::Candle => "candle",
            Engine::Onnx(_) => "onnx",
        }
    }
}

/// Where the ONNX export is and how ONNX Runtime runs it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OnnxEngine {
    /// The export's directory (default: `onnx/` inside the checkpoint).
    pub dir: Option<PathBuf>,
    /// Intra-op threads per session, 0 = ONNX Runtime's default (one per core).
    pub threads: usize,
    /// The ONNX Runtime library (default: as for every ONNX backend, see `onnx::runtime`).
    pub runtime_library: Option<PathBuf>,
}

/// The loaded networks.
#[derive(Debug)]
pub(crate) enum Networks {
    /// candle modules; one encoder per camera, or one shared by all.
    Candle {
        /// Per camera, or one shared.
        encoders: Vec<RgbEncoder>,
        /// The denoiser.
        unet: Unet1d,
    },
    /// ONNX Runtime sessions.
    #[cfg(feature = "onnx")]
    Onnx(super::onnx_networks::OnnxNetworks),
}

impl Networks {
    /// Camera `cam`'s normalised images (N, 3, H, W) → features (N, 2K).
    pub(crate) fn encode(&self, cam: usize, images: &Tensor) -> Result<Tensor> {
        match self {
            Networks::Candle { encoders, .. } => encoders[cam.min(encoders.len() - 1)]
                .forward(images)
                .map_err(tensor_err("encoding observations")),
            #[cfg(feature = "onnx")]
            Networks::Onnx(n) => n.encode(cam, images),
        }
    }

    /// One denoising prediction: `sample` (1, T, A) at timestep `t`, given the global
    /// conditioning → (1, T, A).
    pub(crate) fn denoise(&self, sample: &Tensor, t: usize, cond: &Tensor) -> Result<Tensor> {
        match self {
            Networks::Candle { unet, .. } => unet
                .forward(sample, t, cond)
                .map_err(tensor_err("denoising")),
            #[cfg(feature = "onnx")]
            Networks::Onnx(n) => n.denoise(sample, t, cond),
        }
    }
}
