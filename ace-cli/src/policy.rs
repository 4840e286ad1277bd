//! `ace policy info|bench <dir>`: what a LeRobot Diffusion Policy checkpoint is, and how long
//! its inference takes here.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use ace_backends::diffusion::{
    DiffusionPolicy, LoadOptions, Observation, SchedulerKind, parse_device,
};
use anyhow::Context;
use clap::{Subcommand, ValueEnum};
use serde::Serialize;

/// `ace policy` subcommands.
#[derive(Debug, Subcommand)]
pub(crate) enum PolicyCommand {
    /// A checkpoint's features, shapes and sampler.
    Info {
        /// LeRobot's pretrained_model directory.
        dir: PathBuf,
    },
    /// Times inference: one full `select_action` with an empty action queue (encode the
    /// observations, denoise, unnormalise), the encoder alone and one UNet call.
    Bench {
        /// LeRobot's pretrained_model directory.
        dir: PathBuf,
        /// Sampler (default: the checkpoint's).
        #[arg(long, value_enum)]
        scheduler: Option<Sampler>,
        /// Denoising steps (default: the checkpoint's).
        #[arg(long)]
        steps: Option<usize>,
        /// Timed repetitions.
        #[arg(long, default_value_t = 10)]
        iters: usize,
        /// Untimed repetitions first.
        #[arg(long, default_value_t = 2)]
        warmup: usize,
        /// cpu, cuda, cuda:N or metal.
        #[arg(long, default_value = "cpu")]
        device: String,
        /// Write the timings as JSON to this file (`-` for stdout).
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// A sampler on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum Sampler {
    /// Deterministic implicit sampling.
    Ddim,
    /// Ancestral sampling.
    Ddpm,
}

#[derive(Debug, Serialize)]
struct Timing {
    checkpoint: String,
    scheduler: String,
    steps: usize,
    threads: usize,
    parameters: usize,
    load_ms: f64,
    select_action_ms: Stats,
    encoder_ms: Stats,
    unet_call_ms: Stats,
}

#[derive(Debug, Serialize)]
struct Stats {
    p50: f64,
    mean: f64,
    min: f64,
    n: usize,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Stats {
        p50: v[n / 2],
        mean: v.iter().sum::<f64>() / n as f64,
        min: v[0],
        n,
    }
}

pub(crate) fn policy(cmd: PolicyCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        PolicyCommand::Info { dir } => {
            let p = DiffusionPolicy::load(&dir, &LoadOptions::default())?;
            print_info(&p);
            Ok(ExitCode::SUCCESS)
        }
        PolicyCommand::Bench {
            dir,
            scheduler,
            steps,
            iters,
            warmup,
            device,
            json,
        } => {
            anyhow::ensure!(iters > 0, "--iters must be at least 1");
            let opts = LoadOptions {
                device: parse_device(&device)?,
                scheduler: scheduler.map(|s| match s {
                    Sampler::Ddim => SchedulerKind::Ddim,
                    Sampler::Ddpm => SchedulerKind::Ddpm,
                }),
                inference_steps: steps,
                seed: 0,
            };
            let t0 = Instant::now();
            let mut p = DiffusionPolicy::load(&dir, &opts)?;
            let load_ms = t0.elapsed().as_secs_f64() * 1e3;
            let t = bench(&mut p, iters, warmup, load_ms)?;
            eprintln!(
                "{}: {} parameters, {} x{} on {} threads: select_action p50 {:.1} ms (mean {:.1}, \
                 min {:.1}), encoder {:.1} ms, one UNet call {:.2} ms, load {:.0} ms",
                t.checkpoint,
                t.parameters,
                t.scheduler,
                t.steps,
                t.threads,
                t.select_action_ms.p50,
                t.select_action_ms.mean,
                t.select_action_ms.min,
                t.encoder_ms.p50,
                t.unet_call_ms.p50,
                t.load_ms
            );
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&t)?;
                if path.as_os_str() == "-" {
                    println!("{text}");
                } else {
                    std::fs::write(&path, text)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A fixed synthetic observation: mid-grey images and a zero state.
fn observation(p: &DiffusionPolicy) -> Observation {
    Observation {
        images: p
            .image_features()
            .iter()
            .map(|(_, f)| vec![0.5f32; f.shape.iter().product()])
            .collect(),
        state: vec![0.0; p.config().state_dim().unwrap_or(0)],
    }
}

fn bench(
    p: &mut DiffusionPolicy,
    iters: usize,
    warmup: usize,
    load_ms: f64,
) -> anyhow::Result<Timing> {
    let obs = observation(p);
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let mut full = Vec::new();
    for i in 0..warmup + iters {
        p.reset();
        let t = Instant::now();
        p.select_action(&obs, None)?;
        if i >= warmup {
            full.push(ms(t));
        }
    }
    let mut enc = Vec::new();
    let mut unet = Vec::new();
    let cfg = p.config().clone();
    let noise = candle_core::Tensor::zeros(
        (1, cfg.horizon, cfg.action_dim()),
        candle_core::DType::F32,
        &candle_core::Device::Cpu,
    )?;
    for i in 0..warmup + iters {
        let t = Instant::now();
        let cond = p.global_condition()?;
        let e = ms(t);
        let t = Instant::now();
        p.unet()
            .forward(&noise.to_device(cond.device())?, 50, &cond)?;
        if i >= warmup {
            enc.push(e);
            unet.push(ms(t));
        }
    }
    Ok(Timing {
        checkpoint: p.dir().display().to_string(),
        scheduler: format!("{:?}", cfg.noise_scheduler_type).to_uppercase(),
        steps: cfg.inference_steps(),
        threads: candle_core::utils::get_num_threads(),
        parameters: p.parameters(),
        load_ms,
        select_action_ms: stats(full),
        encoder_ms: stats(enc),
        unet_call_ms: stats(unet),
    })
}

fn print_info(p: &DiffusionPolicy) {
    let c = p.config();
    println!("{}", p.dir().display());
    println!(
        "  type            diffusion ({} parameters)",
        p.parameters()
    );
    println!("  inputs");
    for (name, f) in c.input_features.iter() {
        println!("    {name:<32} {:?} {:?}", f.kind, f.shape);
    }
    println!("  outputs");
    for (name, f) in c.output_features.iter() {
        println!("    {name:<32} {:?} {:?}", f.kind, f.shape);
    }
    let norm: Vec<String> = c
        .normalization_mapping
        .iter()
        .map(|(k, v)| format!("{k}={v:?}"))
        .collect();
    println!("  normalisation   {}", norm.join(", "));
    println!(
        "  queues          n_obs_steps {}, horizon {}, n_action_steps {}",
        c.n_obs_steps, c.horizon, c.n_action_steps
    );
    println!(
        "  encoder         {} with {}, {} keypoints, crop {:?}, {}",
        c.vision_backbone,
        if c.use_group_norm {
            "GroupNorm"
        } else {
            "BatchNorm"
        },
        c.spatial_softmax_num_keypoints,
        c.crop_shape,
        if c.use_separate_rgb_encoder_per_camera {
            "one per camera"
        } else {
            "shared by the cameras"
        }
    );
    println!(
        "  unet            down_dims {:?}, kernel {}, {} groups, step embedding {}, FiLM {}",
        c.down_dims,
        c.kernel_size,
        c.n_groups,
        c.diffusion_step_embed_dim,
        if c.use_film_scale_modulation {
            "scale+bias"
        } else {
            "bias"
        }
    );
    println!(
        "  sampler         {:?}, {} of {} steps, {:?} betas, predicts {:?}, clip {}",
        c.noise_scheduler_type,
        c.inference_steps(),
        c.num_train_timesteps,
        c.beta_schedule,
        c.prediction_type,
        if c.clip_sample {
            format!("±{}", c.clip_sample_range)
        } else {
            "off".into()
        }
    );
}
