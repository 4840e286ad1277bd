//! LeRobot's `config.json` for a Diffusion Policy, as saved by `save_pretrained`.
//!
//! The file is LeRobot's flat `DiffusionConfig` dataclass. Fields that only matter for training
//! (optimiser, scheduler, loss masking, `crop_is_random`, compile) are accepted and ignored;
//! every field that changes inference is read, and an option this port does not implement is
//! an error naming it, never a silently different model.

use std::collections::BTreeMap;
use std::path::Path;

use ace_core::{Error, Result};
use serde::Deserialize;

/// What a feature is, in LeRobot's terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum FeatureType {
    /// A camera image (C, H, W).
    Visual,
    /// The robot's proprioceptive state.
    State,
    /// An environment state vector.
    Env,
    /// The action.
    Action,
    /// Any other type LeRobot may add (refused when used).
    #[serde(other)]
    Other,
}

/// One input or output feature.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct Feature {
    /// Its type.
    #[serde(rename = "type")]
    pub kind: FeatureType,
    /// Its shape without batch and time dims.
    pub shape: Vec<usize>,
}

/// How a feature type is normalised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum NormMode {
    /// Unchanged.
    Identity,
    /// `(x - mean) / (std + eps)`.
    MeanStd,
    /// `2 (x - min) / (max - min) - 1`.
    MinMax,
    /// As MIN_MAX with the 1st/99th percentiles.
    Quantiles,
    /// As MIN_MAX with the 10th/90th percentiles.
    Quantile10,
}

/// The noise scheduler used at inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum SchedulerKind {
    /// Ancestral sampling with the recorded or drawn variance noise.
    #[serde(rename = "DDPM")]
    Ddpm,
    /// Deterministic (eta = 0) implicit sampling.
    #[serde(rename = "DDIM")]
    Ddim,
}

/// What the UNet predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PredictionType {
    /// The noise.
    Epsilon,
    /// The clean sample.
    Sample,
}

/// The beta schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// `linspace(beta_start, beta_end)`.
    Linear,
    /// `linspace(sqrt(beta_start), sqrt(beta_end))²`.
    ScaledLinear,
    /// The cosine schedule of Nichol & Dhariwal, betas capped at 0.999.
    #[serde(rename = "squaredcos_cap_v2")]
    SquaredcosCapV2,
}

/// The inference-relevant part of LeRobot's `DiffusionConfig`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct DiffusionConfig {
    /// Must be `"diffusion"`.
    #[serde(rename = "type")]
    pub policy_type: String,
    /// Observation steps the UNet is conditioned on.
    pub n_obs_steps: usize,
    /// Input features by name (`observation.state`, `observation.images.*`, …), in the
    /// file's order: LeRobot stacks cameras in that order.
    pub input_features: Features,
    /// Output features (`action`).
    pub output_features: Features,
    /// Actions the model denoises per inference.
    pub horizon: usize,
    /// Actions kept per inference.
    pub n_action_steps: usize,
    /// Normalisation mode by feature type name (`VISUAL`, `STATE`, `ACTION`).
    pub normalization_mapping: BTreeMap<String, NormMode>,
    /// Only `resnet18` is implemented.
    pub vision_backbone: String,
    /// Resize (bilinear, antialiased, as torchvision) before the crop (`None`: no resize).
    #[serde(default)]
    pub resize_shape: Option<[usize; 2]>,
    /// Crop ratio; LeRobot turns it into `crop_shape` when `resize_shape` is set.
    #[serde(default = "one")]
    pub crop_ratio: f64,
    /// Centre crop at inference (`None`: no crop).
    #[serde(default)]
    pub crop_shape: Option<[usize; 2]>,
    /// GroupNorm (`C/16` groups) instead of BatchNorm in the backbone.
    pub use_group_norm: bool,
    /// SpatialSoftmax keypoints per camera.
    pub spatial_softmax_num_keypoints: usize,
    /// One encoder per camera, or one shared.
    pub use_separate_rgb_encoder_per_camera: bool,
    /// UNet channel widths per level.
    pub down_dims: Vec<usize>,
    /// UNet kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups in the UNet blocks.
    pub n_groups: usize,
    /// Timestep embedding width.
    pub diffusion_step_embed_dim: usize,
    /// FiLM with scale and bias (else bias only).
    pub use_film_scale_modulation: bool,
    /// DDPM or DDIM.
    pub noise_scheduler_type: SchedulerKind,
    /// Training timesteps.
    pub num_train_timesteps: usize,
    /// Beta schedule.
    pub beta_schedule: BetaSchedule,
    /// First beta (linear schedules).
    pub beta_start: f64,
    /// Last beta (linear schedules).
    pub beta_end: f64,
    /// Epsilon or sample prediction.
    pub prediction_type: PredictionType,
    /// Clip the predicted clean sample.
    pub clip_sample: bool,
    /// Clip range.
    pub clip_sample_range: f64,
    /// Inference steps (`None`: as many as training timesteps).
    #[serde(default)]
    pub num_inference_steps: Option<usize>,
}

/// Features in the order the file lists them (a JSON object read in order).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Features(pub Vec<(String, Feature)>);

impl Features {
    /// The feature with this name.
    pub fn get(&self, name: &str) -> Option<&Feature> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, f)| f)
    }

    /// Whether a feature has this name.
    pub fn contains_key(&self, name: &str) -> bool {
        self.get(name).is_some()
    }

    /// Name and feature, in file order.
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Feature)> {
        self.0.iter().map(|(n, f)| (n, f))
    }
}

impl<'de> Deserialize<'de> for Features {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Ordered;
        impl<'de> serde::de::Visitor<'de> for Ordered {
            type Value = Features;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of features")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Features, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, Feature>()? {
                    out.push((k, v));
                }
                Ok(Features(out))
            }
        }
        d.deserialize_map(Ordered)
    }
}

fn one() -> f64 {
    1.0
}

/// The feature names a checkpoint uses, in LeRobot's conventions.
pub const STATE: &str = "observation.state";
/// The environment-state feature.
pub const ENV_STATE: &str = "observation.environment_state";
/// The action feature.
pub const ACTION: &str = "action";

impl DiffusionConfig {
    /// Reads and checks `config.json`.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the file and the key, for a file that is
    /// missing, malformed, not a diffusion policy, or asks for an option this port lacks.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::config(format!(
                "cannot read the policy config {}: {e}",
                path.display()
            ))
        })?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let mut cfg: DiffusionConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            Error::config(format!(
                "{}: key `{}`: {}",
                path.display(),
                e.path(),
                e.inner()
            ))
        })?;
        cfg.resolve_crop();
        cfg.validate()
            .map_err(|e| Error::config(format!("{}: {e}", path.display())))?;
        Ok(cfg)
    }

    /// LeRobot's `__post_init__`: with `resize_shape`, `crop_ratio` decides the crop.
    fn resolve_crop(&mut self) {
        if let Some([h, w]) = self.resize_shape {
            let crop = [
                (h as f64 * self.crop_ratio) as usize,
                (w as f64 * self.crop_ratio) as usize,
            ];
            self.crop_shape = (self.crop_ratio < 1.0).then_some(crop);
        }
    }

    fn validate(&self) -> std::result::Result<(), String> {
        if self.policy_type != "diffusion" {
            return Err(format!(
                "key `type`: this is a `{}` policy; the diffusion backend loads `diffusion`",
                self.policy_type
            ));
        }
        if self.vision_backbone != "resnet18" {
            return Err(format!(
                "key `vision_backbone`: `{}` is not supported (only resnet18 is implemented)",
                self.vision_backbone
            ));
        }
        if let Some(r) = self.resize_shape
            && r.contains(&0)
        {
            return Err(format!("key `resize_shape`: {r:?} has a zero side"));
        }
        if !(self.crop_ratio > 0.0 && self.crop_ratio <= 1.0) {
            return Err(format!(
                "key `crop_ratio`: {} is not in (0, 1]",
                self.crop_ratio
            ));
        }
        if self.input_features.contains_key(ENV_STATE) {
            return Err(format!(
                "key `input_features`: `{ENV_STATE}` is not supported (ACE has no environment \
                 state to give the policy)"
            ));
        }
        for (name, f) in self.input_features.iter() {
            if f.kind == FeatureType::Other {
                return Err(format!(
                    "key `input_features.{name}.type`: an unknown feature type"
                ));
            }
            if f.kind == FeatureType::Visual && (f.shape.len() != 3 || f.shape[0] != 3) {
                return Err(format!(
                    "key `input_features.{name}.shape`: expected [3, H, W], found {:?}",
                    f.shape
                ));
            }
        }
        let images = self.image_features();
        if images.is_empty() {
            return Err("key `input_features`: no observation.image* feature".into());
        }
        if let Some((first, f0)) = images.first()
            && let Some((other, _)) = images.iter().find(|(_, f)| f.shape != f0.shape)
        {
            return Err(format!(
                "key `input_features`: `{other}` and `{first}` differ in shape; LeRobot requires one shape"
            ));
        }
        if self.state_dim().is_none() {
            return Err(format!("key `input_features`: `{STATE}` is missing"));
        }
        match self.output_features.get(ACTION) {
            Some(f) if f.shape.len() == 1 => {}
            Some(f) => {
                return Err(format!(
                    "key `output_features.action.shape`: expected [A], found {:?}",
                    f.shape
                ));
            }
            None => return Err("key `output_features`: `action` is missing".into()),
        }
        if self.down_dims.is_empty() {
            return Err("key `down_dims`: empty".into());
        }
        let factor = 1usize << self.down_dims.len();
        if !self.horizon.is_multiple_of(factor) {
            return Err(format!(
                "key `horizon`: {} is not a multiple of 2^len(down_dims) = {factor}",
                self.horizon
            ));
        }
        if self.n_action_steps + self.n_obs_steps > self.horizon + 1 || self.n_obs_steps == 0 {
            return Err(format!(
                "key `n_action_steps`: {} actions from observation step {} do not fit a horizon of {}",
                self.n_action_steps, self.n_obs_steps, self.horizon
            ));
        }
        if let Some(&bad) = self
            .down_dims
            .iter()
            .find(|d| !d.is_multiple_of(self.n_groups))
        {
            return Err(format!(
                "key `n_groups`: {} groups do not divide the width {bad} in `down_dims`",
                self.n_groups
            ));
        }
        if !self.down_dims[0].is_multiple_of(8) {
            return Err(format!(
                "key `down_dims`: the final block's GroupNorm has 8 groups; {} is not a multiple of 8",
                self.down_dims[0]
            ));
        }
        if self.diffusion_step_embed_dim < 4 || !self.diffusion_step_embed_dim.is_multiple_of(2) {
            return Err("key `diffusion_step_embed_dim`: must be even and at least 4".into());
        }
        for (ty, mode) in &self.normalization_mapping {
            if !matches!(
                mode,
                NormMode::Identity | NormMode::MeanStd | NormMode::MinMax
            ) && !matches!(mode, NormMode::Quantiles | NormMode::Quantile10)
            {
                return Err(format!("key `normalization_mapping.{ty}`: unsupported"));
            }
        }
        if let Some(steps) = self.num_inference_steps
            && (steps == 0 || steps > self.num_train_timesteps)
        {
            return Err(format!(
                "key `num_inference_steps`: {steps} is not in 1..={}",
                self.num_train_timesteps
            ));
        }
        Ok(())
    }

    /// The camera features, in the file's order (LeRobot's dict order).
    pub fn image_features(&self) -> Vec<(&str, &Feature)> {
        self.input_features
            .iter()
            .filter(|(name, f)| {
                f.kind == FeatureType::Visual && name.starts_with("observation.image")
            })
            .map(|(n, f)| (n.as_str(), f))
            .collect()
    }

    /// `observation.state`'s length.
    pub fn state_dim(&self) -> Option<usize> {
        self.input_features
            .get(STATE)
            .and_then(|f| f.shape.first().copied())
    }

    /// The action's length.
    pub fn action_dim(&self) -> usize {
        self.output_features.get(ACTION).map_or(0, |f| f.shape[0])
    }

    /// The image size the backbone sees (after the resize and the crop).
    pub fn encoder_input_hw(&self) -> (usize, usize) {
        let (_, f) = self.image_features()[0];
        match (self.crop_shape, self.resize_shape) {
            (Some([h, w]), _) | (None, Some([h, w])) => (h, w),
            (None, None) => (f.shape[1], f.shape[2]),
        }
    }

    /// Inference steps in effect.
    pub fn inference_steps(&self) -> usize {
        self.num_inference_steps.unwrap_or(self.num_train_timesteps)
    }
}
