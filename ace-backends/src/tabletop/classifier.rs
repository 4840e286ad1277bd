//! The identity classifier: a small CNN (trained by `tools/perception/train_classifier.py` on
//! crops rendered from the project's scenes, calibrated by temperature scaling) run with ONNX
//! Runtime. Its output is a calibrated probability per class; the manifest beside the model
//! names the classes and records how it was made and how well it is calibrated.

use std::path::{Path, PathBuf};

use ace_core::image::RgbImage;
use ace_core::{Error, Result};
use serde::Deserialize;

use super::crops::{CROP_SIZE, tensor};
use crate::onnx::model::{OnnxModel, TensorData};
use crate::onnx::runtime;

/// What `manifest.json` beside the model says (the keys ace reads).
#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    /// Class names, in the model's output order: cube symbols, `distractor`, `none`.
    pub classes: Vec<String>,
    /// The model file's size, bytes (a truncated or swapped file is refused).
    pub bytes: u64,
    /// The calibration temperature baked into the graph.
    pub temperature: f64,
}

/// A loaded classifier.
#[derive(Debug)]
pub struct Classifier {
    model: OnnxModel,
    manifest: Manifest,
    path: PathBuf,
}

const WHAT: &str = "[grounder] kind = \"tabletop\" classifier";

impl Classifier {
    /// Loads `model` (ONNX) and the `manifest.json` in its directory.
    ///
    /// # Errors
    /// `ConfigInvalid` naming the file when either is missing or malformed, when the model's
    /// size differs from the manifest's, or when its input or output is not the classifier's.
    pub fn load(model: &Path, threads: usize, runtime_library: Option<&Path>) -> Result<Self> {
        let manifest_path = model.with_file_name("manifest.json");
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| {
            Error::config(format!(
                "{WHAT}: cannot read {} (the manifest beside the model): {e}",
                manifest_path.display()
            ))
        })?;
        let manifest: Manifest = serde_json::from_str(&text)
            .map_err(|e| Error::config(format!("{WHAT}: {}: {e}", manifest_path.display())))?;
        let bytes = std::fs::metadata(model)
            .map_err(|e| Error::config(format!("{WHAT}: {}: {e}", model.display())))?
            .len();
        if bytes != manifest.bytes {
            return Err(Error::config(format!(
                "{WHAT}: {} has {bytes} bytes, its manifest says {}: not the model the manifest describes",
                model.display(),
                manifest.bytes
            )));
        }
        let rt = runtime::runtime(runtime_library)?;
        let onnx = OnnxModel::load(&rt, model, threads, WHAT)?;
        onnx.require_input("crops", "the classifier's input")?;
        onnx.require_output("probabilities", "the classifier's output")?;
        Ok(Classifier {
            model: onnx,
            manifest,
            path: model.to_path_buf(),
        })
    }

    /// The class names, in output order.
    pub fn classes(&self) -> &[String] {
        &self.manifest.classes
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Calibrated class probabilities for each crop (each row sums to 1).
    ///
    /// # Errors
    /// `Backend` when the model fails or answers with the wrong shape.
    pub fn classify(&mut self, crops: &[RgbImage]) -> Result<Vec<Vec<f32>>> {
        if crops.is_empty() {
            return Ok(Vec::new());
        }
        let s = CROP_SIZE as usize;
        let mut data = Vec::with_capacity(crops.len() * 3 * s * s);
        for c in crops {
            data.extend(tensor(c));
        }
        let out = self.model.run(
            vec![("crops", TensorData::new([crops.len(), 3, s, s], data))],
            &["probabilities"],
        )?;
        let p = &out[0];
        let k = self.manifest.classes.len();
        if p.shape != [crops.len(), k] {
            return Err(Error::backend(format!(
                "{WHAT} {}: probabilities of shape {:?}, expected [{}, {k}]",
                self.path.display(),
                p.shape,
                crops.len()
            )));
        }
        Ok(p.data.chunks(k).map(<[f32]>::to_vec).collect())
    }
}
