//! The Diffusion Policy's networks in ONNX Runtime, from the export that
//! `tools/lerobot/export_diffusion_onnx.py` writes beside a checkpoint:
//!
//! - `export.json`: the format tag, the files, and the size and CRC-32 of the `model.safetensors`
//!   it was exported from (an export left behind by a retrained checkpoint is refused, not run);
//! - `rgb_encoder.<i>.onnx` per camera (or one shared): `images` f32[N,3,H,W], normalised as the
//!   preprocessor leaves them → `features` f32[N,2K]. The centre crop is inside the graph; the
//!   resize (a `resize_shape` in the config) is not — torch's exporter has no antialiased
//!   bilinear resize — so it runs here first, the same code as the candle engine's, and `H×W`
//!   is the resized size;
//! - `unet.onnx`: `sample` f32[1,T,A], `timestep` f32[1], `global_cond` f32[1,D] →
//!   `model_output` f32[1,T,A].

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ace_core::{Error, Result};
use candle_core::{Device, Tensor};
use serde::Deserialize;

use super::config::{DiffusionConfig, Feature};
use super::networks::OnnxEngine;
use super::policy::tensor_err;
use crate::onnx::model::{OnnxModel, TensorData, TensorSpec};

/// The `format` of `export.json` this build reads.
pub const EXPORT_FORMAT: &str = "ace-diffusion-onnx/1";

const REEXPORT: &str = "re-run tools/lerobot/export_diffusion_onnx.py on the checkpoint";

#[derive(Debug, Deserialize)]
struct ExportManifest {
    format: String,
    checkpoint: Stamp,
    encoders: Vec<String>,
    unet: String,
}

#[derive(Debug, Deserialize, PartialEq, Eq)]
struct Stamp {
    bytes: u64,
    crc32: u32,
}

/// Size and CRC-32 (IEEE, as Python's `zlib.crc32`) of a file, read in 1 MiB blocks.
fn stamp(path: &Path) -> Result<Stamp> {
    let mut f = std::fs::File::open(path)
        .map_err(|e| Error::config(format!("cannot read {}: {e}", path.display())))?;
    let mut h = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = f
            .read(&mut buf)
            .map_err(|e| Error::config(format!("cannot read {}: {e}", path.display())))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok(Stamp {
        bytes,
        crc32: h.finalize(),
    })
}

/// Sessions for the encoders and the UNet (ONNX Runtime's `run` needs `&mut`; the policy is
/// used from one thread at a time, so the locks never contend).
#[derive(Debug)]
pub(crate) struct OnnxNetworks {
    resize: Option<(usize, usize)>,
    encoders: Vec<Mutex<OnnxModel>>,
    unet: Mutex<OnnxModel>,
}

fn bad(file: &Path, what: String) -> Error {
    Error::config(format!("{}: {what}; {REEXPORT}", file.display()))
}

/// The spec's dimensions agree with `want` (`None` = any, for a batch axis).
fn check_shape(file: &Path, s: &TensorSpec, want: &[Option<usize>]) -> Result<()> {
    let fits = s.shape.len() == want.len()
        && s.shape.iter().zip(want).all(|(&got, w)| match w {
            Some(w) => got < 0 || got as usize == *w,
            None => true,
        });
    if fits {
        return Ok(());
    }
    let want: Vec<String> = want
        .iter()
        .map(|w| w.map_or("N".into(), |w| w.to_string()))
        .collect();
    Err(bad(
        file,
        format!(
            "`{s}` does not fit the checkpoint's config, which needs [{}]",
            want.join(",")
        ),
    ))
}

impl OnnxNetworks {
    /// Loads and checks the export for the checkpoint in `checkpoint`.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the file: no export (saying how to make
    /// one), an unknown format, an export of another `model.safetensors`, a missing graph, or
    /// a graph whose inputs or outputs do not fit the config; the runtime's errors as in
    /// [`crate::onnx::runtime::runtime`].
    pub(crate) fn load(
        checkpoint: &Path,
        cfg: &DiffusionConfig,
        images: &[(String, Feature)],
        engine: &OnnxEngine,
    ) -> Result<Self> {
        let dir: PathBuf = engine
            .dir
            .clone()
            .unwrap_or_else(|| checkpoint.join("onnx"));
        let manifest_path = dir.join("export.json");
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| {
            Error::config(format!(
                "engine = \"onnx\" needs an ONNX export of the checkpoint, and {} cannot be read \
                 ({e}); make one with `tools/lerobot/export_diffusion_onnx.py {}`",
                manifest_path.display(),
                checkpoint.display()
            ))
        })?;
        let m: ExportManifest = serde_json::from_str(&text)
            .map_err(|e| Error::config(format!("{}: {e}", manifest_path.display())))?;
        if m.format != EXPORT_FORMAT {
            return Err(bad(
                &manifest_path,
                format!("format `{}`; this build reads `{EXPORT_FORMAT}`", m.format),
            ));
        }
        let weights = checkpoint.join("model.safetensors");
        let now = stamp(&weights)?;
        if now != m.checkpoint {
            return Err(bad(
                &manifest_path,
                format!(
                    "exported from a model.safetensors of {} bytes with CRC-32 {:08x}, and {} is \
                     {} bytes with CRC-32 {:08x}",
                    m.checkpoint.bytes,
                    m.checkpoint.crc32,
                    weights.display(),
                    now.bytes,
                    now.crc32
                ),
            ));
        }
        let want_encoders = if cfg.use_separate_rgb_encoder_per_camera {
            images.len()
        } else {
            1
        };
        if m.encoders.len() != want_encoders {
            return Err(bad(
                &manifest_path,
                format!(
                    "{} encoder graphs listed; the config has {want_encoders}",
                    m.encoders.len()
                ),
            ));
        }
        let rt = crate::onnx::runtime::runtime(engine.runtime_library.as_deref())?;
        let features = 2 * cfg.spatial_softmax_num_keypoints;
        let resize = cfg.resize_shape.map(|[h, w]| (h, w));
        let mut encoders = Vec::with_capacity(want_encoders);
        for (i, file) in m.encoders.iter().enumerate() {
            let path = dir.join(file);
            let model = OnnxModel::load(&rt, &path, engine.threads, "diffusion encoder")?;
            let (_, f) = &images[i];
            let c = f.shape[0];
            let (h, w) = resize.unwrap_or((f.shape[1], f.shape[2]));
            check_shape(
                &path,
                model.require_input("images", "encoder input")?,
                &[None, Some(c), Some(h), Some(w)],
            )?;
            check_shape(
                &path,
                model.require_output("features", "encoder output")?,
                &[None, Some(features)],
            )?;
            encoders.push(Mutex::new(model));
        }
        let path = dir.join(&m.unet);
        let unet = OnnxModel::load(&rt, &path, engine.threads, "diffusion UNet")?;
        let (t, a) = (cfg.horizon, cfg.action_dim());
        let per_step = cfg.state_dim().unwrap_or(0) + images.len() * features;
        let io = [
            ("sample", vec![Some(1), Some(t), Some(a)]),
            ("timestep", vec![Some(1)]),
            (
                "global_cond",
                vec![Some(1), Some(per_step * cfg.n_obs_steps)],
            ),
        ];
        for (name, want) in &io {
            check_shape(&path, unet.require_input(name, "UNet input")?, want)?;
        }
        check_shape(
            &path,
            unet.require_output("model_output", "UNet output")?,
            &[Some(1), Some(t), Some(a)],
        )?;
        Ok(OnnxNetworks {
            resize,
            encoders,
            unet: Mutex::new(unet),
        })
    }

    pub(crate) fn encode(&self, cam: usize, images: &Tensor) -> Result<Tensor> {
        let model = &self.encoders[cam.min(self.encoders.len() - 1)];
        let images = match self.resize {
            Some((h, w)) => super::resize::resize_bilinear_antialias(images, h, w)
                .map_err(tensor_err("resizing for the ONNX encoder"))?,
            None => images.clone(),
        };
        let out = run(model, vec![("images", data(&images)?)], "features")?;
        to_tensor(out)
    }

    pub(crate) fn denoise(&self, sample: &Tensor, t: usize, cond: &Tensor) -> Result<Tensor> {
        let out = run(
            &self.unet,
            vec![
                ("sample", data(sample)?),
                ("timestep", TensorData::new([1], vec![t as f32])),
                ("global_cond", data(cond)?),
            ],
            "model_output",
        )?;
        to_tensor(out)
    }
}

fn data(t: &Tensor) -> Result<TensorData> {
    let values = t
        .flatten_all()
        .and_then(|f| f.to_vec1::<f32>())
        .map_err(tensor_err("an ONNX input"))?;
    Ok(TensorData::new(t.dims(), values))
}

fn to_tensor(t: TensorData) -> Result<Tensor> {
    Tensor::from_vec(t.data, t.shape, &Device::Cpu).map_err(tensor_err("an ONNX output"))
}

fn run(model: &Mutex<OnnxModel>, inputs: Vec<(&str, TensorData)>, out: &str) -> Result<TensorData> {
    let mut model = model
        .lock()
        .map_err(|_| Error::unexpected("diffusion policy (onnx): a session lock is poisoned"))?;
    model
        .run(inputs, &[out])?
        .pop()
        .ok_or_else(|| Error::unexpected("diffusion policy (onnx): no output"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stamp_is_zlibs_crc32() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        // zlib.crc32(b"123456789") == 0xcbf43926, the CRC-32 check value
        std::fs::write(&p, b"123456789").unwrap();
        assert_eq!(
            stamp(&p).unwrap(),
            Stamp {
                bytes: 9,
                crc32: 0xcbf4_3926
            }
        );
    }
}
