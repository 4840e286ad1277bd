//! `[grounder] kind = "onnx-sam"`: a point-prompt segmenter with the SAM family's ONNX
//! interface (an image encoder and a prompt decoder), e.g. Segment Anything's exported decoder
//! with an exported encoder.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use ace_core::{
    BackendInfo, BinaryMask, Candidate, Capability, Error, Frame, GroundQuery, Grounder, Result,
};
use async_trait::async_trait;
use serde::Deserialize;
use tokio::sync::Mutex;

use super::frame_key::FrameKey;
use super::model::{OnnxModel, TensorData};
use super::policy::default_threads;
use super::sam_crop_check;
use super::sam_geometry::{Placement, Resize};
use super::{blocking, runtime};

const ENCODER: &str = "[grounder] kind = \"onnx-sam\" encoder";
const DECODER: &str = "[grounder] kind = \"onnx-sam\" decoder";

/// The decoder's inputs and outputs (the names of Segment Anything's ONNX export).
mod names {
    pub const EMBEDDINGS: &str = "image_embeddings";
    pub const POINT_COORDS: &str = "point_coords";
    pub const POINT_LABELS: &str = "point_labels";
    pub const MASK_INPUT: &str = "mask_input";
    pub const HAS_MASK_INPUT: &str = "has_mask_input";
    pub const ORIG_IM_SIZE: &str = "orig_im_size";
    pub const MASKS: &str = "masks";
    pub const IOU: &str = "iou_predictions";
}

/// SAM's pixel mean (RGB, 0..255 scale).
pub const SAM_PIXEL_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
/// SAM's pixel standard deviation (RGB, 0..255 scale).
pub const SAM_PIXEL_STD: [f32; 3] = [58.395, 57.12, 57.375];

/// `[grounder] kind = "onnx-sam"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OnnxSamConfig {
    /// The image encoder `.onnx`, relative to the config file: `f32[1,3,H,W]` → embeddings.
    pub encoder: PathBuf,
    /// The prompt decoder `.onnx` (SAM's interface), relative to the config file.
    pub decoder: PathBuf,
    /// The encoder's image input.
    #[serde(default = "default_encoder_input")]
    pub encoder_input: String,
    /// The encoder's embeddings output.
    #[serde(default = "default_encoder_output")]
    pub encoder_output: String,
    /// Encoder input width; only needed when the model leaves it open.
    #[serde(default)]
    pub input_width: Option<usize>,
    /// Encoder input height; only needed when the model leaves it open.
    #[serde(default)]
    pub input_height: Option<usize>,
    /// How the frame is fitted into the encoder input: `"longest-side"` (SAM's) or `"stretch"`.
    #[serde(default)]
    pub resize: Resize,
    /// Per-channel mean subtracted from RGB on the 0..255 scale (SAM's by default).
    #[serde(default = "default_mean")]
    pub pixel_mean: [f32; 3],
    /// Per-channel standard deviation RGB is divided by, 0..255 scale (SAM's by default).
    #[serde(default = "default_std")]
    pub pixel_std: [f32; 3],
    /// ONNX Runtime intra-op threads per model (0 = one per core).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// `libonnxruntime.so` to load, relative to the config file; else `$ORT_DYLIB_PATH`, else
    /// the path set at build time (what `cargo xtask setup` installs).
    #[serde(default)]
    pub runtime_library: Option<PathBuf>,
    /// Which of a multi-mask decoder's masks become candidates (see [`MaskSelection`]).
    #[serde(default)]
    pub mask_selection: MaskSelection,
}

/// Which masks of a decoder with several mask tokens (SAM's K = 4 export) are offered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskSelection {
    /// Segment Anything's convention (`SamPredictor`, multimask output; the single-mask
    /// export's `select_masks`): one click → tokens 1…K−1 ranked by predicted IoU (token 0 is
    /// trained for several clicks and is ambiguous for one); several clicks → token 0 alone.
    #[default]
    Sam,
    /// Every token whose mask holds the most clicks, ranked by predicted IoU (ace 0.1's rule;
    /// it may offer token 0 for one click).
    MostClicks,
}

fn default_encoder_input() -> String {
    "image".into()
}

fn default_encoder_output() -> String {
    names::EMBEDDINGS.into()
}

fn default_mean() -> [f32; 3] {
    SAM_PIXEL_MEAN
}

fn default_std() -> [f32; 3] {
    SAM_PIXEL_STD
}

impl OnnxSamConfig {
    /// A config for an encoder and a decoder with every other key at its default.
    pub fn new(encoder: impl Into<PathBuf>, decoder: impl Into<PathBuf>) -> Self {
        OnnxSamConfig {
            encoder: encoder.into(),
            decoder: decoder.into(),
            encoder_input: default_encoder_input(),
            encoder_output: default_encoder_output(),
            input_width: None,
            input_height: None,
            resize: Resize::default(),
            pixel_mean: SAM_PIXEL_MEAN,
            pixel_std: SAM_PIXEL_STD,
            threads: default_threads(),
            runtime_library: None,
            mask_selection: MaskSelection::default(),
        }
    }

    fn check(&self) -> Result<()> {
        let bad = |key: &str, what: &str| {
            Err(Error::config(format!(
                "[grounder] kind = \"onnx-sam\": `{key}` {what}"
            )))
        };
        if self.encoder.as_os_str().is_empty() {
            return bad("encoder", "must name the encoder .onnx file");
        }
        if self.decoder.as_os_str().is_empty() {
            return bad("decoder", "must name the decoder .onnx file");
        }
        if self.pixel_std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return bad("pixel_std", "must be three positive numbers");
        }
        if self.pixel_mean.iter().any(|m| !m.is_finite()) {
            return bad("pixel_mean", "must be three finite numbers");
        }
        if self.input_width == Some(0) || self.input_height == Some(0) {
            return bad("input_width/input_height", "must be at least 1");
        }
        Ok(())
    }
}

/// The two sessions and what they take.
#[derive(Debug)]
struct Models {
    encoder: OnnxModel,
    decoder: OnnxModel,
    /// Encoder input `(width, height)`.
    input: (usize, usize),
    /// The decoder's `mask_input` `(height, width)` when the model fixes it.
    mask_input: Option<(usize, usize)>,
}

impl Models {
    fn open(cfg: &OnnxSamConfig) -> Result<Models> {
        let rt = runtime::runtime(cfg.runtime_library.as_deref())?;
        let encoder = OnnxModel::load(&rt, &cfg.encoder, cfg.threads, ENCODER)?;
        let image = encoder.require_input(&cfg.encoder_input, "encoder_input")?;
        if image.shape.len() != 4 || !(image.shape[1] == 3 || image.shape[1] < 0) {
            return Err(Error::config(format!(
                "{ENCODER} `{}`: the image input `{image}` must be [1, 3, height, width] (CHW, normalised RGB)",
                cfg.encoder.display()
            )));
        }
        let in_model = |e: Error| e.with_context("encoder", cfg.encoder.display());
        let input = (
            image
                .dim_or(3, cfg.input_width, "input_width")
                .map_err(in_model)?,
            image
                .dim_or(2, cfg.input_height, "input_height")
                .map_err(in_model)?,
        );
        encoder.require_output(&cfg.encoder_output, "encoder_output")?;
        let decoder = OnnxModel::load(&rt, &cfg.decoder, cfg.threads, DECODER)?;
        for name in [names::EMBEDDINGS, names::POINT_COORDS, names::POINT_LABELS] {
            decoder.require_input(name, "SAM decoder interface")?;
        }
        for name in [
            names::MASK_INPUT,
            names::HAS_MASK_INPUT,
            names::ORIG_IM_SIZE,
        ] {
            if decoder.input(name).is_some() {
                decoder.require_input(name, "SAM decoder interface")?;
            }
        }
        let known = [
            names::EMBEDDINGS,
            names::POINT_COORDS,
            names::POINT_LABELS,
            names::MASK_INPUT,
            names::HAS_MASK_INPUT,
            names::ORIG_IM_SIZE,
        ];
        let unknown: Vec<String> = decoder
            .inputs()
            .iter()
            .filter(|s| !known.contains(&s.name.as_str()))
            .map(ToString::to_string)
            .collect();
        if !unknown.is_empty() {
            return Err(Error::config(format!(
                "{DECODER} `{}` has inputs outside SAM's decoder interface: {} (known: {})",
                cfg.decoder.display(),
                unknown.join(", "),
                known.join(", ")
            )));
        }
        decoder.require_output(names::MASKS, "SAM decoder interface")?;
        decoder.require_output(names::IOU, "SAM decoder interface")?;
        let mask_input = decoder
            .input(names::MASK_INPUT)
            .and_then(|s| s.static_shape())
            .and_then(|s| match s.as_slice() {
                [1, 1, h, w] => Some((*h, *w)),
                _ => None,
            });
        Ok(Models {
            encoder,
            decoder,
            input,
            mask_input,
        })
    }
}

#[derive(Debug, Default)]
struct State {
    models: Option<Models>,
    /// The embedding of the last frame encoded.
    cache: Option<(FrameKey, TensorData)>,
    /// Frame sizes whose crop the decoder was seen to get right ([`sam_crop_check`]).
    crop_ok: Vec<(usize, usize)>,
}

/// The raw decoder answer for one query on one frame.
struct Decoded {
    masks: TensorData,
    iou: Vec<f32>,
    placement: Placement,
}

/// The ONNX SAM grounder. The models load at [`Grounder::connect`] (the engine calls it when a
/// task starts) or the first `segment`.
#[derive(Debug)]
pub struct OnnxSamGrounder {
    cfg: Arc<OnnxSamConfig>,
    state: Arc<Mutex<State>>,
    encoder_runs: Arc<AtomicUsize>,
}

impl OnnxSamGrounder {
    /// A grounder with its config (checked; no I/O).
    ///
    /// # Errors
    /// [`ace_core::ErrorKind::ConfigInvalid`] naming the key when a value is out of range.
    pub fn new(cfg: OnnxSamConfig) -> Result<Self> {
        cfg.check()?;
        Ok(OnnxSamGrounder {
            cfg: Arc::new(cfg),
            state: Arc::new(Mutex::new(State::default())),
            encoder_runs: Arc::new(AtomicUsize::new(0)),
        })
    }

    /// How many times the encoder ran (clicks on the same frame reuse its embedding).
    pub fn encoder_runs(&self) -> usize {
        self.encoder_runs.load(Ordering::Relaxed)
    }

    /// Loads the runtime and both models now and checks their signatures (the first
    /// `segment` does this otherwise). Idempotent.
    ///
    /// # Errors
    /// As for the first `segment`: missing files, a runtime that cannot be loaded, or a model
    /// without SAM's inputs and outputs (the error lists the model's).
    pub async fn load(&self) -> Result<()> {
        let mut guard = self.state.clone().lock_owned().await;
        if guard.models.is_some() {
            return Ok(());
        }
        let cfg = self.cfg.clone();
        blocking("onnx-sam", move || {
            guard.models = Some(Models::open(&cfg)?);
            Ok(())
        })
        .await?
    }
}

fn decode(
    cfg: &OnnxSamConfig,
    state: &mut State,
    frame: Option<Frame>,
    key: FrameKey,
    points: &[ace_core::PixelPoint],
    encoder_runs: &AtomicUsize,
) -> Result<Decoded> {
    if state.models.is_none() {
        state.models = Some(Models::open(cfg)?);
    }
    let models = state.models.as_mut().expect("loaded above");
    let (fw, fh) = (key.size.0 as usize, key.size.1 as usize);
    let placement = Placement::new((fw, fh), models.input, cfg.resize);
    let cached = state
        .cache
        .as_ref()
        .filter(|(k, _)| *k == key)
        .map(|(_, e)| e.clone());
    let embeddings = match cached {
        Some(e) => e,
        None => {
            let frame = frame.ok_or_else(|| Error::unexpected("onnx-sam: no frame to encode"))?;
            let (iw, ih) = models.input;
            let image = placement.image(frame.colour()?, cfg.pixel_mean, cfg.pixel_std);
            let mut out = models.encoder.run(
                vec![(
                    cfg.encoder_input.as_str(),
                    TensorData::new([1, 3, ih, iw], image),
                )],
                &[cfg.encoder_output.as_str()],
            )?;
            encoder_runs.fetch_add(1, Ordering::Relaxed);
            let e = out.remove(0);
            state.cache = Some((key, e.clone()));
            e
        }
    };
    let (eh, ew) = match embeddings.shape.as_slice() {
        [1, _, h, w] => (*h, *w),
        other => {
            return Err(Error::backend(format!(
                "{ENCODER} `{}`: embeddings have shape {other:?}; expected [1, channels, height, width]",
                cfg.encoder.display()
            )));
        }
    };
    // The prompt: every point is foreground, then SAM's padding point (no box).
    let mut coords = Vec::with_capacity(2 * (points.len() + 1));
    let mut labels = Vec::with_capacity(points.len() + 1);
    for p in points {
        coords.extend(placement.point(*p));
        labels.push(1.0);
    }
    coords.extend([0.0, 0.0]);
    labels.push(-1.0);
    let n = labels.len();
    let mut inputs = vec![
        (names::EMBEDDINGS, embeddings),
        (names::POINT_COORDS, TensorData::new([1, n, 2], coords)),
        (names::POINT_LABELS, TensorData::new([1, n], labels)),
    ];
    if models.decoder.input(names::MASK_INPUT).is_some() {
        let (mh, mw) = models.mask_input.unwrap_or((4 * eh, 4 * ew));
        inputs.push((
            names::MASK_INPUT,
            TensorData::new([1, 1, mh, mw], vec![0.0; mh * mw]),
        ));
    }
    if models.decoder.input(names::HAS_MASK_INPUT).is_some() {
        inputs.push((names::HAS_MASK_INPUT, TensorData::new([1], vec![0.0])));
    }
    if models.decoder.input(names::ORIG_IM_SIZE).is_some() {
        inputs.push((
            names::ORIG_IM_SIZE,
            TensorData::new([2], vec![fh as f32, fw as f32]),
        ));
    }
    // The first decode on a frame size also asks for the low-res masks, to check the crop.
    let check_crop = models
        .decoder
        .output(sam_crop_check::LOW_RES_MASKS)
        .is_some()
        && !state.crop_ok.contains(&(fw, fh));
    let mut wanted = vec![names::MASKS, names::IOU];
    if check_crop {
        wanted.push(sam_crop_check::LOW_RES_MASKS);
    }
    let mut out = models.decoder.run(inputs, &wanted)?;
    let low = check_crop.then(|| out.pop().expect("three outputs"));
    let iou = out.pop().expect("two outputs");
    let masks = out.pop().expect("two outputs");
    if let Some(low) = low {
        if let Some(a) = sam_crop_check::agreement(&masks, &low, &placement)
            && a < sam_crop_check::MIN_IOU
        {
            return Err(Error::config(format!(
                "{DECODER} `{}`: on this {fw}x{fh} frame its masks overlap SAM's post-processing of its own low-res masks by IoU {:.2} only: it crops them for another frame shape. This is what segment-anything 1.0's exporter (the PyPI release) makes: it bakes the export's dummy image size into the decoder (facebookresearch/segment-anything#56). Export it again from SAM's main branch, or as docs/onnx.md shows",
                cfg.decoder.display(),
                a
            )));
        }
        state.crop_ok.push((fw, fh));
    }
    let k = match masks.shape.as_slice() {
        [1, k, h, w] if *k > 0 && *h > 0 && *w > 0 => *k,
        other => {
            return Err(Error::backend(format!(
                "{DECODER} `{}`: masks have shape {other:?}; expected [1, masks, height, width]",
                cfg.decoder.display()
            )));
        }
    };
    if iou.data.len() != k {
        return Err(Error::backend(format!(
            "{DECODER} `{}`: {} iou predictions for {k} masks",
            cfg.decoder.display(),
            iou.data.len()
        )));
    }
    Ok(Decoded {
        masks,
        iou: iou.data,
        placement,
    })
}

/// Frame-sized candidates from the decoder's logits, best first, chosen by `selection`. Each
/// carries its mask token (`mask_token`) and the decoder's raw predicted IoU (`predicted_iou`)
/// in its metadata; the score is that IoU clamped to `[0, 1]`.
fn candidates(
    d: &Decoded,
    query: &GroundQuery,
    frame_size: (u32, u32),
    selection: MaskSelection,
) -> Vec<Candidate> {
    let (fw, fh) = frame_size;
    let (mh, mw) = (d.masks.shape[2], d.masks.shape[3]);
    let lookup = d.placement.mask_lookup((mw, mh));
    let plane = mw * mh;
    let label = if query.text.trim().is_empty() {
        "point prompt".to_string()
    } else {
        query.text.clone()
    };
    let tokens = d.iou.len();
    let clicks = query.points.len();
    // SAM's rule picks tokens before looking at the masks; `MostClicks` looks at them first.
    let offered: Vec<usize> = match selection {
        MaskSelection::Sam if tokens > 1 && clicks == 1 => (1..tokens).collect(),
        MaskSelection::Sam if tokens > 1 => vec![0],
        _ => (0..tokens).collect(),
    };
    let mut found: Vec<(usize, usize, BinaryMask, f32)> = offered
        .into_iter()
        .map(|t| {
            let logits = &d.masks.data[t * plane..(t + 1) * plane];
            let mask = BinaryMask::from_fn(fw, fh, |x, y| logits[lookup.index(x, y)] > 0.0);
            let held = query
                .points
                .iter()
                .filter(|p| {
                    let (x, y) = (p.x.floor(), p.y.floor());
                    x >= 0.0
                        && y >= 0.0
                        && (x as u32) < fw
                        && (y as u32) < fh
                        && mask.get(x as u32, y as u32)
                })
                .count();
            (t, held, mask, d.iou[t])
        })
        .filter(|(_, _, m, _)| !m.is_empty())
        .collect();
    if selection == MaskSelection::MostClicks {
        let best = found.iter().map(|f| f.1).max().unwrap_or(0);
        found.retain(|f| f.1 == best);
    }
    let score = |iou: f32| {
        if iou.is_finite() {
            iou.clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    // Ranked by the raw prediction, as SAM ranks (clamping would tie the ones above 1).
    found.sort_by(|a, b| score(b.3).total_cmp(&score(a.3)).then(b.3.total_cmp(&a.3)));
    found
        .into_iter()
        .map(|(token, _, mask, iou)| {
            let mut c = Candidate::new(mask, score(iou), label.clone())
                .with_metadata("mask_token", token as u64)
                .with_metadata("predicted_iou", f64::from(iou));
            c.object_id = query.object_id.clone();
            c
        })
        .collect()
}

#[async_trait]
impl Grounder for OnnxSamGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "onnx-sam",
            format!(
                "SAM-style point-prompt segmenter on ONNX Runtime ({} + {})",
                self.cfg.encoder.display(),
                self.cfg.decoder.display()
            ),
            [Capability::PointPrompts],
        )
    }

    async fn connect(&self) -> Result<()> {
        self.load().await
    }

    async fn segment(&self, frame: &Frame, query: &GroundQuery) -> Result<Vec<Candidate>> {
        if query.points.is_empty() {
            return Err(Error::unsupported(format!(
                "onnx-sam segments from point prompts (e.g. a human's click on the object); it cannot ground the text \"{}\" alone",
                query.text
            ))
            .with_operation("Grounder::segment"));
        }
        let (fw, fh) = frame.size();
        if fw == 0 || fh == 0 {
            return Err(Error::perception("onnx-sam: the frame is empty"));
        }
        let mut guard = self.state.clone().lock_owned().await;
        let key = FrameKey::of(frame);
        let cached = guard.cache.as_ref().is_some_and(|(k, _)| *k == key);
        // The encoder needs the image only on a new frame; the copy is what the blocking
        // thread may own.
        let copy = (!cached)
            .then(|| {
                frame
                    .colour()
                    .map(|rgb| Frame::from_rgb(frame.camera.clone(), frame.sequence, rgb.clone()))
            })
            .transpose()?;
        let cfg = self.cfg.clone();
        let points = query.points.clone();
        let runs = self.encoder_runs.clone();
        let decoded = blocking("onnx-sam", move || {
            decode(&cfg, &mut guard, copy, key, &points, &runs)
        })
        .await??;
        Ok(candidates(
            &decoded,
            query,
            (fw, fh),
            self.cfg.mask_selection,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ace_core::PixelPoint;

    #[test]
    fn config_defaults_are_sams() {
        let c: OnnxSamConfig =
            toml::from_str("encoder = \"e.onnx\"\ndecoder = \"d.onnx\"").unwrap();
        assert_eq!(c, OnnxSamConfig::new("e.onnx", "d.onnx"));
        assert_eq!(c.resize, Resize::LongestSide);
        let e =
            toml::from_str::<OnnxSamConfig>("encoder = \"e\"\ndecoder = \"d\"\nresize = \"crop\"")
                .unwrap_err()
                .to_string();
        assert!(e.contains("unknown variant `crop`"), "{e}");
    }

    #[test]
    fn candidates_follow_sams_multimask_convention_or_the_most_clicks() {
        // Four 4x4 masks over a 4x4 frame: 0, 2 and 3 hold the click at (1, 1), 1 does not.
        let on = |f: &dyn Fn(usize, usize) -> bool| -> Vec<f32> {
            (0..16)
                .map(|i| if f(i % 4, i / 4) { 1.0 } else { -1.0 })
                .collect()
        };
        let mut data = on(&|x, _| x < 2);
        data.extend(on(&|x, _| x >= 3));
        data.extend(on(&|x, y| x < 2 && y < 2));
        data.extend(on(&|_, _| true));
        let d = Decoded {
            masks: TensorData::new([1, 4, 4, 4], data),
            iou: vec![0.9, 0.99, 1.7, 0.3],
            placement: Placement::new((4, 4), (4, 4), Resize::Stretch),
        };
        let click = |n: usize| {
            GroundQuery::new("", ace_core::TargetKind::Object)
                .with_points(vec![PixelPoint::new(1.0, 1.0); n])
                .with_object_id("cube_3")
        };
        let tokens = |c: &[Candidate]| -> Vec<u64> {
            c.iter()
                .map(|c| c.metadata["mask_token"].as_u64().unwrap())
                .collect()
        };
        // SAM, one click: tokens 1–3 by predicted IoU, token 0 never.
        let c = candidates(&d, &click(1), (4, 4), MaskSelection::Sam);
        assert_eq!(tokens(&c), [2, 1, 3]);
        assert_eq!((c[0].score, c[0].mask.area()), (1.0, 4));
        assert_eq!(c[0].metadata["predicted_iou"].as_f64(), Some(1.7f32 as f64));
        assert_eq!(c[0].object_id.as_deref(), Some("cube_3"));
        assert_eq!(c[0].label, "point prompt");
        // SAM, several clicks: token 0 alone.
        assert_eq!(
            tokens(&candidates(&d, &click(2), (4, 4), MaskSelection::Sam)),
            [0]
        );
        // Most clicks: every mask holding the click, by IoU.
        let c = candidates(&d, &click(1), (4, 4), MaskSelection::MostClicks);
        assert_eq!(tokens(&c), [2, 0, 3]);
        // A single-mask decoder's one mask is the answer either way.
        let single = Decoded {
            masks: TensorData::new([1, 1, 4, 4], on(&|x, _| x < 2)),
            iou: vec![0.8],
            placement: Placement::new((4, 4), (4, 4), Resize::Stretch),
        };
        assert_eq!(
            tokens(&candidates(&single, &click(1), (4, 4), MaskSelection::Sam)),
            [0]
        );
    }
}
