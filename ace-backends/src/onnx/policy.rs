//! `[policy] kind = "onnx"`: a mask-conditioned policy exported to ONNX (goal mask and joint
//! state in, an action chunk out).

use std::path::PathBuf;
use std::time::Duration;

use ace_core::{ActionChunk, BackendInfo, Error, PolicyInput, Result, VaPolicy};
use async_trait::async_trait;
use serde::{Deserialize, Deserializer};

use super::model::{OnnxModel, TensorData};
use super::{blocking, runtime};
use crate::policy_io::{self, ActionBudget, Units};

const WHAT: &str = "[policy] kind = \"onnx\" model";

/// `[policy] kind = "onnx"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OnnxPolicyConfig {
    /// The `.onnx` file, relative to the config file.
    pub model: PathBuf,
    /// The input that takes the goal mask, `f32[1,C,H,W]` in `[0, 1]`.
    #[serde(default = "default_mask_input")]
    pub mask_input: String,
    /// The input that takes `observation.state`, `f32[1,S]`; `""` for a model without one.
    #[serde(default = "default_state_input", deserialize_with = "name_or_none")]
    pub state_input: Option<String>,
    /// The output with the action chunk, `f32[1,T,A]`.
    #[serde(default = "default_actions_output")]
    pub actions_output: String,
    /// Mask channels; only needed when the model leaves them open.
    #[serde(default)]
    pub mask_channels: Option<usize>,
    /// Mask height; only needed when the model leaves it open.
    #[serde(default)]
    pub mask_height: Option<usize>,
    /// Mask width; only needed when the model leaves it open.
    #[serde(default)]
    pub mask_width: Option<usize>,
    /// Units of state and actions: `"lerobot"` (degrees, gripper 0..100) or `"radians"`.
    #[serde(default)]
    pub units: Units,
    /// Actions of each chunk handed to the engine (LeRobot's `n_action_steps`); all when unset.
    #[serde(default)]
    pub n_action_steps: Option<usize>,
    /// Time between actions, milliseconds; the arm's control period when unset.
    #[serde(default)]
    pub dt_ms: Option<f64>,
    /// Actions per primitive: the chunk that reaches it carries `done_hint`. Unset: the policy
    /// never says it is done and the engine's `max_ticks` ends the primitive.
    #[serde(default)]
    pub max_steps: Option<usize>,
    /// ONNX Runtime intra-op threads (0 = one per core).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// `libonnxruntime.so` to load, relative to the config file; else `$ORT_DYLIB_PATH`, else
    /// the path set at build time (what `cargo xtask setup` installs).
    #[serde(default)]
    pub runtime_library: Option<PathBuf>,
}

fn default_mask_input() -> String {
    "mask".into()
}

fn default_state_input() -> Option<String> {
    Some("state".into())
}

fn default_actions_output() -> String {
    "actions".into()
}

pub(crate) fn default_threads() -> usize {
    1
}

fn name_or_none<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<String>, D::Error> {
    let s = Option::<String>::deserialize(d)?;
    Ok(s.filter(|s| !s.is_empty()))
}

impl OnnxPolicyConfig {
    /// A config for `model` with every other key at its default.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        OnnxPolicyConfig {
            model: model.into(),
            mask_input: default_mask_input(),
            state_input: default_state_input(),
            actions_output: default_actions_output(),
            mask_channels: None,
            mask_height: None,
            mask_width: None,
            units: Units::default(),
            n_action_steps: None,
            dt_ms: None,
            max_steps: None,
            threads: default_threads(),
            runtime_library: None,
        }
    }

    fn check(&self) -> Result<()> {
        let bad = |key: &str, what: &str| {
            Err(Error::config(format!(
                "[policy] kind = \"onnx\": `{key}` {what}"
            )))
        };
        if self.model.as_os_str().is_empty() {
            return bad("model", "must name the .onnx file");
        }
        if self.n_action_steps == Some(0) {
            return bad("n_action_steps", "must be at least 1");
        }
        if self.max_steps == Some(0) {
            return bad("max_steps", "must be at least 1");
        }
        if let Some(dt) = self.dt_ms
            && !(dt.is_finite() && dt > 0.0)
        {
            return bad("dt_ms", "must be a positive number of milliseconds");
        }
        for (key, v) in [
            ("mask_channels", self.mask_channels),
            ("mask_height", self.mask_height),
            ("mask_width", self.mask_width),
        ] {
            if v == Some(0) {
                return bad(key, "must be at least 1");
            }
        }
        Ok(())
    }
}

/// The loaded model and what it takes.
#[derive(Debug)]
struct Loaded {
    model: OnnxModel,
    /// `(channels, height, width)` of the mask input.
    mask: (usize, usize, usize),
    /// The state length when the model fixes it.
    state_len: Option<usize>,
}

impl Loaded {
    fn open(cfg: &OnnxPolicyConfig) -> Result<Loaded> {
        let rt = runtime::runtime(cfg.runtime_library.as_deref())?;
        let model = OnnxModel::load(&rt, &cfg.model, cfg.threads, WHAT)?;
        let mask = model.require_input(&cfg.mask_input, "mask_input")?;
        if mask.shape.len() != 4 {
            return Err(Error::config(format!(
                "{WHAT} `{}`: the mask input `{mask}` must be [1, channels, height, width]",
                cfg.model.display()
            )));
        }
        let in_model = |e: Error| e.with_context("model", cfg.model.display());
        let dims = (
            mask.dim_or(1, cfg.mask_channels, "mask_channels")
                .map_err(in_model)?,
            mask.dim_or(2, cfg.mask_height, "mask_height")
                .map_err(in_model)?,
            mask.dim_or(3, cfg.mask_width, "mask_width")
                .map_err(in_model)?,
        );
        let state_len = match &cfg.state_input {
            Some(name) => {
                let s = model.require_input(name, "state_input")?;
                if s.shape.len() != 2 {
                    return Err(Error::config(format!(
                        "{WHAT} `{}`: the state input `{s}` must be [1, state]",
                        cfg.model.display()
                    )));
                }
                usize::try_from(s.shape[1]).ok().filter(|&d| d > 0)
            }
            None => None,
        };
        let fed: Vec<&str> = std::iter::once(cfg.mask_input.as_str())
            .chain(cfg.state_input.as_deref())
            .collect();
        let unfed: Vec<String> = model
            .inputs()
            .iter()
            .filter(|s| !fed.contains(&s.name.as_str()))
            .map(ToString::to_string)
            .collect();
        if !unfed.is_empty() {
            return Err(Error::config(format!(
                "{WHAT} `{}` has inputs this backend does not feed: {} (it feeds `mask_input` and `state_input`)",
                cfg.model.display(),
                unfed.join(", ")
            )));
        }
        let actions = model.require_output(&cfg.actions_output, "actions_output")?;
        if !actions.shape.is_empty() && actions.shape.len() != 3 {
            return Err(Error::config(format!(
                "{WHAT} `{}`: the actions output `{actions}` must be [1, steps, action]",
                cfg.model.display()
            )));
        }
        Ok(Loaded {
            model,
            mask: dims,
            state_len,
        })
    }

    /// One forward pass: the action chunk, row-major `[steps][action]`.
    fn infer(
        &mut self,
        cfg: &OnnxPolicyConfig,
        mask: Vec<f32>,
        state: Vec<f32>,
    ) -> Result<(usize, usize, Vec<f32>)> {
        let (c, h, w) = self.mask;
        let mut inputs = vec![(cfg.mask_input.as_str(), TensorData::new([1, c, h, w], mask))];
        if let Some(name) = cfg.state_input.as_deref() {
            if let Some(n) = self.state_len
                && n != state.len()
            {
                return Err(Error::backend(format!(
                    "{WHAT} `{}` takes a state of {n} values; this arm gives {} (joints{})",
                    cfg.model.display(),
                    state.len(),
                    if state.is_empty() {
                        ""
                    } else {
                        " + gripper when it has one"
                    }
                )));
            }
            inputs.push((name, TensorData::new([1, state.len()], state)));
        }
        let mut out = self.model.run(inputs, &[cfg.actions_output.as_str()])?;
        let actions = out.remove(0);
        match actions.shape.as_slice() {
            [1, t, a] if *t > 0 && *a > 0 => Ok((*t, *a, actions.data)),
            other => Err(Error::backend(format!(
                "{WHAT} `{}`: output `{}` has shape {other:?}; expected [1, steps, action]",
                cfg.model.display(),
                cfg.actions_output
            ))),
        }
    }
}

/// The ONNX policy. Nothing is loaded until the first `act` (or [`OnnxPolicy::load`]).
#[derive(Debug)]
pub struct OnnxPolicy {
    cfg: std::sync::Arc<OnnxPolicyConfig>,
    loaded: Option<Loaded>,
    /// The primitive's executed actions against `max_steps`.
    budget: ActionBudget,
}

impl OnnxPolicy {
    /// A policy with its config (checked; no I/O).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the key when a value is out of range.
    pub fn new(cfg: OnnxPolicyConfig) -> Result<Self> {
        cfg.check()?;
        Ok(OnnxPolicy {
            budget: ActionBudget::new(cfg.max_steps),
            cfg: std::sync::Arc::new(cfg),
            loaded: None,
        })
    }

    /// Loads the runtime and the model now and checks its signature (the first `act` does
    /// this otherwise). Idempotent.
    ///
    /// # Errors
    /// The runtime's and the model's load errors (see [`runtime::runtime`] and
    /// [`OnnxModel::load`]); [`ace_core::ErrorKind::ConfigInvalid`] listing the model's
    /// inputs or outputs when a configured name is missing or not `f32`, or when the model
    /// has an input this backend does not feed.
    pub fn load(&mut self) -> Result<()> {
        if self.loaded.is_none() {
            self.loaded = Some(Loaded::open(&self.cfg)?);
        }
        Ok(())
    }

    /// `(channels, height, width)` of the mask the model takes, once loaded.
    pub fn mask_shape(&self) -> Option<(usize, usize, usize)> {
        self.loaded.as_ref().map(|l| l.mask)
    }
}

#[async_trait]
impl VaPolicy for OnnxPolicy {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "onnx",
            format!(
                "ONNX Runtime policy {} (goal mask + joint state → action chunk)",
                self.cfg.model.display()
            ),
            [],
        )
    }

    async fn reset(&mut self) -> Result<()> {
        self.budget.reset();
        Ok(())
    }

    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        let remaining = self.budget.record(input.executed);
        let dt = match self.cfg.dt_ms {
            Some(ms) => {
                Duration::try_from_secs_f64(ms / 1000.0).unwrap_or(Duration::from_millis(20))
            }
            None => input.arm.control_period.max(Duration::from_millis(1)),
        };
        if remaining == Some(0) {
            return policy_io::chunk_from_rows([], remaining, input.arm, self.cfg.units, dt);
        }
        let cfg = self.cfg.clone();
        let loaded = self.loaded.take();
        let state = policy_io::state_vector(input.joints, cfg.units);
        // The mask needs the model's input size: known once loaded.
        let mask_goal = input.mask.clone();
        let (loaded, result) = blocking("onnx policy", move || {
            let mut loaded = match loaded {
                Some(l) => l,
                None => match Loaded::open(&cfg) {
                    Ok(l) => l,
                    Err(e) => return (None, Err(e)),
                },
            };
            let (c, h, w) = loaded.mask;
            let mask = policy_io::mask_image(&mask_goal, c, h, w);
            let r = loaded.infer(&cfg, mask, state);
            (Some(loaded), r)
        })
        .await?;
        self.loaded = loaded;
        let (steps, width, data) = result?;
        let n = steps.min(self.cfg.n_action_steps.unwrap_or(steps));
        let rows = data.chunks_exact(width).take(n);
        policy_io::chunk_from_rows(rows, remaining, input.arm, self.cfg.units, dt)
            .map_err(|e| e.with_context("model", self.cfg.model.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(toml_text: &str) -> std::result::Result<OnnxPolicyConfig, String> {
        toml::from_str(toml_text).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_and_an_empty_state_input() {
        let c = parse("model = \"p.onnx\"").unwrap();
        assert_eq!(c, OnnxPolicyConfig::new("p.onnx"));
        assert_eq!(c.state_input.as_deref(), Some("state"));
        let c = parse("model = \"p.onnx\"\nstate_input = \"\"\nunits = \"radians\"").unwrap();
        assert_eq!(c.state_input, None);
        assert_eq!(c.units, Units::Radians);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused() {
        let e = parse("model = \"p.onnx\"\nmask_size = 3").unwrap_err();
        assert!(e.contains("unknown field `mask_size`"), "{e}");
        let mut c = OnnxPolicyConfig::new("p.onnx");
        c.n_action_steps = Some(0);
        let e = OnnxPolicy::new(c).unwrap_err().to_string();
        assert!(e.contains("`n_action_steps` must be at least 1"), "{e}");
    }
}
