//! `[policy] kind = "diffusion"`: a LeRobot Diffusion Policy checkpoint as ACE's `VaPolicy`.
//!
//! The goal mask is the image feature named `mask_feature` (the paper's mask-only policy);
//! every other camera feature gets the frame's RGB, resized to the checkpoint's size, so an
//! ordinary RGB checkpoint also runs. Joints go in, and actions come out, in LeRobot's SO-101
//! units (see [`crate::policy_io`]). Each `act` is one inference returning `n_action_steps`
//! actions; the engine runs a prefix of it (receding horizon) and asks again with the new
//! observation, which also enters the observation queue.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ace_core::{
    ActionChunk, BackendInfo, BuildContext, Channels, Error, PolicyInput, Result, VaPolicy,
};
use async_trait::async_trait;
use candle_core::Device;
use serde::Deserialize;

use super::config::SchedulerKind;
use super::networks::{Engine, OnnxEngine};
use super::policy::{DiffusionPolicy, LoadOptions, Observation};
use crate::policy_io::{self, ActionBudget, Units};

/// The `[policy]` table for `kind = "diffusion"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionVaConfig {
    /// LeRobot's `pretrained_model` directory (config.json, model.safetensors, processors);
    /// relative to the config file.
    pub checkpoint: PathBuf,
    /// The image feature that receives the goal mask (replicated to 3 channels, in [0, 1]);
    /// a checkpoint without it is an RGB policy and every camera gets the frame.
    #[serde(default = "default_mask_feature")]
    pub mask_feature: String,
    /// Units of the checkpoint's state and actions.
    #[serde(default)]
    pub units: Units,
    /// Sample with `"DDIM"` or `"DDPM"` instead of the checkpoint's scheduler.
    #[serde(default)]
    pub scheduler: Option<SchedulerKind>,
    /// Denoising steps instead of the checkpoint's (10 with DDIM is the usual CPU choice).
    #[serde(default)]
    pub inference_steps: Option<usize>,
    /// `"cpu"`, `"cuda"`/`"cuda:N"` (candle-core built with `cuda`) or `"metal"`.
    #[serde(default = "default_device")]
    pub device: String,
    /// Seed of the sampler's noise (default: the run's seed).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Actions after which a primitive counts as done (the policy cannot tell by itself).
    #[serde(default = "default_max_actions")]
    pub max_actions: usize,
    /// Time between actions, in milliseconds (the rate the policy was trained at).
    #[serde(default = "default_dt_ms")]
    pub dt_ms: u64,
    /// What runs the networks: `"candle"` (default; `model.safetensors`) or `"onnx"` (ONNX
    /// Runtime on the checkpoint's export by `tools/lerobot/export_diffusion_onnx.py`; needs
    /// the `onnx` feature).
    #[serde(default)]
    pub engine: EngineName,
    /// `engine = "onnx"`: the export's directory (default: `onnx/` in the checkpoint),
    /// relative to the config file.
    #[serde(default)]
    pub onnx_dir: Option<PathBuf>,
    /// `engine = "onnx"`: intra-op threads per session (0 = one per core).
    #[serde(default)]
    pub threads: usize,
    /// `engine = "onnx"`: the ONNX Runtime library (default: as for every ONNX backend).
    #[serde(default)]
    pub runtime_library: Option<PathBuf>,
}

/// The `engine` key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EngineName {
    /// candle.
    #[default]
    Candle,
    /// ONNX Runtime.
    Onnx,
}

fn default_mask_feature() -> String {
    "observation.images.mask".into()
}
fn default_device() -> String {
    "cpu".into()
}
fn default_max_actions() -> usize {
    300
}
fn default_dt_ms() -> u64 {
    33
}

/// Parses a device name.
///
/// # Errors
/// [`ace_core::ErrorKind::ConfigInvalid`] for an unknown name, or a device this build of
/// candle cannot use (e.g. CUDA without candle-core's `cuda` feature).
pub fn parse_device(name: &str) -> Result<Device> {
    let bad = |e: candle_core::Error| {
        Error::config(format!(
            "key `device`: `{name}` is not available in this build: {e}"
        ))
    };
    match name {
        "cpu" => Ok(Device::Cpu),
        "metal" => Device::new_metal(0).map_err(bad),
        n if n == "cuda" || n.starts_with("cuda:") => {
            let ordinal = n
                .strip_prefix("cuda:")
                .map(str::parse)
                .transpose()
                .map_err(|_| {
                    Error::config(format!("key `device`: `{n}`: expected cuda:<ordinal>"))
                })?
                .unwrap_or(0);
            Device::new_cuda(ordinal).map_err(bad)
        }
        other => Err(Error::config(format!(
            "key `device`: `{other}`: expected \"cpu\", \"cuda\", \"cuda:N\" or \"metal\""
        ))),
    }
}

/// The adapter.
#[derive(Debug)]
pub struct DiffusionVaPolicy {
    inner: Arc<Mutex<DiffusionPolicy>>,
    cfg: DiffusionVaConfig,
    budget: ActionBudget,
    reads: Channels,
}

impl DiffusionVaPolicy {
    /// Loads the checkpoint named by `cfg`.
    ///
    /// # Errors
    /// As [`DiffusionPolicy::load`], or a config naming an unknown device.
    pub fn new(mut cfg: DiffusionVaConfig, ctx: &BuildContext) -> Result<Self> {
        cfg.checkpoint = ctx.resolve(&cfg.checkpoint);
        cfg.onnx_dir = cfg.onnx_dir.map(|p| ctx.resolve(p));
        cfg.runtime_library = cfg.runtime_library.map(|p| ctx.resolve(p));
        if cfg.engine == EngineName::Candle
            && (cfg.onnx_dir.is_some() || cfg.threads != 0 || cfg.runtime_library.is_some())
        {
            return Err(Error::config(
                "keys `onnx_dir`, `threads` and `runtime_library` are for engine = \"onnx\"; \
                 this [policy] has engine = \"candle\"",
            ));
        }
        if cfg.dt_ms == 0 || cfg.max_actions == 0 {
            return Err(Error::config(
                "keys `dt_ms` and `max_actions` must be positive",
            ));
        }
        let opts = LoadOptions {
            device: parse_device(&cfg.device)?,
            scheduler: cfg.scheduler,
            inference_steps: cfg.inference_steps,
            seed: cfg.seed.unwrap_or(ctx.seed()),
            engine: match cfg.engine {
                EngineName::Candle => Engine::Candle,
                EngineName::Onnx => Engine::Onnx(OnnxEngine {
                    dir: cfg.onnx_dir.clone(),
                    threads: cfg.threads,
                    runtime_library: cfg.runtime_library.clone(),
                }),
            },
        };
        let policy = DiffusionPolicy::load(&cfg.checkpoint, &opts)?;
        // Colour only when an image feature besides the mask is a camera.
        let reads = if policy
            .image_features()
            .iter()
            .any(|(name, _)| *name != cfg.mask_feature)
        {
            Channels::RGB
        } else {
            Channels::NONE
        };
        Ok(DiffusionVaPolicy {
            inner: Arc::new(Mutex::new(policy)),
            reads,
            budget: ActionBudget::new(Some(cfg.max_actions)),
            cfg,
        })
    }

    fn observation(
        &self,
        policy: &DiffusionPolicy,
        input: &PolicyInput<'_>,
    ) -> Result<Observation> {
        let images = policy
            .image_features()
            .iter()
            .map(|(name, f)| {
                let (c, h, w) = (f.shape[0], f.shape[1], f.shape[2]);
                if *name == self.cfg.mask_feature {
                    Ok(policy_io::mask_image(input.mask, c, h, w))
                } else {
                    policy_io::rgb_image(input.frame, h, w)
                }
            })
            .collect::<Result<_>>()?;
        Ok(Observation {
            images,
            state: policy_io::state_vector(input.joints, self.cfg.units),
        })
    }
}

#[async_trait]
impl VaPolicy for DiffusionVaPolicy {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "diffusion",
            format!(
                "LeRobot Diffusion Policy {} ({})",
                self.cfg.checkpoint.display(),
                match self.cfg.engine {
                    EngineName::Candle => "candle",
                    EngineName::Onnx => "ONNX Runtime",
                }
            ),
            [],
        )
    }

    fn reads(&self) -> Channels {
        self.reads
    }

    async fn reset(&mut self) -> Result<()> {
        self.budget.reset();
        self.inner
            .lock()
            .map_err(|_| Error::unexpected("diffusion policy lock poisoned"))?
            .reset();
        Ok(())
    }

    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        let dt = Duration::from_millis(self.cfg.dt_ms);
        let remaining = self.budget.record(input.executed);
        if remaining == Some(0) {
            return policy_io::chunk_from_rows([], remaining, input.arm, self.cfg.units, dt);
        }
        let obs = {
            let policy = self
                .inner
                .lock()
                .map_err(|_| Error::unexpected("diffusion policy lock poisoned"))?;
            self.observation(&policy, input)?
        };
        let inner = Arc::clone(&self.inner);
        // Inference takes tens of milliseconds to seconds: keep it off the async workers so
        // perception and the supervisor keep running.
        let rows = tokio::task::spawn_blocking(move || {
            inner
                .lock()
                .map_err(|_| Error::unexpected("diffusion policy lock poisoned"))?
                .predict_chunk(&obs, None)
        })
        .await
        .map_err(|e| Error::unexpected(format!("diffusion inference task: {e}")))??;
        policy_io::chunk_from_rows(
            rows.iter().map(Vec::as_slice),
            remaining,
            input.arm,
            self.cfg.units,
            dt,
        )
    }
}
