//! A LeRobot Diffusion Policy directory, loaded and run as LeRobot's `select_action` runs it.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use ace_core::{Error, Result};
use candle_core::{DType, Device, IndexOp, Tensor};
use candle_nn::VarBuilder;

use super::config::{ACTION, DiffusionConfig, Feature, FeatureType, STATE, SchedulerKind};
use super::encoder::RgbEncoder;
use super::networks::{Engine, Networks};
use super::normalize::Normalizer;
use super::scheduler::Scheduler;
use super::unet::{Unet1d, UnetShape};
use crate::rng::SeededRng;

/// How to load a checkpoint.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Where the model runs.
    pub device: Device,
    /// Sample with this scheduler instead of the config's (a DDPM-trained model samples well
    /// with DDIM in a tenth of the steps).
    pub scheduler: Option<SchedulerKind>,
    /// Inference steps instead of the config's.
    pub inference_steps: Option<usize>,
    /// Seed of the sampler's Gaussian noise.
    pub seed: u64,
    /// What runs the encoders and the UNet.
    pub engine: Engine,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            device: Device::Cpu,
            scheduler: None,
            inference_steps: None,
            seed: 0,
            engine: Engine::Candle,
        }
    }
}

/// One observation in the checkpoint's raw units (LeRobot's, before its normaliser).
#[derive(Debug, Clone)]
pub struct Observation {
    /// One CHW image in `[0, 1]` per camera feature, in [`DiffusionPolicy::image_features`] order.
    pub images: Vec<Vec<f32>>,
    /// `observation.state`.
    pub state: Vec<f32>,
}

/// Fixed noise for one inference (parity tests, reproducible runs).
#[derive(Debug, Clone)]
pub struct Noise {
    /// The initial sample, (1, horizon, action_dim).
    pub init: Tensor,
    /// DDPM's variance draws, one (1, horizon, action_dim) per step with t > 0.
    pub steps: Option<Tensor>,
}

/// A normalised observation step as the queue keeps it.
#[derive(Debug, Clone)]
struct Step {
    /// (1, S)
    state: Tensor,
    /// One (1, 3, H, W) per camera.
    images: Vec<Tensor>,
    /// The encoder's features per camera, (1, 2K) each, once computed. The encoders are
    /// per-sample functions in eval mode, so an observation is encoded once however many
    /// inferences see it: the first one's repeats share it, and in ACE's loop (one inference
    /// per `act`) the previous observation was encoded by the previous inference.
    features: Arc<OnceLock<Vec<Tensor>>>,
}

/// The loaded policy with LeRobot's observation and action queues.
#[derive(Debug)]
pub struct DiffusionPolicy {
    dir: PathBuf,
    cfg: DiffusionConfig,
    device: Device,
    images: Vec<(String, Feature)>,
    nets: Networks,
    engine: Engine,
    scheduler: Scheduler,
    pre: Normalizer,
    post: Normalizer,
    parameters: usize,
    obs: VecDeque<Step>,
    actions: VecDeque<Vec<f32>>,
    seed: u64,
    rng: SeededRng,
    spare: Option<f32>,
}

/// A candle error as the policy's backend error, saying what it was doing.
pub(super) fn tensor_err(what: &str) -> impl Fn(candle_core::Error) -> Error + '_ {
    move |e| Error::backend(format!("diffusion policy: {what}: {e}"))
}

/// A candle error from loading weights, with the backtrace wrapper peeled off and the key named.
fn weight_error(file: &Path, e: candle_core::Error) -> Error {
    let mut e = e;
    while let candle_core::Error::WithBacktrace { inner, .. } = e {
        e = *inner;
    }
    let msg = match &e {
        candle_core::Error::CannotFindTensor { path } => {
            format!("key `{path}` is missing")
        }
        candle_core::Error::UnexpectedShape { msg, expected, got } => {
            let key = msg.trim_start_matches("shape mismatch for ");
            format!(
                "key `{key}` has shape {:?}; the config needs {:?}",
                got.dims(),
                expected.dims()
            )
        }
        other => other.to_string(),
    };
    Error::config(format!("{}: {msg}", file.display()))
}

/// Loads the encoders and the UNet from `model.safetensors` into candle; also returns the
/// parameter count under `diffusion.`.
fn candle_networks(
    cfg: &DiffusionConfig,
    images: &[(String, Feature)],
    weights: &Path,
    device: &Device,
) -> Result<(Networks, usize)> {
    let tensors = candle_core::safetensors::load(weights, device)
        .map_err(|e| Error::config(format!("{}: {e}", weights.display())))?;
    warn_old_buffers(weights, tensors.keys());
    let parameters = tensors
        .iter()
        .filter(|(k, _)| k.starts_with("diffusion."))
        .map(|(_, t)| t.elem_count())
        .sum();
    let vb = VarBuilder::from_tensors(tensors, DType::F32, device);
    let (_, f0) = &images[0];
    let input_hw = (f0.shape[1], f0.shape[2]);
    let crop = cfg.crop_shape.map(|[h, w]| (h, w));
    let resize = cfg.resize_shape.map(|[h, w]| (h, w));
    let enc = |vb: VarBuilder| {
        RgbEncoder::load(
            cfg.use_group_norm,
            cfg.spatial_softmax_num_keypoints,
            input_hw,
            resize,
            crop,
            vb,
        )
        .map_err(|e| weight_error(weights, e))
    };
    let encoders = if cfg.use_separate_rgb_encoder_per_camera {
        (0..images.len())
            .map(|i| enc(vb.pp(format!("diffusion.rgb_encoder.{i}"))))
            .collect::<Result<Vec<_>>>()?
    } else {
        vec![enc(vb.pp("diffusion.rgb_encoder"))?]
    };
    let state_dim = cfg.state_dim().unwrap_or(0);
    let per_step = state_dim + images.len() * 2 * cfg.spatial_softmax_num_keypoints;
    let shape = UnetShape {
        action_dim: cfg.action_dim(),
        down_dims: cfg.down_dims.clone(),
        kernel_size: cfg.kernel_size,
        n_groups: cfg.n_groups,
        step_embed_dim: cfg.diffusion_step_embed_dim,
        global_cond_dim: per_step * cfg.n_obs_steps,
        film_scale: cfg.use_film_scale_modulation,
    };
    let unet =
        Unet1d::load(&shape, vb.pp("diffusion.unet")).map_err(|e| weight_error(weights, e))?;
    Ok((Networks::Candle { encoders, unet }, parameters))
}

fn warn_old_buffers<'a>(weights: &Path, mut keys: impl Iterator<Item = &'a String>) {
    if keys.any(|k| k.starts_with("normalize_inputs.")) {
        tracing::warn!(
            file = %weights.display(),
            "the checkpoint still carries normalize_inputs.* buffers (LeRobot < 0.6); they are \
             ignored: the processor files' statistics are used"
        );
    }
}

/// Opens the checkpoint's ONNX export; the parameter count comes from the safetensors header
/// (the weights themselves are the graphs' and are not loaded twice).
#[cfg(feature = "onnx")]
fn onnx_networks(
    dir: &Path,
    cfg: &DiffusionConfig,
    images: &[(String, Feature)],
    weights: &Path,
    device: &Device,
    engine: &super::networks::OnnxEngine,
) -> Result<(Networks, usize)> {
    if !device.is_cpu() {
        return Err(Error::config(
            "engine = \"onnx\" runs on the CPU; key `device` must be \"cpu\" (candle runs on \
             CUDA and Metal)",
        ));
    }
    let header = super::safetensors_header::read(weights)?;
    warn_old_buffers(weights, header.iter().map(|(k, _)| k));
    let parameters = header
        .iter()
        .filter(|(k, _)| k.starts_with("diffusion."))
        .map(|(_, n)| n)
        .sum();
    let nets = super::onnx_networks::OnnxNetworks::load(dir, cfg, images, engine)?;
    Ok((Networks::Onnx(nets), parameters))
}

#[cfg(not(feature = "onnx"))]
fn onnx_networks(
    _dir: &Path,
    _cfg: &DiffusionConfig,
    _images: &[(String, Feature)],
    _weights: &Path,
    _device: &Device,
    _engine: &super::networks::OnnxEngine,
) -> Result<(Networks, usize)> {
    Err(Error::config(
        "engine = \"onnx\" needs ace-backends built with the `onnx` feature",
    ))
}

impl DiffusionPolicy {
    /// Loads `config.json`, `model.safetensors` and the processor files from `dir`.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the file and the key: a missing file, an
    /// unsupported option, a missing weight or one of the wrong shape.
    pub fn load(dir: &Path, opts: &LoadOptions) -> Result<Self> {
        if !dir.is_dir() {
            return Err(Error::config(format!(
                "policy checkpoint {} is not a directory (expected LeRobot's pretrained_model \
                 folder with config.json and model.safetensors)",
                dir.display()
            )));
        }
        let mut cfg = DiffusionConfig::load(&dir.join("config.json"))?;
        if let Some(kind) = opts.scheduler {
            cfg.noise_scheduler_type = kind;
        }
        if let Some(steps) = opts.inference_steps {
            if steps == 0 || steps > cfg.num_train_timesteps {
                return Err(Error::config(format!(
                    "inference_steps = {steps} is not in 1..={}",
                    cfg.num_train_timesteps
                )));
            }
            cfg.num_inference_steps = Some(steps);
        }
        let device = opts.device.clone();
        let pre = Normalizer::load(
            dir,
            "policy_preprocessor",
            "normalizer_processor",
            &cfg,
            &device,
        )?;
        let post = Normalizer::load(
            dir,
            "policy_postprocessor",
            "unnormalizer_processor",
            &cfg,
            &device,
        )?;

        let weights = dir.join("model.safetensors");
        if !weights.is_file() {
            return Err(Error::config(format!(
                "missing weights file {}",
                weights.display()
            )));
        }
        let images: Vec<(String, Feature)> = cfg
            .image_features()
            .into_iter()
            .map(|(n, f)| (n.to_string(), f.clone()))
            .collect();
        let (nets, parameters) = match &opts.engine {
            Engine::Candle => candle_networks(&cfg, &images, &weights, &device)?,
            Engine::Onnx(engine) => onnx_networks(dir, &cfg, &images, &weights, &device, engine)?,
        };
        let scheduler = Scheduler::new(&cfg, cfg.noise_scheduler_type, cfg.inference_steps());
        Ok(DiffusionPolicy {
            dir: dir.to_path_buf(),
            cfg,
            device,
            images,
            nets,
            engine: opts.engine.clone(),
            scheduler,
            pre,
            post,
            parameters,
            obs: VecDeque::new(),
            actions: VecDeque::new(),
            seed: opts.seed,
            rng: SeededRng::new(opts.seed),
            spare: None,
        })
    }

    /// The checkpoint directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The config in effect (with any scheduler override applied).
    pub fn config(&self) -> &DiffusionConfig {
        &self.cfg
    }

    /// Parameters in `model.safetensors` under `diffusion.`.
    pub fn parameters(&self) -> usize {
        self.parameters
    }

    /// The camera features in the order [`Observation::images`] lists them.
    pub fn image_features(&self) -> &[(String, Feature)] {
        &self.images
    }

    /// What runs the networks.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The candle encoder for camera `i` (shared encoders serve every camera); `None` when
    /// another engine runs the networks. For parity checks of the encoder's stages.
    pub fn candle_encoder(&self, i: usize) -> Option<&RgbEncoder> {
        match &self.nets {
            Networks::Candle { encoders, .. } => Some(&encoders[i.min(encoders.len() - 1)]),
            #[cfg(feature = "onnx")]
            Networks::Onnx(_) => None,
        }
    }

    /// Camera `cam`'s encoder on normalised images (N, 3, H, W) → features (N, 2K), on the
    /// configured engine.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::Backend`] when the engine fails (e.g. a wrong shape).
    pub fn encode(&self, cam: usize, images: &Tensor) -> Result<Tensor> {
        self.nets.encode(cam, images)
    }

    /// One UNet prediction on the configured engine: `sample` (1, horizon, A) at timestep `t`
    /// given the global conditioning (1, D) → (1, horizon, A).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::Backend`] when the engine fails (e.g. a wrong shape).
    pub fn denoise(&self, sample: &Tensor, t: usize, cond: &Tensor) -> Result<Tensor> {
        self.nets.denoise(sample, t, cond)
    }

    /// Empties both queues (LeRobot's `reset`, on a new episode or primitive) and restarts
    /// the noise stream from the seed, so the same observations give the same actions.
    pub fn reset(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.rng = SeededRng::new(self.seed);
        self.spare = None;
    }

    /// Normalises an observation and appends it to the observation queue; the first one fills
    /// the queue (LeRobot repeats it `n_obs_steps` times).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::Backend`] naming the feature whose size does not match the config.
    pub fn push_observation(&mut self, obs: &Observation) -> Result<()> {
        let want_state = self.cfg.state_dim().unwrap_or(0);
        if obs.state.len() != want_state {
            return Err(Error::backend(format!(
                "`{STATE}` has {} values; the checkpoint expects {want_state}",
                obs.state.len()
            )));
        }
        if obs.images.len() != self.images.len() {
            return Err(Error::backend(format!(
                "{} images given; the checkpoint has {} cameras ({})",
                obs.images.len(),
                self.images.len(),
                self.images
                    .iter()
                    .map(|(n, _)| n.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let state = Tensor::from_vec(obs.state.clone(), (1, want_state), &self.device)
            .map_err(tensor_err(STATE))?;
        let state = self.pre.apply(STATE, FeatureType::State, &state, false)?;
        let mut images = Vec::with_capacity(self.images.len());
        for ((name, f), data) in self.images.iter().zip(&obs.images) {
            let (c, h, w) = (f.shape[0], f.shape[1], f.shape[2]);
            if data.len() != c * h * w {
                return Err(Error::backend(format!(
                    "`{name}` has {} values; the checkpoint expects {c}×{h}×{w}",
                    data.len()
                )));
            }
            let t = Tensor::from_vec(data.clone(), (1, c, h, w), &self.device)
                .map_err(tensor_err(name))?;
            images.push(self.pre.apply(name, FeatureType::Visual, &t, false)?);
        }
        let step = Step {
            state,
            images,
            features: Arc::new(OnceLock::new()),
        };
        while self.obs.len() + 1 < self.cfg.n_obs_steps {
            self.obs.push_back(step.clone());
        }
        self.obs.push_back(step);
        while self.obs.len() > self.cfg.n_obs_steps {
            self.obs.pop_front();
        }
        Ok(())
    }

    /// LeRobot's `select_action` followed by its postprocessor: queue the observation, infer a
    /// chunk when no action is left, and return the next action in raw units.
    ///
    /// # Errors
    /// As [`DiffusionPolicy::push_observation`], or a backend error from the model.
    pub fn select_action(&mut self, obs: &Observation, noise: Option<&Noise>) -> Result<Vec<f32>> {
        let a = self.select_action_normalized(obs, noise)?;
        self.unnormalize(&[a])?
            .pop()
            .ok_or_else(|| Error::unexpected("the diffusion policy produced no action"))
    }

    /// LeRobot's `policy.select_action` itself: the next action in the model's normalised units.
    ///
    /// # Errors
    /// As [`DiffusionPolicy::select_action`].
    pub fn select_action_normalized(
        &mut self,
        obs: &Observation,
        noise: Option<&Noise>,
    ) -> Result<Vec<f32>> {
        self.push_observation(obs)?;
        if self.actions.is_empty() {
            let chunk = self.infer(noise)?;
            self.actions.extend(chunk);
        }
        self.actions
            .pop_front()
            .ok_or_else(|| Error::unexpected("the diffusion policy produced no action"))
    }

    /// Queues the observation and infers a whole chunk of `n_action_steps` actions at once, in
    /// raw units (what `select_action` would return over the next `n_action_steps` calls).
    ///
    /// # Errors
    /// As [`DiffusionPolicy::select_action`].
    pub fn predict_chunk(
        &mut self,
        obs: &Observation,
        noise: Option<&Noise>,
    ) -> Result<Vec<Vec<f32>>> {
        self.push_observation(obs)?;
        self.actions.clear();
        let chunk = self.infer(noise)?;
        self.unnormalize(&chunk)
    }

    fn unnormalize(&self, rows: &[Vec<f32>]) -> Result<Vec<Vec<f32>>> {
        let a = self.cfg.action_dim();
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let t =
            Tensor::from_vec(flat, (rows.len(), a), &self.device).map_err(tensor_err(ACTION))?;
        self.post
            .apply(ACTION, FeatureType::Action, &t, true)?
            .to_vec2::<f32>()
            .map_err(tensor_err(ACTION))
    }

    /// The queued, normalised images of camera `cam`, (n_obs_steps, 3, H, W) (parity checks).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::NotReady`] before any observation.
    pub fn queued_images(&self, cam: usize) -> Result<Tensor> {
        if self.obs.is_empty() {
            return Err(Error::new(
                ace_core::ErrorKind::NotReady,
                "no observation queued yet",
            ));
        }
        let batch: Vec<&Tensor> = self.obs.iter().map(|s| &s.images[cam]).collect();
        Tensor::cat(&batch, 0).map_err(tensor_err("queued images"))
    }

    /// The UNet's global conditioning for the queued observations: per step the state, then
    /// every camera's features, flattened over steps — (1, n_obs · (S + 2K · cameras)).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::NotReady`] before any observation.
    pub fn global_condition(&self) -> Result<Tensor> {
        if self.obs.len() != self.cfg.n_obs_steps {
            return Err(Error::new(
                ace_core::ErrorKind::NotReady,
                "no observation queued yet",
            ));
        }
        let err = tensor_err("encoding observations");
        // distinct queued observations not encoded yet (repeats share one `features` cell)
        let mut todo: Vec<&Step> = Vec::new();
        for step in &self.obs {
            if step.features.get().is_none()
                && !todo
                    .iter()
                    .any(|t| Arc::ptr_eq(&t.features, &step.features))
            {
                todo.push(step);
            }
        }
        if !todo.is_empty() {
            let mut per_camera = Vec::with_capacity(self.images.len());
            for cam in 0..self.images.len() {
                let batch: Vec<&Tensor> = todo.iter().map(|s| &s.images[cam]).collect();
                let x = Tensor::cat(&batch, 0).map_err(&err)?;
                per_camera.push(self.nets.encode(cam, &x)?);
            }
            for (i, step) in todo.iter().enumerate() {
                let feats = per_camera
                    .iter()
                    .map(|f| f.i(i..i + 1))
                    .collect::<candle_core::Result<Vec<_>>>()
                    .map_err(&err)?;
                // `todo` holds each unfilled cell once, so this set cannot find it filled
                let _ = step.features.set(feats);
            }
        }
        let mut parts = Vec::new();
        for step in &self.obs {
            parts.push(step.state.clone());
            let feats = step
                .features
                .get()
                .ok_or_else(|| Error::unexpected("an observation was left unencoded"))?;
            parts.extend(feats.iter().cloned());
        }
        Tensor::cat(&parts, 1).map_err(&err)
    }

    fn gaussian(&mut self) -> f32 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // Box–Muller on the seeded generator: reproducible runs without a tensor RNG.
        let (z, spare) = self.rng.gaussian_pair();
        self.spare = Some(spare as f32);
        z as f32
    }

    fn randn(&mut self, n: usize) -> Result<Tensor> {
        let (h, a) = (self.cfg.horizon, self.cfg.action_dim());
        let v: Vec<f32> = (0..n * h * a).map(|_| self.gaussian()).collect();
        Tensor::from_vec(v, (n, 1, h, a), &self.device).map_err(tensor_err("noise"))
    }

    /// One inference: denoise a horizon of actions and keep `n_action_steps` of them from the
    /// current observation step (normalised units).
    fn infer(&mut self, noise: Option<&Noise>) -> Result<Vec<Vec<f32>>> {
        let cond = self.global_condition()?;
        let (h, a) = (self.cfg.horizon, self.cfg.action_dim());
        let draws = self
            .scheduler
            .timesteps()
            .iter()
            .filter(|t| self.scheduler.needs_noise(**t))
            .count();
        let (mut sample, step_noise) = match noise {
            Some(n) => {
                if n.init.dims() != [1, h, a] {
                    return Err(Error::backend(format!(
                        "initial noise has shape {:?}; expected [1, {h}, {a}]",
                        n.init.dims()
                    )));
                }
                (n.init.clone(), n.steps.clone())
            }
            None => (
                self.randn(1)?.squeeze(0).map_err(tensor_err("noise"))?,
                None,
            ),
        };
        let step_noise = match step_noise {
            Some(s) => s,
            None if draws > 0 => self.randn(draws)?,
            None => Tensor::zeros((0, 1, h, a), DType::F32, &self.device)
                .map_err(tensor_err("noise"))?,
        };
        if step_noise.dim(0).unwrap_or(0) < draws {
            return Err(Error::backend(format!(
                "{} DDPM noise draws given; {draws} steps need one each",
                step_noise.dim(0).unwrap_or(0)
            )));
        }
        let err = tensor_err("denoising");
        let timesteps = self.scheduler.timesteps().to_vec();
        for (i, &t) in timesteps.iter().enumerate() {
            let out = self.nets.denoise(&sample, t, &cond)?;
            let n = if self.scheduler.needs_noise(t) {
                Some(step_noise.i(i).map_err(&err)?)
            } else {
                None
            };
            sample = self
                .scheduler
                .step(&out, i, &sample, n.as_ref())
                .map_err(&err)?;
        }
        let start = self.cfg.n_obs_steps - 1;
        let kept = sample
            .narrow(1, start, self.cfg.n_action_steps)
            .map_err(&err)?;
        kept.squeeze(0)
            .and_then(|t| t.to_vec2::<f32>())
            .map_err(&err)
    }
}
