//! The remote perception protocol, version 1 (docs/remote-perception.md): HTTP/1.1 and JSON.
//!
//! | request | body | answer |
//! |---|---|---|
//! | `GET /v1/health` | — | [`Health`] |
//! | `POST /v1/segment` | [`SegmentRequest`] | [`SegmentResponse`] |
//! | `POST /v1/survey` | [`FrameRequest`] | [`SurveyResponse`] |
//! | `POST /v1/track/start` | [`TrackStartRequest`] | `{}` |
//! | `POST /v1/track/step` | [`TrackStepRequest`] | [`TrackStepResponse`] |
//! | `POST /v1/track/end` | [`TrackEndRequest`] | `{}` |
//!
//! Errors are a non-2xx status with [`ErrorBody`]; 429, 503 and 504 are worth retrying.
//! Masks travel in the project's run-length form (`WxH:v*n …`, values `0`/`1` for object
//! masks, `0`/`p`/`P` for goal masks), images as base64 PNG or raw RGB.

use std::collections::BTreeMap;

use ace_core::{BackendInfo, DepthMap, Error, Frame, Intrinsics, ObjectRecord, Result};
use base64::Engine as _;
use serde::{Deserialize, Serialize};

use crate::cameras::calibration_file::Pose;

/// This build's protocol version.
pub const PROTOCOL: u32 = 1;
/// Depth units on the wire (the recordings' own): metres per count of the little-endian u16s.
pub use crate::cameras::recording::DEPTH_M_PER_COUNT;
use crate::cameras::recording::{counts_to_depth, depth_to_counts};

fn b64() -> base64::engine::GeneralPurpose {
    base64::engine::general_purpose::STANDARD
}

/// How the image is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ImageEncoding {
    /// A PNG file (compact; costs an encode here and a decode there).
    #[default]
    Png,
    /// Row-major 8-bit RGB, `width · height · 3` bytes (no codec on either side).
    Rgb8,
}

/// A camera frame on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireFrame {
    /// The camera's name.
    pub camera: String,
    /// Its sequence number.
    pub sequence: u64,
    /// Seconds since the camera started.
    pub timestamp_s: f64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// How `image` is encoded.
    pub encoding: ImageEncoding,
    /// The image, base64.
    pub image: String,
    /// The pinhole model.
    pub intrinsics: Intrinsics,
    /// `world_from_camera`, when calibrated.
    #[serde(default)]
    pub extrinsics: Option<Pose>,
    /// Depth as base64 little-endian u16, tenths of a millimetre, 0 = no reading.
    #[serde(default)]
    pub depth: Option<String>,
}

impl WireFrame {
    /// Encodes a frame (with its depth when `with_depth` and it has one).
    pub fn encode(frame: &Frame, encoding: ImageEncoding, with_depth: bool) -> Result<Self> {
        let (w, h) = frame.size();
        let rgb = frame.colour()?;
        let image = match encoding {
            ImageEncoding::Rgb8 => b64().encode(rgb.as_raw()),
            ImageEncoding::Png => {
                let mut png = Vec::new();
                image::codecs::png::PngEncoder::new_with_quality(
                    &mut png,
                    image::codecs::png::CompressionType::Fast,
                    image::codecs::png::FilterType::Sub,
                )
                .write_image(rgb.as_raw(), w, h, image::ExtendedColorType::Rgb8)
                .map_err(|e| Error::unexpected(format!("PNG encoding: {e}")))?;
                b64().encode(png)
            }
        };
        let depth = match (&frame.depth, with_depth) {
            (Some(d), true) => {
                let bytes: Vec<u8> = depth_to_counts(d.as_slice())
                    .into_iter()
                    .flat_map(u16::to_le_bytes)
                    .collect();
                Some(b64().encode(bytes))
            }
            _ => None,
        };
        Ok(WireFrame {
            camera: frame.camera.clone(),
            sequence: frame.sequence,
            timestamp_s: frame.timestamp.as_secs_f64(),
            width: w,
            height: h,
            encoding,
            image,
            intrinsics: frame.intrinsics,
            extrinsics: frame.extrinsics.as_ref().map(Pose::from_isometry),
            depth,
        })
    }

    /// Decodes it back into a frame, checking sizes.
    pub fn decode(&self) -> Result<Frame> {
        let bad = |why: String| Error::perception(format!("bad frame on the wire: {why}"));
        let bytes = b64()
            .decode(&self.image)
            .map_err(|e| bad(format!("image is not base64: {e}")))?;
        let rgb = match self.encoding {
            ImageEncoding::Rgb8 => image::RgbImage::from_raw(self.width, self.height, bytes)
                .ok_or_else(|| {
                    bad(format!(
                        "rgb8 image is not {}×{}×3 bytes",
                        self.width, self.height
                    ))
                })?,
            ImageEncoding::Png => {
                image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
                    .map_err(|e| bad(format!("image is not a PNG: {e}")))?
                    .to_rgb8()
            }
        };
        if rgb.dimensions() != (self.width, self.height) {
            return Err(bad(format!(
                "image is {}×{}, the frame says {}×{}",
                rgb.width(),
                rgb.height(),
                self.width,
                self.height
            )));
        }
        let depth = match &self.depth {
            Some(d) => {
                let bytes = b64()
                    .decode(d)
                    .map_err(|e| bad(format!("depth is not base64: {e}")))?;
                let data = counts_to_depth(
                    bytes
                        .chunks_exact(2)
                        .map(|c| u16::from_le_bytes([c[0], c[1]])),
                );
                Some(DepthMap::new(self.width, self.height, data)?)
            }
            None => None,
        };
        Ok(Frame {
            camera: self.camera.clone(),
            sequence: self.sequence,
            timestamp: std::time::Duration::from_secs_f64(self.timestamp_s.max(0.0)),
            rgb: Some(rgb),
            depth,
            segmentation: None,
            intrinsics: self.intrinsics,
            extrinsics: self.extrinsics.map(|p| p.isometry()),
        })
    }
}

use image::ImageEncoder as _;

/// `GET /v1/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    /// The server's protocol version.
    pub protocol: u32,
    /// The grounder it serves, if any.
    #[serde(default)]
    pub grounder: Option<BackendInfo>,
    /// The tracker it serves, if any.
    #[serde(default)]
    pub tracker: Option<BackendInfo>,
}

/// A grounding query on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireQuery {
    /// What to find.
    pub text: String,
    /// `"object"` or `"zone"`.
    pub target: String,
    /// Pixel prompts `[x, y]`.
    #[serde(default)]
    pub points: Vec<[f32; 2]>,
    /// The task-memory object meant, when known.
    #[serde(default)]
    pub object_id: Option<String>,
}

/// `POST /v1/segment`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentRequest {
    /// The frame.
    pub frame: WireFrame,
    /// The query.
    pub query: WireQuery,
}

/// One candidate region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireCandidate {
    /// The region, run-length (`WxH:0*n 1*m …`).
    pub mask: String,
    /// In `[0, 1]`.
    pub score: f32,
    /// The server's name for it.
    #[serde(default)]
    pub label: String,
    /// The server's identity for it.
    #[serde(default)]
    pub object_id: Option<String>,
    /// Anything else the model said.
    #[serde(default)]
    pub metadata: BTreeMap<String, serde_json::Value>,
}

/// The answer to a segment request, best first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentResponse {
    /// Candidates, best first.
    pub candidates: Vec<WireCandidate>,
}

/// `POST /v1/survey`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRequest {
    /// The frame.
    pub frame: WireFrame,
}

/// The objects in a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurveyResponse {
    /// As task memory records them.
    pub objects: Vec<ObjectRecord>,
}

/// `POST /v1/track/start`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackStartRequest {
    /// The client's session id (a new one per track).
    pub session: String,
    /// The frame the mask was made on.
    pub frame: WireFrame,
    /// The approved goal mask, run-length (`0`/`p`/`P`).
    pub mask: String,
}

/// `POST /v1/track/step`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackStepRequest {
    /// The session.
    pub session: String,
    /// The new frame.
    pub frame: WireFrame,
}

/// The tracked mask on that frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackStepResponse {
    /// Whether the object is visible.
    pub visible: bool,
    /// The goal mask on this frame when visible, run-length.
    #[serde(default)]
    pub mask: Option<String>,
}

/// `POST /v1/track/end`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackEndRequest {
    /// The session to forget.
    pub session: String,
}

/// A non-2xx answer's body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// What went wrong.
    pub error: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_in_both_encodings_with_depth() {
        let mut f = Frame::from_rgb(
            "cam",
            7,
            image::RgbImage::from_fn(6, 4, |x, y| image::Rgb([x as u8 * 40, y as u8 * 60, 9])),
        );
        f.depth = Some(
            DepthMap::new(
                6,
                4,
                (0..24)
                    .map(|i| if i == 3 { 0.0 } else { 0.5 + i as f32 * 1e-3 })
                    .collect(),
            )
            .unwrap(),
        );
        for enc in [ImageEncoding::Png, ImageEncoding::Rgb8] {
            let wire = WireFrame::encode(&f, enc, true).unwrap();
            let json = serde_json::to_string(&wire).unwrap();
            let back: WireFrame = serde_json::from_str(&json).unwrap();
            let g = back.decode().unwrap();
            assert_eq!(g.rgb, f.rgb);
            assert_eq!((g.sequence, g.camera.as_str()), (7, "cam"));
            let (a, b) = (g.depth.unwrap(), f.depth.clone().unwrap());
            assert_eq!(a.at(3, 0), None);
            assert!((a.at(5, 3).unwrap() - b.at(5, 3).unwrap()).abs() < 1e-4);
        }
        let mut wire = WireFrame::encode(&f, ImageEncoding::Rgb8, false).unwrap();
        assert!(wire.depth.is_none());
        wire.width = 7;
        assert!(wire.decode().unwrap_err().to_string().contains("7×4"));
    }
}
