//! LeRobot 0.6's normaliser and unnormaliser, read from the processor files saved beside the
//! model (`policy_preprocessor.json` → its `normalizer_processor` step's `state_file`, and
//! `policy_postprocessor.json` → `unnormalizer_processor`).
//!
//! Since LeRobot 0.6 normalisation lives in these files, not in `model.safetensors`: a
//! checkpoint without them would run on unnormalised numbers, so their absence is an error.

use std::collections::BTreeMap;
use std::path::Path;

use ace_core::{Error, Result};
use candle_core::{Device, Tensor};
use serde::Deserialize;

use super::config::{DiffusionConfig, FeatureType, NormMode};

/// LeRobot's epsilon for MEAN_STD and a zero MIN_MAX range.
const DEFAULT_EPS: f64 = 1e-8;

#[derive(Debug, Deserialize)]
struct Pipeline {
    steps: Vec<Step>,
}

#[derive(Debug, Deserialize)]
struct Step {
    registry_name: String,
    #[serde(default)]
    config: serde_json::Value,
    #[serde(default)]
    state_file: Option<String>,
}

/// Per-feature statistics and the mode each feature's type uses.
#[derive(Debug, Clone)]
pub struct Normalizer {
    eps: f64,
    modes: BTreeMap<String, NormMode>,
    stats: BTreeMap<String, BTreeMap<String, Tensor>>,
}

impl Normalizer {
    /// Reads the `registry_name` step of `<dir>/<pipeline>.json` and its state file.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the missing file, the missing step or the
    /// missing statistic.
    pub fn load(
        dir: &Path,
        pipeline: &str,
        registry_name: &str,
        cfg: &DiffusionConfig,
        device: &Device,
    ) -> Result<Self> {
        let json_path = dir.join(format!("{pipeline}.json"));
        let text = std::fs::read_to_string(&json_path).map_err(|e| {
            Error::config(format!(
                "missing processor file {}: {e} (LeRobot >= 0.6 saves the normalisation statistics \
                 there; older checkpoints need lerobot's migrate_policy_normalization)",
                json_path.display()
            ))
        })?;
        let pipe: Pipeline = serde_json::from_str(&text)
            .map_err(|e| Error::config(format!("{}: {e}", json_path.display())))?;
        let step = pipe
            .steps
            .iter()
            .find(|s| s.registry_name == registry_name)
            .ok_or_else(|| {
                Error::config(format!(
                    "{}: no `{registry_name}` step (steps: {})",
                    json_path.display(),
                    pipe.steps
                        .iter()
                        .map(|s| s.registry_name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        let eps = step
            .config
            .get("eps")
            .and_then(|v| v.as_f64())
            .unwrap_or(DEFAULT_EPS);
        let modes = match step.config.get("norm_map") {
            Some(v) => serde_json::from_value(v.clone()).map_err(|e| {
                Error::config(format!("{}: key `norm_map`: {e}", json_path.display()))
            })?,
            None => cfg.normalization_mapping.clone(),
        };
        let file = step.state_file.as_deref().ok_or_else(|| {
            Error::config(format!(
                "{}: the `{registry_name}` step has no state_file",
                json_path.display()
            ))
        })?;
        let state_path = dir.join(file);
        if !state_path.is_file() {
            return Err(Error::config(format!(
                "missing processor file {} (named by {})",
                state_path.display(),
                json_path.display()
            )));
        }
        let flat = candle_core::safetensors::load(&state_path, device)
            .map_err(|e| Error::config(format!("{}: {e}", state_path.display())))?;
        let mut stats: BTreeMap<String, BTreeMap<String, Tensor>> = BTreeMap::new();
        for (key, t) in flat {
            if let Some((feature, stat)) = key.rsplit_once('.') {
                let t = t
                    .to_dtype(candle_core::DType::F32)
                    .map_err(|e| Error::config(format!("{}: {key}: {e}", state_path.display())))?;
                stats
                    .entry(feature.to_string())
                    .or_default()
                    .insert(stat.to_string(), t);
            }
        }
        let n = Normalizer { eps, modes, stats };
        n.check(cfg, &state_path)?;
        Ok(n)
    }

    /// Every feature the model uses has the statistics its mode needs, with the right size.
    fn check(&self, cfg: &DiffusionConfig, file: &Path) -> Result<()> {
        for (name, f) in cfg.input_features.iter().chain(cfg.output_features.iter()) {
            let Some(mode) = self.mode_of(f.kind) else {
                continue;
            };
            let needed: &[&str] = match mode {
                NormMode::Identity => &[],
                NormMode::MeanStd => &["mean", "std"],
                NormMode::MinMax => &["min", "max"],
                NormMode::Quantiles => &["q01", "q99"],
                NormMode::Quantile10 => &["q10", "q90"],
            };
            for stat in needed {
                // LeRobot passes a feature through unchanged when it has no statistics at all;
                // a feature with some but not all of them is a broken file.
                let Some(have) = self.stats.get(name.as_str()) else {
                    break;
                };
                let t = have.get(*stat).ok_or_else(|| {
                    Error::config(format!(
                        "{}: key `{name}.{stat}` is missing ({mode:?} normalisation of `{name}`)",
                        file.display()
                    ))
                })?;
                let want = if f.kind == FeatureType::Visual {
                    f.shape[0]
                } else {
                    f.shape.iter().product()
                };
                if t.elem_count() != want {
                    return Err(Error::config(format!(
                        "{}: key `{name}.{stat}` has shape {:?}; expected {want} values for `{name}` {:?}",
                        file.display(),
                        t.dims(),
                        f.shape
                    )));
                }
            }
        }
        Ok(())
    }

    fn mode_of(&self, kind: FeatureType) -> Option<NormMode> {
        let key = match kind {
            FeatureType::Visual => "VISUAL",
            FeatureType::State => "STATE",
            FeatureType::Env => "ENV",
            FeatureType::Action => "ACTION",
            FeatureType::Other => return None,
        };
        self.modes.get(key).copied()
    }

    /// Normalises (`inverse = false`) or unnormalises one feature's tensor; the statistics
    /// broadcast over leading dims (images: stats are (C, 1, 1) against (…, C, H, W)).
    pub fn apply(
        &self,
        name: &str,
        kind: FeatureType,
        x: &Tensor,
        inverse: bool,
    ) -> Result<Tensor> {
        let c = |e: candle_core::Error| Error::backend(format!("normalising `{name}`: {e}"));
        let Some(mode) = self.mode_of(kind) else {
            return Ok(x.clone());
        };
        let Some(stats) = self.stats.get(name) else {
            return Ok(x.clone());
        };
        let shape_for = |t: &Tensor| -> candle_core::Result<Tensor> {
            if kind == FeatureType::Visual {
                t.reshape((t.elem_count(), 1, 1))
            } else {
                t.flatten_all()
            }
        };
        let range = |lo: &str, hi: &str| -> candle_core::Result<(Tensor, Tensor)> {
            let lo = shape_for(&stats[lo])?;
            let hi = shape_for(&stats[hi])?;
            let denom = (&hi - &lo)?;
            // a zero range becomes eps, as LeRobot's torch.where
            let zero = denom.eq(0f32)?;
            let eps = Tensor::full(self.eps as f32, denom.shape(), denom.device())?;
            Ok((lo, zero.where_cond(&eps, &denom)?))
        };
        let out = match mode {
            NormMode::Identity => Ok(x.clone()),
            NormMode::MeanStd => (|| {
                let mean = shape_for(&stats["mean"])?;
                let std = shape_for(&stats["std"])?;
                if inverse {
                    x.broadcast_mul(&std)?.broadcast_add(&mean)
                } else {
                    x.broadcast_sub(&mean)?.broadcast_div(&(std + self.eps)?)
                }
            })(),
            NormMode::MinMax | NormMode::Quantiles | NormMode::Quantile10 => (|| {
                let (lo, hi) = match mode {
                    NormMode::MinMax => ("min", "max"),
                    NormMode::Quantiles => ("q01", "q99"),
                    _ => ("q10", "q90"),
                };
                let (lo, denom) = range(lo, hi)?;
                if inverse {
                    ((x + 1.0)? / 2.0)?
                        .broadcast_mul(&denom)?
                        .broadcast_add(&lo)
                } else {
                    (x.broadcast_sub(&lo)? * 2.0)?.broadcast_div(&denom)? - 1.0
                }
            })(),
        };
        out.map_err(c)
    }
}
