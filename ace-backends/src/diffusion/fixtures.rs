//! Regenerates the weights of the committed parity checkpoints.
//!
//! A tiny LeRobot Diffusion Policy is ~45 MB per ResNet18, too much to commit, so
//! `tools/lerobot/make_diffusion_fixtures.py` fills every parameter with the rule below instead
//! of torch's random init and commits only the checkpoint's small files and a `manifest.json`
//! (name, dtype, shape and sum of every tensor). [`write_model`] writes the same
//! `model.safetensors` from the manifest and proves each tensor's sum matches.

use std::collections::HashMap;
use std::path::Path;

use ace_core::{Error, Result};
use candle_core::{DType, Device, Tensor};
use serde::Deserialize;

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

#[derive(Debug, Deserialize)]
struct Manifest {
    seed: u64,
    tensors: Vec<Entry>,
}

#[derive(Debug, Deserialize)]
struct Entry {
    name: String,
    dtype: String,
    shape: Vec<usize>,
    sum: f64,
}

fn fnv1a64(text: &str) -> u64 {
    text.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// `n` values in `[-1, 1)`, exact in f32: splitmix64's finaliser on a per-tensor stream.
pub fn unit_values(name: &str, seed: u64, n: usize) -> Vec<f64> {
    let base = fnv1a64(name) ^ seed.wrapping_mul(GOLDEN);
    (1..=n as u64)
        .map(|i| {
            let mut z = base.wrapping_add(i.wrapping_mul(GOLDEN));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            2.0 * ((z >> 40) as f64 / (1u64 << 24) as f64) - 1.0
        })
        .collect()
}

/// The fill rule (mirrors `fill_value` in the generator).
pub fn fill(name: &str, shape: &[usize], seed: u64) -> Vec<f32> {
    let n = shape.iter().product::<usize>().max(1);
    let v = unit_values(name, seed, n);
    let map: Box<dyn Fn(f64) -> f64> = if name.ends_with("running_var") {
        Box::new(|v| 1.0 + 0.25 * (v + 1.0))
    } else if name.ends_with("running_mean") || name.ends_with("bias") {
        Box::new(|v| 0.1 * v)
    } else if shape.len() == 1 {
        Box::new(|v| 1.0 + 0.1 * v)
    } else {
        let fan_in: usize = shape[1..].iter().product();
        let bound = (3.0 / fan_in as f64).sqrt();
        Box::new(move |v| v * bound)
    };
    v.into_iter().map(|x| map(x) as f32).collect()
}

/// numpy's `linspace` in f64 (last value exact), as f32.
fn np_linspace(n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![-1.0];
    }
    let step = 2.0 / (n - 1) as f64;
    (0..n)
        .map(|i| {
            if i + 1 == n {
                1.0
            } else {
                -1.0 + i as f64 * step
            }
        })
        .collect()
}

/// SpatialSoftmax's (h·w, 2) grid, x first.
fn pos_grid(h: usize, w: usize) -> Vec<f32> {
    let (xs, ys) = (np_linspace(w), np_linspace(h));
    let mut out = Vec::with_capacity(2 * h * w);
    for y in &ys {
        for x in &xs {
            out.push(*x as f32);
            out.push(*y as f32);
        }
    }
    out
}

/// Writes `<dir>/model.safetensors` from `<dir>/manifest.json`, with the feature-map size of
/// the SpatialSoftmax grids given as `grid_hw` (from the config).
///
/// # Errors
/// [`ace_core::ErrorKind::Backend`] when a regenerated tensor's sum differs from the
/// manifest's (the rule and the generator disagree), or on I/O errors.
pub fn write_model(dir: &Path, grid_hw: (usize, usize)) -> Result<()> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::backend(format!("{}: {e}", path.display())))?;
    let m: Manifest = serde_json::from_str(&text)
        .map_err(|e| Error::backend(format!("{}: {e}", path.display())))?;
    let mut tensors = HashMap::new();
    let err = |e: candle_core::Error| Error::backend(format!("writing the fixture model: {e}"));
    for t in &m.tensors {
        let tensor = if t.name.ends_with("num_batches_tracked") {
            Tensor::zeros(t.shape.as_slice(), DType::I64, &Device::Cpu).map_err(err)?
        } else {
            let data = if t.name.ends_with("pos_grid") {
                pos_grid(grid_hw.0, grid_hw.1)
            } else {
                fill(&t.name, &t.shape, m.seed)
            };
            let sum: f64 = data.iter().map(|v| f64::from(*v)).sum();
            if (sum - t.sum).abs() > 1e-6 * t.sum.abs().max(1.0) {
                return Err(Error::backend(format!(
                    "{}: `{}` sums to {sum}, the manifest says {} (rule out of step with the generator)",
                    path.display(),
                    t.name,
                    t.sum
                )));
            }
            if t.dtype != "float32" {
                return Err(Error::backend(format!(
                    "`{}`: dtype {} not generated",
                    t.name, t.dtype
                )));
            }
            Tensor::from_vec(data, t.shape.as_slice(), &Device::Cpu).map_err(err)?
        };
        tensors.insert(t.name.clone(), tensor);
    }
    candle_core::safetensors::save(&tensors, dir.join("model.safetensors")).map_err(err)
}

/// Copies a committed fixture checkpoint from `src` to `dst` and writes its
/// `model.safetensors` there: a complete LeRobot checkpoint directory.
///
/// # Errors
/// As [`write_model`], or I/O errors naming the file.
pub fn materialize(src: &Path, dst: &Path) -> Result<()> {
    let io = |p: &Path, e: std::io::Error| Error::backend(format!("{}: {e}", p.display()));
    std::fs::create_dir_all(dst).map_err(|e| io(dst, e))?;
    for entry in std::fs::read_dir(src).map_err(|e| io(src, e))? {
        let entry = entry.map_err(|e| io(src, e))?;
        if entry.path().is_file() {
            std::fs::copy(entry.path(), dst.join(entry.file_name()))
                .map_err(|e| io(&entry.path(), e))?;
        }
    }
    let cfg = super::DiffusionConfig::load(&dst.join("config.json"))?;
    let (h, w) = cfg.encoder_input_hw();
    write_model(dst, super::resnet::ResNet18::output_hw(h, w))
}

/// The largest absolute difference between two tensors of the same shape (parity checks).
///
/// # Errors
/// A candle error when the shapes differ.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    if a.dims() != b.dims() {
        candle_core::bail!("shapes differ: {:?} vs {:?}", a.dims(), b.dims());
    }
    (a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()
}
