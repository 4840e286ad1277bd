//! `ace record --action-noise`: demonstrations that show how to recover (DART, Laskey et al.
//! 2017).
//!
//! A policy cloned from clean demonstrations only ever saw the expert's own states; its first
//! small error takes it somewhere no demonstration went, and its errors compound (#19 measured
//! this: 2–5° open loop, 0 of 50 grasps closed loop). Here the arm executes the expert's command
//! plus a slowly wandering offset, while the dataset records the expert's clean command: the
//! states drift off the expert's path and the labels say how to get back.
//!
//! The offset is an Ornstein–Uhlenbeck process per arm joint (stationary standard deviation
//! `sigma`, correlation time [`TAU_S`]); the gripper is never perturbed, so a grasp fails only
//! when the arm is off, as the policy's would.

use ace_backends::rng::SeededRng;
use ace_core::JointCommand;

/// Correlation time of the offset, seconds: slow enough to carry the arm centimetres off its
/// path (white noise at 30 Hz would be filtered out by the servo loop and teach nothing), fast
/// enough to change several times in a 9-second primitive.
pub(crate) const TAU_S: f64 = 0.5;

/// The wandering offset added to the arm joints of each executed command.
#[derive(Debug, Clone)]
pub(crate) struct ActionNoise {
    sigma: f64,
    rho: f64,
    offset: Vec<f64>,
    rng: SeededRng,
}

impl ActionNoise {
    /// Noise of stationary standard deviation `sigma_rad` per joint, stepped every `dt_s`; the
    /// offset starts at zero (the first frames are the expert's).
    pub(crate) fn new(sigma_rad: f64, dt_s: f64, seed: u64) -> Self {
        ActionNoise {
            sigma: sigma_rad,
            rho: (-dt_s / TAU_S).exp(),
            offset: Vec::new(),
            rng: SeededRng::new(seed),
        }
    }

    /// The command to execute for the expert's `cmd`: its joints moved by the offset after one
    /// more step of the process, its gripper as it is.
    pub(crate) fn perturb(&mut self, cmd: &JointCommand) -> JointCommand {
        self.offset.resize(cmd.positions.len(), 0.0);
        let kick = self.sigma * (1.0 - self.rho * self.rho).sqrt();
        for o in &mut self.offset {
            *o = self.rho * *o + kick * self.rng.gaussian_pair().0;
        }
        JointCommand {
            positions: cmd
                .positions
                .iter()
                .zip(&self.offset)
                .map(|(q, o)| q + o)
                .collect(),
            gripper: cmd.gripper,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd() -> JointCommand {
        JointCommand {
            positions: vec![0.1, -0.2, 0.3, 0.4, 0.0],
            gripper: Some(0.5),
        }
    }

    /// The offset has the standard deviation asked for, is correlated over `TAU_S`, never
    /// touches the gripper, and repeats for a seed.
    #[test]
    fn wanders_with_the_asked_spread_and_keeps_the_gripper() {
        let sigma = 0.05;
        let dt = 1.0 / 30.0;
        let mut n = ActionNoise::new(sigma, dt, 3);
        let base = cmd();
        let offsets: Vec<f64> = (0..60_000)
            .map(|_| {
                let out = n.perturb(&base);
                assert_eq!(out.gripper, base.gripper);
                assert_eq!(out.positions.len(), base.positions.len());
                out.positions[1] - base.positions[1]
            })
            .collect();
        let var = offsets.iter().map(|o| o * o).sum::<f64>() / offsets.len() as f64;
        assert!(
            (var.sqrt() - sigma).abs() < 0.1 * sigma,
            "std {} for sigma {sigma}",
            var.sqrt()
        );
        // One correlation time apart, an OU process keeps e^-1 of its correlation.
        let lag = (TAU_S / dt).round() as usize;
        let cov = offsets
            .iter()
            .zip(&offsets[lag..])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / (offsets.len() - lag) as f64;
        let r = cov / var;
        assert!((r - (-1.0f64).exp()).abs() < 0.1, "correlation {r} at τ");
        let mut again = ActionNoise::new(sigma, dt, 3);
        let first = again.perturb(&base);
        let mut n2 = ActionNoise::new(sigma, dt, 3);
        assert_eq!(n2.perturb(&base), first);
        // Starting from zero, the first step is small: the episode begins on the expert's path.
        assert!(
            first
                .positions
                .iter()
                .zip(&base.positions)
                .all(|(a, b)| (a - b).abs() < sigma)
        );
    }

    #[test]
    fn zero_sigma_is_the_expert() {
        let mut n = ActionNoise::new(0.0, 0.02, 1);
        assert_eq!(n.perturb(&cmd()), cmd());
    }
}
