//! `ace policy info|bench <dir>`: what a LeRobot Diffusion Policy checkpoint is, and how long
//! its inference takes here.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use ace_backends::diffusion::{
    DiffusionPolicy, Engine, LoadOptions, Observation, OnnxEngine, SchedulerKind, parse_device,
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
    /// Times inference: `select_action` on a fresh episode, an inference on observations never
    /// encoded before (LeRobot's per-inference work), ACE's per-`act` inference, the encoders
    /// alone and one UNet call.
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
        /// What runs the networks: candle, or ONNX Runtime on the checkpoint's export
        /// (tools/lerobot/export_diffusion_onnx.py).
        #[arg(long, value_enum, default_value = "candle")]
        engine: EngineArg,
        /// `--engine onnx`: intra-op threads per session (0 = one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// `--engine onnx`: the export's directory (default: onnx/ in the checkpoint).
        #[arg(long)]
        onnx_dir: Option<PathBuf>,
        /// Write the timings as JSON to this file (`-` for stdout).
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// An engine on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum EngineArg {
    /// candle on model.safetensors.
    Candle,
    /// ONNX Runtime on the checkpoint's ONNX export.
    Onnx,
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
    engine: String,
    scheduler: String,
    steps: usize,
    threads: usize,
    parameters: usize,
    load_ms: f64,
    /// `select_action` on a fresh episode: one observation, repeated n_obs_steps times.
    select_action_ms: Stats,
    /// An inference on n_obs_steps distinct observations none of which was encoded before:
    /// the work LeRobot does on every inference.
    fresh_inference_ms: Stats,
    /// ACE's loop: one inference per `act`, the previous observation already encoded.
    act_ms: Stats,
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
            engine,
            threads,
            onnx_dir,
            json,
        } => {
            anyhow::ensure!(iters > 0, "--iters must be at least 1");
            let engine = match engine {
                EngineArg::Candle => {
                    anyhow::ensure!(
                        threads == 0 && onnx_dir.is_none(),
                        "--threads and --onnx-dir are for --engine onnx (candle's threads: RAYON_NUM_THREADS)"
                    );
                    Engine::Candle
                }
                EngineArg::Onnx => Engine::Onnx(OnnxEngine {
                    dir: onnx_dir,
                    threads,
                    runtime_library: None,
                }),
            };
            let opts = LoadOptions {
                device: parse_device(&device)?,
                scheduler: scheduler.map(|s| match s {
                    Sampler::Ddim => SchedulerKind::Ddim,
                    Sampler::Ddpm => SchedulerKind::Ddpm,
                }),
                inference_steps: steps,
                seed: 0,
                engine,
            };
            let t0 = Instant::now();
            let mut p = DiffusionPolicy::load(&dir, &opts)?;
            let load_ms = t0.elapsed().as_secs_f64() * 1e3;
            let t = bench(&mut p, iters, warmup, load_ms)?;
            eprintln!(
                "{} ({}): {} parameters, {} x{} on {} threads (p50 of {iters}): select_action on a fresh \
                 episode {:.1} ms, inference on fresh observations {:.1} ms, ACE act {:.1} ms, \
                 encoder {:.1} ms, one UNet call {:.2} ms, load {:.0} ms",
                t.checkpoint,
                t.engine,
                t.parameters,
                t.scheduler,
                t.steps,
                t.threads,
                t.select_action_ms.p50,
                t.fresh_inference_ms.p50,
                t.act_ms.p50,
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
    let other = Observation {
        images: obs
            .images
            .iter()
            .map(|i| i.iter().map(|v| 1.0 - v * 0.5).collect())
            .collect(),
        state: obs.state.iter().map(|v| v + 1.0).collect(),
    };
    let (mut full, mut fresh, mut act) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..warmup + iters {
        p.reset();
        let t = Instant::now();
        p.select_action(&obs, None)?;
        let first = ms(t);
        p.reset();
        for _ in 1..p.config().n_obs_steps {
            p.push_observation(&obs)?;
        }
        let t = Instant::now();
        p.predict_chunk(&other, None)?;
        let f = ms(t);
        let t = Instant::now();
        p.predict_chunk(&obs, None)?;
        if i >= warmup {
            act.push(ms(t));
            full.push(first);
            fresh.push(f);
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
    let cond = p.global_condition()?;
    for i in 0..warmup + iters {
        // every queued image through its camera's encoder (no feature cache)
        let t = Instant::now();
        for cam in 0..p.image_features().len() {
            p.encode(cam, &p.queued_images(cam)?)?;
        }
        let e = ms(t);
        let t = Instant::now();
        p.denoise(&noise.to_device(cond.device())?, 50, &cond)?;
        if i >= warmup {
            enc.push(e);
            unet.push(ms(t));
        }
    }
    Ok(Timing {
        checkpoint: p.dir().display().to_string(),
        engine: p.engine().name().into(),
        scheduler: format!("{:?}", cfg.noise_scheduler_type).to_uppercase(),
        steps: cfg.inference_steps(),
        threads: match p.engine() {
            Engine::Onnx(o) if o.threads > 0 => o.threads,
            Engine::Onnx(_) => std::thread::available_parallelism().map_or(1, |n| n.get()),
            Engine::Candle => candle_core::utils::get_num_threads(),
        },
        parameters: p.parameters(),
        load_ms,
        select_action_ms: stats(full),
        fresh_inference_ms: stats(fresh),
        act_ms: stats(act),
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
