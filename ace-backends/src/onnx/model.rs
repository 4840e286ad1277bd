//! One ONNX model file as a session: loading with clear errors, the signature checks the
//! backends make at load time, and running on plain `f32` buffers.

use std::fmt;
use std::path::{Path, PathBuf};

use ace_core::{Error, Result};
use ort::session::Session;
use ort::value::{Tensor, TensorElementType};

use super::runtime::Runtime;

/// One input or output of a model: name, element type and shape (`-1` for a dynamic dimension).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// The name in the graph.
    pub name: String,
    /// The element type (`f32`, `i64`, …); `None` for a sequence or map.
    pub element: Option<String>,
    /// The dimensions, `-1` where the model leaves one open.
    pub shape: Vec<i64>,
    f32: bool,
}

impl TensorSpec {
    /// Whether the element type is `f32`.
    pub fn is_f32(&self) -> bool {
        self.f32
    }

    /// The dimensions when every one of them is fixed.
    pub fn static_shape(&self) -> Option<Vec<usize>> {
        self.shape
            .iter()
            .map(|&d| usize::try_from(d).ok().filter(|&d| d > 0))
            .collect()
    }

    /// Dimension `axis`: the model's when fixed, else `configured` (the config key `key`).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming `key` when the model fixes the dimension to
    /// another value, or leaves it open and the config does not set it.
    pub fn dim_or(&self, axis: usize, configured: Option<usize>, key: &str) -> Result<usize> {
        let fixed = self
            .shape
            .get(axis)
            .and_then(|&d| usize::try_from(d).ok())
            .filter(|&d| d > 0);
        match (fixed, configured) {
            (Some(m), Some(c)) if m != c => Err(Error::config(format!(
                "`{key}` = {c} but the model's input `{self}` has {m} there"
            ))),
            (Some(m), _) => Ok(m),
            (None, Some(c)) => Ok(c),
            (None, None) => Err(Error::config(format!(
                "the model's input `{self}` leaves dimension {axis} open; set `{key}`"
            ))),
        }
    }
}

impl fmt::Display for TensorSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let dims: Vec<String> = self
            .shape
            .iter()
            .map(|d| if *d < 0 { "?".into() } else { d.to_string() })
            .collect();
        write!(
            f,
            "{} {}[{}]",
            self.name,
            self.element.as_deref().unwrap_or("non-tensor"),
            dims.join(",")
        )
    }
}

fn spec(outlet: &ort::value::Outlet) -> TensorSpec {
    let dtype = outlet.dtype();
    TensorSpec {
        name: outlet.name().to_string(),
        element: dtype.tensor_type().map(|t| t.to_string()),
        shape: dtype
            .tensor_shape()
            .map(|s| s.iter().copied().collect())
            .unwrap_or_default(),
        f32: dtype.tensor_type() == Some(TensorElementType::Float32),
    }
}

fn list(specs: &[TensorSpec]) -> String {
    specs
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// An `f32` tensor handed to or returned by [`OnnxModel::run`].
#[derive(Debug, Clone, PartialEq)]
pub struct TensorData {
    /// The dimensions.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub data: Vec<f32>,
}

impl TensorData {
    /// A tensor of `shape` holding `data` (row-major).
    pub fn new(shape: impl Into<Vec<usize>>, data: Vec<f32>) -> Self {
        TensorData {
            shape: shape.into(),
            data,
        }
    }
}

/// A loaded model: its session, file and signature.
pub struct OnnxModel {
    session: Session,
    path: PathBuf,
    what: &'static str,
    inputs: Vec<TensorSpec>,
    outputs: Vec<TensorSpec>,
}

impl fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OnnxModel")
            .field("path", &self.path)
            .field("inputs", &list(&self.inputs))
            .field("outputs", &list(&self.outputs))
            .finish()
    }
}

impl OnnxModel {
    /// Loads `path` in the runtime with `threads` intra-op threads (0 = ONNX Runtime's default,
    /// one per core). `what` names the model in errors, e.g. `"[policy] kind = \"onnx\" model"`.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the file when it is missing, and
    /// [`ace_core::ErrorKind::Backend`] naming it when ONNX Runtime cannot load it.
    pub fn load(rt: &Runtime, path: &Path, threads: usize, what: &'static str) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::config(format!(
                "{what} `{}` does not exist or is not a file",
                path.display()
            ))
            .with_operation("onnx load"));
        }
        let fail = |e: String| {
            Error::backend(format!(
                "ONNX Runtime cannot load {what} `{}`: {e}",
                path.display()
            ))
            .with_operation("onnx load")
        };
        let session = Session::builder(rt.environment())
            .map_err(|e| fail(e.to_string()))?
            .with_intra_threads(threads)
            .map_err(|e| fail(e.to_string()))?
            .commit_from_file(path)
            .map_err(|e| fail(e.to_string()))?;
        let inputs = session.inputs().iter().map(spec).collect();
        let outputs = session.outputs().iter().map(spec).collect();
        Ok(OnnxModel {
            session,
            path: path.to_path_buf(),
            what,
            inputs,
            outputs,
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The model's inputs.
    pub fn inputs(&self) -> &[TensorSpec] {
        &self.inputs
    }

    /// The model's outputs.
    pub fn outputs(&self) -> &[TensorSpec] {
        &self.outputs
    }

    /// The input called `name`, if the model has one.
    pub fn input(&self, name: &str) -> Option<&TensorSpec> {
        self.inputs.iter().find(|s| s.name == name)
    }

    /// The output called `name`, if the model has one.
    pub fn output(&self, name: &str) -> Option<&TensorSpec> {
        self.outputs.iter().find(|s| s.name == name)
    }

    /// The `f32` input called `name`; `key` is the config key that named it.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] listing the model's inputs when it has no such
    /// input or its element type is not `f32`.
    pub fn require_input(&self, name: &str, key: &str) -> Result<&TensorSpec> {
        self.require(name, key, "input", &self.inputs)
    }

    /// The `f32` output called `name`; `key` is the config key that named it.
    ///
    /// # Errors
    /// As [`OnnxModel::require_input`], listing the model's outputs.
    pub fn require_output(&self, name: &str, key: &str) -> Result<&TensorSpec> {
        self.require(name, key, "output", &self.outputs)
    }

    fn require<'a>(
        &self,
        name: &str,
        key: &str,
        role: &str,
        specs: &'a [TensorSpec],
    ) -> Result<&'a TensorSpec> {
        let Some(s) = specs.iter().find(|s| s.name == name) else {
            return Err(Error::config(format!(
                "{} `{}` has no {role} `{name}` ({key}); its {role}s are: {}",
                self.what,
                self.path.display(),
                list(specs)
            ))
            .with_operation("onnx load"));
        };
        if !s.is_f32() {
            return Err(Error::config(format!(
                "{} `{}`: {role} `{s}` ({key}) must be f32",
                self.what,
                self.path.display()
            ))
            .with_operation("onnx load"));
        }
        Ok(s)
    }

    /// Runs the model on named `f32` inputs and returns the named `outputs` in that order.
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::Backend`] naming the model when ONNX Runtime fails (a shape the
    /// model does not accept, a kernel error) or an output is missing or not `f32`.
    pub fn run(
        &mut self,
        inputs: Vec<(&str, TensorData)>,
        outputs: &[&str],
    ) -> Result<Vec<TensorData>> {
        let path = self.path.clone();
        let what = self.what;
        let fail = move |e: String| {
            Error::backend(format!("{what} `{}`: {e}", path.display())).with_operation("onnx run")
        };
        let mut feeds = Vec::with_capacity(inputs.len());
        for (name, t) in inputs {
            let tensor = Tensor::from_array((t.shape.clone(), t.data))
                .map_err(|e| fail(format!("input `{name}` {:?}: {e}", t.shape)))?;
            feeds.push((
                std::borrow::Cow::<str>::Owned(name.to_string()),
                ort::session::SessionInputValue::from(tensor),
            ));
        }
        let result = self
            .session
            .run(feeds)
            .map_err(|e| fail(format!("inference failed: {e}")))?;
        outputs
            .iter()
            .map(|name| {
                let value = result
                    .get(name)
                    .ok_or_else(|| fail(format!("the model returned no output `{name}`")))?;
                let (shape, data) = value
                    .try_extract_tensor::<f32>()
                    .map_err(|e| fail(format!("output `{name}` is not an f32 tensor: {e}")))?;
                let shape: Vec<usize> = shape
                    .iter()
                    .map(|&d| usize::try_from(d).unwrap_or(0))
                    .collect();
                Ok(TensorData::new(shape, data.to_vec()))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fixed_dimension_must_agree_with_the_config() {
        let spec = TensorSpec {
            name: "mask".into(),
            element: Some("f32".into()),
            shape: vec![1, 3, -1, 32],
            f32: true,
        };
        assert_eq!(spec.to_string(), "mask f32[1,3,?,32]");
        assert_eq!(spec.dim_or(3, None, "mask_width").unwrap(), 32);
        assert_eq!(spec.dim_or(2, Some(24), "mask_height").unwrap(), 24);
        let e = spec
            .dim_or(3, Some(24), "mask_width")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`mask_width` = 24 but the model's input `mask f32[1,3,?,32]` has 32"),
            "{e}"
        );
        let e = spec.dim_or(2, None, "mask_height").unwrap_err().to_string();
        assert!(
            e.contains("leaves dimension 2 open; set `mask_height`"),
            "{e}"
        );
    }
}
