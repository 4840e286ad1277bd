//! The DDPM and DDIM samplers as diffusers 0.39 runs them for LeRobot (timestep spacing
//! "leading", DDPM variance "fixed_small", DDIM with eta = 0 and `set_alpha_to_one`).
//!
//! The schedule is built in f32 like diffusers' tensors (the cumulative product accumulates in
//! f64, as torch's CPU `cumprod` does) so the same noise gives the same actions.

use candle_core::{Result, Tensor};

use super::config::{BetaSchedule, DiffusionConfig, PredictionType, SchedulerKind};

/// A configured sampler.
#[derive(Debug, Clone)]
pub struct Scheduler {
    kind: SchedulerKind,
    prediction: PredictionType,
    clip: Option<f64>,
    alphas_cumprod: Vec<f32>,
    train_steps: usize,
    timesteps: Vec<usize>,
}

/// `betas_for_alpha_bar` with the cosine transform, in f64, then stored as f32.
fn squaredcos_cap_v2(n: usize) -> Vec<f32> {
    let alpha_bar = |t: f64| {
        ((t + 0.008) / 1.008 * std::f64::consts::PI / 2.0)
            .cos()
            .powi(2)
    };
    (0..n)
        .map(|i| {
            let (t1, t2) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
            (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999) as f32
        })
        .collect()
}

/// torch.linspace in f32.
fn linspace(start: f64, end: f64, n: usize) -> Vec<f32> {
    if n == 1 {
        return vec![start as f32];
    }
    let step = (end - start) / (n - 1) as f64;
    // torch fills the first half from the start and the second half from the end
    (0..n)
        .map(|i| {
            if i < n / 2 {
                (start + step * i as f64) as f32
            } else {
                (end - step * (n - 1 - i) as f64) as f32
            }
        })
        .collect()
}

impl Scheduler {
    /// The sampler a config asks for, optionally overriding its type and step count.
    pub fn new(cfg: &DiffusionConfig, kind: SchedulerKind, inference_steps: usize) -> Self {
        let n = cfg.num_train_timesteps;
        let betas = match cfg.beta_schedule {
            BetaSchedule::SquaredcosCapV2 => squaredcos_cap_v2(n),
            BetaSchedule::Linear => linspace(cfg.beta_start, cfg.beta_end, n),
            BetaSchedule::ScaledLinear => linspace(cfg.beta_start.sqrt(), cfg.beta_end.sqrt(), n)
                .into_iter()
                .map(|b| b * b)
                .collect(),
        };
        let mut acc = 1f64;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                acc *= f64::from(1.0f32 - b);
                acc as f32
            })
            .collect();
        // "leading" spacing: (0..steps) * (n / steps), descending
        let ratio = n / inference_steps;
        let timesteps = (0..inference_steps).rev().map(|i| i * ratio).collect();
        Scheduler {
            kind,
            prediction: cfg.prediction_type,
            clip: cfg.clip_sample.then_some(cfg.clip_sample_range),
            alphas_cumprod,
            train_steps: n,
            timesteps,
        }
    }

    /// The timesteps to denoise from, first to last.
    pub fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    /// Whether `step` at index `i` takes a variance-noise draw (DDPM with t > 0).
    pub fn needs_noise(&self, t: usize) -> bool {
        self.kind == SchedulerKind::Ddpm && t > 0
    }

    fn prev_timestep(&self, index: usize) -> Option<usize> {
        match self.kind {
            SchedulerKind::Ddpm => self.timesteps.get(index + 1).copied(),
            SchedulerKind::Ddim => {
                let t = self.timesteps[index];
                t.checked_sub(self.train_steps / self.timesteps.len())
            }
        }
    }

    /// One reverse step from timestep index `index`; `noise` is the DDPM variance draw (same
    /// shape as `sample`), required exactly when [`Scheduler::needs_noise`].
    pub fn step(
        &self,
        model_output: &Tensor,
        index: usize,
        sample: &Tensor,
        noise: Option<&Tensor>,
    ) -> Result<Tensor> {
        let t = self.timesteps[index];
        let a_t = self.alphas_cumprod[t];
        let a_prev = self
            .prev_timestep(index)
            .map_or(1.0f32, |p| self.alphas_cumprod[p]);
        let b_t = 1.0 - a_t;
        let (x0, eps) = match self.prediction {
            PredictionType::Epsilon => {
                let x0 =
                    ((sample - (model_output * f64::from(b_t.sqrt()))?)? / f64::from(a_t.sqrt()))?;
                (x0, Some(model_output.clone()))
            }
            PredictionType::Sample => (model_output.clone(), None),
        };
        let x0 = match self.clip {
            Some(r) => x0.clamp(-r as f32, r as f32)?,
            None => x0,
        };
        match self.kind {
            SchedulerKind::Ddpm => {
                let b_prev = 1.0 - a_prev;
                let alpha_t = a_t / a_prev;
                let beta_t = 1.0 - alpha_t;
                let c0 = a_prev.sqrt() * beta_t / b_t;
                let cs = alpha_t.sqrt() * b_prev / b_t;
                let mut prev = ((&x0 * f64::from(c0))? + (sample * f64::from(cs))?)?;
                if self.needs_noise(t) {
                    let var = (b_prev / b_t * beta_t).max(1e-20);
                    let noise = noise.ok_or_else(|| {
                        candle_core::Error::Msg(format!("DDPM step t={t} needs a noise draw"))
                    })?;
                    prev = (prev + (noise * f64::from(var.sqrt()))?)?;
                }
                Ok(prev)
            }
            SchedulerKind::Ddim => {
                // with sample prediction, epsilon is recovered from the *unclipped* x0
                let eps = match eps {
                    Some(e) => e,
                    None => {
                        ((sample - (model_output * f64::from(a_t.sqrt()))?)?
                            / f64::from(b_t.sqrt()))?
                    }
                };
                let dir = (eps * f64::from((1.0 - a_prev).sqrt()))?;
                (x0 * f64::from(a_prev.sqrt()))? + dir
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_betas_match_diffusers_first_and_last() {
        // diffusers 0.39 DDPMScheduler(beta_schedule="squaredcos_cap_v2").betas[[0, 99]]
        let b = squaredcos_cap_v2(100);
        assert!((b[0] - 6.312_816e-4).abs() < 1e-9, "{}", b[0]);
        assert_eq!(b[99], 0.999);
    }

    #[test]
    fn leading_spacing_gives_diffusers_timesteps() {
        let t: Vec<usize> = (0..10).rev().map(|i| i * 10).collect();
        assert_eq!(t, [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(linspace(0.0, 1.0, 5), [0.0, 0.25, 0.5, 0.75, 1.0]);
    }
}
